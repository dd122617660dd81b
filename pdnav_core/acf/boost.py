"""AdaBoost (discrete or real) over decision trees on 256-bin quantised features.

A port of the toolbox's ``adaBoostTrain`` + ``binaryTreeTrain`` (ACF_SPEC §14.4), with these options
(toolbox defaults for ACF): ``nBins = 256``, ``maxDepth = 2``, ``minWeight = 0.01``, ``fracFtrs = 1/16``,
``discrete = 1``; the Caltech models use ``maxDepth = 5``, ``discrete = 0`` (real AdaBoost: a leaf outputs its
clamped half log-odds, no per-tree alpha). The split search (weighted class histograms over the bins of every
sampled feature) is the hot loop; it runs in numba over features in parallel. Results are deterministic: the
only randomness is the per-node feature sample, drawn from the caller's ``numpy.random.Generator``, and the
parallel loop writes per-feature results that are reduced serially.

Trees are grown breadth first (``binaryTreeTrain``: node 0 = root, a split node's children take the next two
free slots; "left" means ``x < thr``) and returned in the toolbox's ``clf`` layout (node slots x nWeak). Depth-2
trees are made *complete* (7 slots): a node above the last level that cannot be split (pure, too light, or no
split separating its samples) gets a dummy split ``fid 0, thr = float32 max`` (everything goes left) whose
children copy its value, so the detector's fixed depth-2 evaluation gives the score the toolbox's
variable-depth tree would. Deeper trees keep the toolbox's variable shape (unsplit nodes are leaves; the
detector walks them by ``child``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np

COMPLETE_DEPTH = 2  # trees of this max_depth are made complete (the detector's depth-2 fast path)
DUMMY_THR = np.finfo(np.float32).max  # threshold of a dummy split: every finite feature goes left


@dataclass(frozen=True)
class TreeParams:
    """Options of one tree (toolbox ``pTree``), with their toolbox values."""

    n_bins: int = 256  # quantisation bins per feature
    max_depth: int = 2  # deepest leaf (root = depth 0); 2 gives complete trees, deeper ones variable shapes
    min_weight: float = 0.01  # a node lighter than this (sample weights sum) is not split
    frac_ftrs: float = 1.0 / 16  # fraction of the features sampled (without replacement) at every node

    def __post_init__(self) -> None:
        if not (1 <= self.max_depth <= 16 and 2 <= self.n_bins <= 256 and 0 < self.frac_ftrs <= 1):
            raise ValueError(f"tree options out of range: {self}")


@dataclass
class Quantised:
    """Features quantised to bins, stored feature-major (F x N, uint8) so each histogram reads one row."""

    x0: np.ndarray  # negatives, (F, N0) uint8
    x1: np.ndarray  # positives, (F, N1) uint8
    x_min: np.ndarray  # (F,) float64
    x_step: np.ndarray  # (F,) float64


@dataclass
class Clf:
    """A boosted classifier in the toolbox ``clf`` layout (arrays of shape (node slots, nWeak) unless noted)."""

    fids: np.ndarray  # uint32
    thrs: np.ndarray  # float32
    child: np.ndarray  # uint32, 1-based left child, 0 at leaves
    hs: np.ndarray  # float32
    weights: np.ndarray  # float32, training weight reaching each node
    depth: np.ndarray  # uint32
    errs: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (nWeak,) float64
    losses: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (nWeak,) float64

    @property
    def n_weak(self) -> int:
        return int(self.fids.shape[1])


def quantise(x0: np.ndarray, x1: np.ndarray, n_bins: int = 256) -> Quantised:
    """Per-feature uniform bins over [min - 0.01, max + 0.01] of both classes (toolbox rounding, half up)."""
    x_min = np.minimum(x0.min(axis=0), x1.min(axis=0)).astype(np.float64) - 0.01
    x_max = np.maximum(x0.max(axis=0), x1.max(axis=0)).astype(np.float64) + 0.01
    x_step = (x_max - x_min) / (n_bins - 1)
    inv = 1.0 / x_step

    def q(x: np.ndarray) -> np.ndarray:
        out = np.empty((x.shape[1], x.shape[0]), dtype=np.uint8)
        for start in range(0, x.shape[1], 256):  # chunked, keeps the float64 temporaries small
            sl = slice(start, start + 256)
            v = np.floor((x[:, sl].astype(np.float64) - x_min[sl]) * inv[sl] + 0.5)
            out[sl] = np.clip(v, 0, n_bins - 1).astype(np.uint8).T
        return out

    return Quantised(x0=q(x0), x1=q(x1), x_min=x_min, x_step=x_step)


@numba.njit(parallel=True, cache=True)
def _best_splits(x0, x1, w0, w1, idx0, idx1, fids, n_bins, prior, w_node):  # pragma: no cover - jitted
    """For each candidate feature: the lowest split error (either polarity) and its bin (first minimum)."""
    nf = fids.shape[0]
    errs = np.empty(nf, dtype=np.float64)
    thrs = np.empty(nf, dtype=np.int64)
    inv = 1.0 / w_node
    for k in numba.prange(nf):
        f = fids[k]
        cdf0 = np.zeros(n_bins, dtype=np.float64)
        cdf1 = np.zeros(n_bins, dtype=np.float64)
        row0 = x0[f]
        row1 = x1[f]
        for j in range(idx0.shape[0]):
            i = idx0[j]
            cdf0[row0[i]] += w0[i]
        for j in range(idx1.shape[0]):
            i = idx1[j]
            cdf1[row1[i]] += w1[i]
        best = 2.0
        best_b = 0
        c0 = 0.0
        c1 = 0.0
        for b in range(n_bins):
            c0 += cdf0[b] * inv
            c1 += cdf1[b] * inv
            e = prior - c1 + c0
            if e < best:
                best = e
                best_b = b
            if 1.0 - e < best:
                best = 1.0 - e
                best_b = b
        errs[k] = best
        thrs[k] = best_b
    return errs, thrs


def _node_value(w0: float, w1: float) -> tuple[float, float, float]:
    """(prior, node error, hs) of a node with class weight sums w0 (neg), w1 (pos)."""
    w = w0 + w1
    prior = w1 / w if w > 0 else 0.5
    p = min(max(prior, 1e-300), 1 - 1e-16)
    hs = max(-4.0, min(4.0, 0.5 * math.log(p / (1.0 - p))))
    return prior, min(prior, 1.0 - prior), hs


def train_tree(
    q: Quantised,
    w0: np.ndarray,
    w1: np.ndarray,
    rng: np.random.Generator,
    params: TreeParams = TreeParams(),
) -> tuple[dict[str, np.ndarray], float, np.ndarray, np.ndarray]:
    """Grow one tree (``binaryTreeTrain``), breadth first up to ``params.max_depth`` (complete at depth 2).

    Returns the node arrays (``fids, thrs, hs, weights, child, depth``; slots in creation order, child 1-based
    left child, 0 at leaves), the weighted training error (leaves' ``min(prior, 1-prior)`` times weight) and
    the node reached by each negative and each positive.
    """
    n_f = q.x0.shape[0]
    n_sample = max(1, int(math.floor(n_f * params.frac_ftrs)))
    complete = params.max_depth == COMPLETE_DEPTH
    n_max = 2 ** (params.max_depth + 1) - 1
    fids = np.zeros(n_max, dtype=np.uint32)
    thrs = np.zeros(n_max, dtype=np.float32)
    hs = np.zeros(n_max, dtype=np.float64)
    wts = np.zeros(n_max, dtype=np.float64)
    child = np.zeros(n_max, dtype=np.uint32)
    depth = np.zeros(n_max, dtype=np.uint32)
    parent = np.zeros(n_max, dtype=np.int64)
    node0 = np.zeros(q.x0.shape[1], dtype=np.int64)  # current node of each sample
    node1 = np.zeros(q.x1.shape[1], dtype=np.int64)
    err_total = 0.0
    k, n_nodes = 0, 1
    while k < n_nodes:
        idx0 = np.flatnonzero(node0 == k)
        idx1 = np.flatnonzero(node1 == k)
        s0, s1 = float(w0[idx0].sum()), float(w1[idx1].sum())
        prior, node_err, hs[k] = _node_value(s0, s1)
        wts[k] = s0 + s1
        inner = depth[k] < params.max_depth
        split = None
        if inner and not (prior < 1e-3 or prior > 1 - 1e-3 or wts[k] < params.min_weight):
            cand = rng.choice(n_f, size=n_sample, replace=False).astype(np.int64)
            errs, bins = _best_splits(q.x0, q.x1, w0, w1, idx0, idx1, cand, params.n_bins, prior, wts[k])
            best = int(np.argmin(errs))
            f, b = int(cand[best]), int(bins[best])
            left0 = q.x0[f, idx0] <= b
            left1 = q.x1[f, idx1] <= b
            n_left = int(left0.sum() + left1.sum())
            if 0 < n_left < idx0.size + idx1.size:
                split = (f, b, left0, left1)
        if split is not None or (complete and inner):
            lc = n_nodes
            n_nodes += 2
            child[k] = lc + 1
            depth[lc:lc + 2] = depth[k] + 1
            parent[lc:lc + 2] = k
            if split is None:  # dummy split: all samples to the left child, the right child copies the value
                fids[k], thrs[k] = 0, DUMMY_THR
                node0[idx0], node1[idx1] = lc, lc
            else:
                f, b, left0, left1 = split
                fids[k] = f
                thrs[k] = np.float32(q.x_min[f] + q.x_step[f] * (b + 0.5))
                node0[idx0] = np.where(left0, lc, lc + 1)
                node1[idx1] = np.where(left1, lc, lc + 1)
        elif idx0.size or idx1.size:
            err_total += node_err * wts[k]
        else:  # an empty leaf (right child of a dummy split): never reached, keeps the parent's value
            hs[k] = hs[parent[k]]
        k += 1
    nodes = {"fids": fids, "thrs": thrs, "hs": hs, "weights": wts, "child": child, "depth": depth}
    return {name: a[:n_nodes] for name, a in nodes.items()}, err_total, node0, node1


def train_boosted(
    x0: np.ndarray,
    x1: np.ndarray,
    n_weak: int,
    rng: np.random.Generator,
    params: TreeParams = TreeParams(),
    casc_cal: float = 0.005,
    progress: "object | None" = None,
    discrete: bool = True,
) -> Clf:
    """AdaBoost (``adaBoostTrain``) on negatives ``x0`` (N0 x F) and positives ``x1`` (N1 x F).

    ``discrete`` (toolbox default): tree outputs become +-alpha (alpha from the tree's error, stop when it is
    <= 0); otherwise real AdaBoost: every leaf keeps its clamped half log-odds. Training stops early when the
    exponential loss falls below 1e-40. ``casc_cal`` is added to every node slot at the end (toolbox
    ``cascCal``; unused slots of smaller trees hold just that). ``progress`` is an optional tqdm-like object
    whose ``update(1)`` is called per tree.
    """
    if x0.ndim != 2 or x1.ndim != 2 or x0.shape[1] != x1.shape[1]:
        raise ValueError(f"feature matrices must be (N, F) with equal F, got {x0.shape} and {x1.shape}")
    if x0.shape[0] == 0 or x1.shape[0] == 0:
        raise ValueError("boosting needs at least one negative and one positive")
    q = quantise(x0, x1, params.n_bins)
    n0, n1 = x0.shape[0], x1.shape[0]
    h0 = np.zeros(n0)
    h1 = np.zeros(n1)
    w0 = np.full(n0, 0.5 / n0)
    w1 = np.full(n1, 0.5 / n1)
    cols: list[dict[str, np.ndarray]] = []
    errs, losses = [], []
    for _ in range(n_weak):
        total = w0.sum() + w1.sum()
        if abs(total - 1.0) > 1e-3:
            w0, w1 = w0 / total, w1 / total
        nodes, err, leaf0, leaf1 = train_tree(q, w0, w1, rng, params)
        err = min(max(err, 1e-300), 1.0)
        if discrete:
            alpha = max(-5.0, min(5.0, 0.5 * math.log((1.0 - err) / err))) if err < 1.0 else -5.0
            if alpha <= 0:
                break
            nodes["hs"] = np.where(nodes["hs"] > 0, 1.0, -1.0) * alpha
        h0 += nodes["hs"][leaf0]
        h1 += nodes["hs"][leaf1]
        w0 = np.exp(h0) / n0 / 2
        w1 = np.exp(-h1) / n1 / 2
        loss = float(w0.sum() + w1.sum())
        cols.append(nodes)
        errs.append(err)
        losses.append(loss)
        if progress is not None:
            progress.update(1)
        if loss < 1e-40:
            break
    n = len(cols)
    if n == 0:
        raise ValueError("boosting stopped before the first tree (error >= 0.5): features carry no signal")
    n_slots = max(c["fids"].size for c in cols)
    stack = {k: np.zeros((n_slots, n), dtype=cols[0][k].dtype) for k in cols[0]}
    for t, c in enumerate(cols):
        for k, a in c.items():
            stack[k][:a.size, t] = a
    return Clf(
        fids=stack["fids"],
        thrs=stack["thrs"],
        child=stack["child"],
        hs=(stack["hs"] + casc_cal).astype(np.float32),
        weights=stack["weights"].astype(np.float32),
        depth=stack["depth"],
        errs=np.asarray(errs),
        losses=np.asarray(losses),
    )


def apply_clf(clf: Clf, x: np.ndarray) -> np.ndarray:
    """Scores of feature rows ``x`` (N x F) under ``clf`` (no cascade cut): the sum of the reached leaves,
    each tree walked from the root by ``child`` (right when ``x >= thr``)."""
    n = x.shape[0]
    score = np.zeros(n, dtype=np.float64)
    rows = np.arange(n)
    for t in range(clf.n_weak):
        child, fids, thrs = clf.child[:, t].astype(np.int64), clf.fids[:, t], clf.thrs[:, t]
        k = np.zeros(n, dtype=np.int64)
        inner = child[k] > 0
        while inner.any():
            right = x[rows, fids[k]] >= thrs[k]
            k = np.where(inner, child[k] - 1 + right, k)
            inner = child[k] > 0
        score += clf.hs[k, t]
    return score
