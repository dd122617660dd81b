"""acfDetect1: the sliding-window soft cascade of boosted trees (spec §9, §C10), as numba kernels.

Complete depth-2 trees (the INRIA model) have a specialised kernel; trees of any other shape (the Caltech and
LDCF models' variable-depth trees, up to depth 5) are walked by ``child`` a fixed number of steps.

The score of a window is a sequential float32 sum of tree outputs in tree order, with the rejection test after
every tree, exactly as the C++ code; numba (``fastmath`` off) keeps that order, so the scores are bit-exact.
Windows are scanned row by row (consecutive windows then read neighbouring memory of the ``(C, H, W)`` level)
and re-sorted into the toolbox's column-major order afterwards.
"""

from __future__ import annotations

import numba
import numpy as np

_JIT = dict(cache=True, nogil=True)


@numba.njit(**_JIT)
def _scan_depth2(flat, w_len, offs, thrs, leaves, height1, width1, step, casc_thr):  # pragma: no cover - jitted
    """Complete depth-2 trees: ``offs`` (T, 3) uint64 and ``thrs`` (T, 3) for nodes 0..2, ``leaves`` (T, 4).

    Unsigned indices spare numba's negative-index wrap-around code; the comparisons compile
    to branch-free ``setcc``, so the only data-dependent branch is the cascade's rejection.
    """
    n_trees = offs.shape[0]
    out_c = np.empty(height1 * width1, np.int64)
    out_r = np.empty(height1 * width1, np.int64)
    out_h = np.empty(height1 * width1, np.float32)
    m = 0
    one, two = np.uint64(1), np.uint64(2)
    for r in range(height1):
        for c in range(width1):
            base = np.uint64((r * step) * w_len + c * step)
            h = np.float32(0.0)
            for t in range(n_trees):
                ot, tt = offs[t], thrs[t]
                right = np.uint64(not flat[base + ot[0]] < tt[0])
                node = one + right
                right2 = np.uint64(not flat[base + ot[node]] < tt[node])
                h += leaves[t, two * right + right2]
                if h <= casc_thr:
                    break
            if h > casc_thr:
                out_c[m] = c
                out_r[m] = r
                out_h[m] = h
                m += 1
    return out_c[:m], out_r[:m], out_h[:m]


@numba.njit(**_JIT)
def _scan_walk(flat, w_len, offs, thrs, left, hs, depth, height1, width1, step, casc_thr):  # pragma: no cover - jitted
    """Trees of any shape, walked a fixed ``depth`` steps: node ``k`` goes to ``left[k]`` (feature < threshold)
    or ``left[k] + 1``; a leaf has ``left = k`` and threshold +inf, so it keeps the walk in place (features
    are finite). The same leaf as the C++ general walk, without its data-dependent loop exit. ``offs``,
    ``left`` (uint32: half the cache footprint of 64-bit indices), ``thrs``, ``hs`` are ``(T, S)``
    (S node slots per tree)."""
    n_trees, n_slots = offs.shape
    offs_f, thrs_f, left_f, hs_f = offs.ravel(), thrs.ravel(), left.ravel(), hs.ravel()
    out_c = np.empty(height1 * width1, np.int64)
    out_r = np.empty(height1 * width1, np.int64)
    out_h = np.empty(height1 * width1, np.float32)
    m = 0
    for r in range(height1):
        for c in range(width1):
            base = np.uint64((r * step) * w_len + c * step)
            h = np.float32(0.0)
            tree = np.uint64(0)
            for t in range(n_trees):
                k = tree
                for _ in range(depth):
                    right = np.uint64(not flat[base + np.uint64(offs_f[k])] < thrs_f[k])
                    k = tree + np.uint64(left_f[k]) + right
                h += hs_f[k]
                if h <= casc_thr:
                    break
                tree += np.uint64(n_slots)
            if h > casc_thr:
                out_c[m] = c
                out_r[m] = r
                out_h[m] = h
                m += 1
    return out_c[:m], out_r[:m], out_h[:m]


def walk_tables(child: np.ndarray, thrs: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """For :func:`_scan_walk`: per-slot next-node base ``left`` (uint32; child-1 inside, the slot itself at
    leaves), thresholds with +inf at leaves, and the largest leaf depth. ``child``/``thrs`` are ``(T, S)``."""
    slots = np.arange(child.shape[1], dtype=np.int64)[None, :]
    leaf = child == 0
    left = np.where(leaf, slots, child.astype(np.int64) - 1).astype(np.uint32)
    walk_thrs = np.where(leaf, np.float32(np.inf), thrs).astype(np.float32)
    depth = np.zeros(child.shape, np.int64)
    for k in range(child.shape[1]):  # children always come after their parent (validated)
        inner = ~leaf[:, k]
        for d in (0, 1):
            depth[inner, child[inner, k].astype(np.int64) - 1 + d] = depth[inner, k] + 1
    return left, walk_thrs, int(depth[leaf].max(initial=0))


def feature_offsets(fids: np.ndarray, h: int, w: int, model_hw_cells: tuple[int, int]) -> np.ndarray:
    """Flat offsets in a ``(C, h, w)`` C-order level of the window features ``fids`` (column-major window index)."""
    mh, mw = model_hw_cells
    f = np.asarray(fids).astype(np.int64)
    chan = f // (mh * mw)
    col = (f % (mh * mw)) // mh
    row = f % mh
    return chan * (h * w) + row * w + col


class Cascade:
    """The boosted trees of one model prepared for scanning pyramid levels (acfDetect1).

    ``fids, thrs, hs, child`` are the toolbox arrays transposed to ``(nTrees, nNodes)``. Feature offsets depend
    on the level's size and are cached per size, so a video stream computes them once per pyramid level.
    """

    def __init__(self, fids: np.ndarray, thrs: np.ndarray, hs: np.ndarray, child: np.ndarray, tree_depth: int,
                 shrink: int, model_ht: int, model_wd: int, stride: int, casc_thr: float) -> None:
        self.depth2 = tree_depth == 2
        self.fids = np.ascontiguousarray(fids[:, :3] if self.depth2 else fids)
        self.hs = np.ascontiguousarray(hs[:, 3:7] if self.depth2 else hs, dtype=np.float32)
        if self.depth2:
            self.thrs = np.ascontiguousarray(thrs[:, :3], dtype=np.float32)
        else:
            self.left, self.thrs, self.depth = walk_tables(child, thrs)
        self.shrink, self.model_ht, self.model_wd, self.stride = shrink, model_ht, model_wd, stride
        self.casc_thr = np.float32(casc_thr)
        self._offsets: dict[tuple[int, int], np.ndarray] = {}

    def offsets(self, h: int, w: int) -> np.ndarray:
        """Feature offsets for a level of ``h x w`` cells (cached; safe to call from several threads)."""
        key = (h, w)
        offs = self._offsets.get(key)
        if offs is None:  # a local reference: another thread may clear the cache meanwhile
            if len(self._offsets) > 256:
                self._offsets.clear()
            offs = feature_offsets(self.fids, h, w, (self.model_ht // self.shrink, self.model_wd // self.shrink))
            offs = offs.astype(np.uint64 if self.depth2 else np.uint32)
            self._offsets[key] = offs
        return offs

    def scan(self, chns: np.ndarray) -> np.ndarray:
        """Scan one ``(C, H, W)`` float32 level -> ``(m, 5)`` float64 ``[c*stride, r*stride, wd, ht, score]``,
        in the C++ code's column-major window order."""
        _, h, w = chns.shape
        shrink, stride = self.shrink, self.stride
        height1 = int(np.ceil(np.float32(h * shrink - self.model_ht + 1) / np.float32(stride)))
        width1 = int(np.ceil(np.float32(w * shrink - self.model_wd + 1) / np.float32(stride)))
        if height1 <= 0 or width1 <= 0:
            return np.zeros((0, 5))
        flat = np.ascontiguousarray(chns, dtype=np.float32).reshape(-1)
        offs = self.offsets(h, w)
        step = stride // shrink
        if self.depth2:
            cs, rs, scores = _scan_depth2(flat, w, offs, self.thrs, self.hs, height1, width1, step, self.casc_thr)
        else:
            cs, rs, scores = _scan_walk(flat, w, offs, self.thrs, self.left, self.hs, self.depth, height1, width1,
                                        step, self.casc_thr)
        order = np.lexsort((rs, cs))
        out = np.empty((cs.size, 5))
        out[:, 0] = cs[order] * stride
        out[:, 1] = rs[order] * stride
        out[:, 2] = self.model_wd
        out[:, 3] = self.model_ht
        out[:, 4] = scores[order]
        return out
