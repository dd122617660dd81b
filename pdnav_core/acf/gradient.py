"""gradientMag, its normalisation and gradientHist of the toolbox's ``gradientMex``, bit-exact in float32 (spec §5).

This is the "exact" build: the SSE ``rsqrtps``/``rcpps`` approximations are exact IEEE ``1/sqrt(x)`` and ``1/x``.
"""

from __future__ import annotations

import numpy as np

from pdnav_core.acf.conv import conv_tri_planes
from pdnav_core.acf.tables import ACOS_OFFSET, acos_table

_F = np.float32
PI_F = _F(3.14159265)


def _diff(x: np.ndarray, axis: int) -> np.ndarray:
    """Central differences along ``axis`` (x0.5 inside, one-sided at the two ends), as ``grad1``."""
    x = np.moveaxis(x, axis, -1)
    g = np.empty_like(x)
    g[..., 1:-1] = (x[..., 2:] - x[..., :-2]) * _F(0.5)
    g[..., 0] = x[..., 1] - x[..., 0]
    g[..., -1] = x[..., -1] - x[..., -2]
    return np.moveaxis(g, -1, axis)


def grad_mag_planes(planes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``gradientMex('gradientMag', I, 0, 0)`` on ``(C, H, W)`` float32 planes -> raw magnitude M and orientation O.

    Per pixel the plane with the largest squared gradient wins (a later plane only if strictly larger);
    O in [0, pi) comes from the acos table lookup of the normalised x gradient, sign-flipped by the sign bit of Gy.
    """
    gx = _diff(planes, -1)
    gy = _diff(planes, -2)
    m2 = gx * gx + gy * gy
    best_m2, best_gx, best_gy = m2[0], gx[0], gy[0]
    for c in range(1, planes.shape[0]):
        win = m2[c] > best_m2
        best_m2 = np.where(win, m2[c], best_m2)
        best_gx = np.where(win, gx[c], best_gx)
        best_gy = np.where(win, gy[c], best_gy)
    with np.errstate(divide="ignore"):
        m = np.minimum(_F(1) / np.sqrt(best_m2), _F(1e10))
    mag = _F(1) / m
    g = (best_gx * m) * _F(10000)
    g = np.where(np.signbit(best_gy), -g, g)
    orient = acos_table()[g.astype(np.int32) + ACOS_OFFSET]
    return mag, orient


def normalize_magnitude(mag: np.ndarray, smoothed: np.ndarray, norm_const: float) -> np.ndarray:
    """``gradientMagNorm``: ``M * (1/(S+c))`` on the first 4*floor(n/4) elements (column-major), ``M/(S+c)`` after."""
    c = _F(norm_const)
    den = smoothed + c
    out = mag * (_F(1) / den)
    n = mag.size
    n4 = (n // 4) * 4
    if n4 < n:
        flat_idx = np.arange(n).reshape(mag.shape[::-1]).T  # column-major position of each element
        tail = flat_idx >= n4
        out[tail] = mag[tail] / den[tail]
    return out


def grad_mag_norm_planes(planes: np.ndarray, norm_rad: int, norm_const: float) -> tuple[np.ndarray, np.ndarray]:
    """gradientMag.m: magnitude (normalised by its convTri(normRad) average unless normRad is 0) and orientation."""
    mag, orient = grad_mag_planes(planes)
    if norm_rad == 0:
        return mag, orient
    return normalize_magnitude(mag, conv_tri_planes(mag, norm_rad), norm_const), orient


def quantize_orientation(mag: np.ndarray, orient: np.ndarray, bin_size: int, n_orients: int):
    """``gradQuantize`` (interpolating): bins o0, o1 and weights M0, M1 of every pixel."""
    o_mult = _F(n_orients) / PI_F
    norm = (_F(1) / _F(bin_size)) / _F(bin_size)
    o = orient * o_mult
    o0 = o.astype(np.int32)
    od = o - o0.astype(np.float32)
    o0[o0 >= n_orients] = 0
    o1 = o0 + 1
    o1[o1 >= n_orients] = 0
    mm = mag * norm
    m1 = od * mm
    m0 = mm - m1
    return o0, o1, m0, m1


def grad_hist_planes(mag: np.ndarray, orient: np.ndarray, bin_size: int = 4, n_orients: int = 6,
                     soft_bin: int = 0) -> np.ndarray:
    """``gradHist`` with useHog = 0, full = 0 -> ``(n_orients, H/bin, W/bin)`` float32.

    softBin 0: each pixel adds M0 to bin o0 and M1 to bin o1 of its cell; per cell the pixels are summed in the
    C order (column by column, top to bottom inside a column), which float32 bit equality needs.
    softBin 1 (bin > 1): the votes are also split bilinearly between the 4 nearest cells, then the border cells
    are scaled by 8/7 (spec §C5.1); with bin 1 only the 8/7 scaling is added.
    """
    h, w = mag.shape
    hb, wb = h // bin_size, w // bin_size
    h0, w0 = hb * bin_size, wb * bin_size
    o0, o1, m0, m1 = quantize_orientation(mag[:h0, :w0], orient[:h0, :w0], bin_size, n_orients)
    if soft_bin % 2 and bin_size > 1:
        hist = _soft_hist(o0, o1, m0, m1, bin_size, n_orients)
    else:
        hist = np.zeros((n_orients, hb, wb), np.float32)
        for dx in range(bin_size):
            for dy in range(bin_size):
                sl = (slice(dy, h0, bin_size), slice(dx, w0, bin_size))
                _vote(hist, o0[sl], o1[sl], m0[sl], m1[sl])
    if soft_bin % 2:
        border_normalize(hist)
    return hist


def _vote(hist: np.ndarray, b0: np.ndarray, b1: np.ndarray, v0: np.ndarray, v1: np.ndarray) -> None:
    """Add ``v0`` to orientation ``b0`` and ``v1`` to ``b1`` of every cell (``b0 != b1``, so one term each)."""
    zero = _F(0)
    for k in range(hist.shape[0]):
        hist[k] += np.where(b0 == k, v0, zero) + np.where(b1 == k, v1, zero)


def soft_bin_coords(n: int, bin_size: int, rows: bool) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel along one axis: the first of its two cells (-1 = none) and the offset ``d`` into it (float32).

    The C code forms the cell coordinate ``(i + 0.5)/bin - 0.5`` as a float32 running sum; the first cell is -1
    for a negative coordinate (columns) or for the first ``bin // 2`` rows, else the truncated coordinate.
    """
    s_inv = _F(1) / _F(bin_size)
    u = (_F(0) + _F(0.5)) * s_inv - _F(0.5)
    first = np.empty(n, np.int64)
    d = np.empty(n, np.float32)
    for i in range(n):
        lead = i < bin_size // 2 if rows else u < 0
        first[i] = -1 if lead else int(u)
        d[i] = u - _F(first[i])
        u = u + s_inv
    return first, d


def _taps(first: np.ndarray, nb: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each cell: its contributing pixels in increasing order, whether each is the pixel's second cell,
    and a validity mask; as ``(nb, K)`` arrays (padding taps point at pixel 0 and are invalid)."""
    lists: list[list[tuple[int, int]]] = [[] for _ in range(nb)]
    for i, f in enumerate(first.tolist()):
        for second in (0, 1):
            if 0 <= f + second < nb:
                lists[f + second].append((i, second))
    k = max(len(t) for t in lists)
    pix = np.zeros((nb, k), np.int64)
    sec = np.zeros((nb, k), bool)
    valid = np.zeros((nb, k), bool)
    for c, taps in enumerate(lists):
        for j, (i, second) in enumerate(taps):
            pix[c, j], sec[c, j], valid[c, j] = i, second, True
    return pix, sec, valid


def _soft_hist(o0: np.ndarray, o1: np.ndarray, m0: np.ndarray, m1: np.ndarray, bin_size: int,
               n_orients: int) -> np.ndarray:
    """Trilinear votes (softBin odd, bin > 1): every cell sums its pixels' ``weight * M`` column by column.

    Weights ``((1-dx)-dy)+dx*dy``, ``dy-dx*dy``, ``dx-dx*dy``, ``dx*dy`` (float32, as the C code) for the cells
    (first, first), (first, second row), (second col, first), (second, second). Padding taps add +0, which
    leaves the float32 sums unchanged (all votes are >= +0).
    """
    h0, w0 = m0.shape
    hb, wb = h0 // bin_size, w0 // bin_size
    x_first, dx = soft_bin_coords(w0, bin_size, rows=False)
    y_first, dy = soft_bin_coords(h0, bin_size, rows=True)
    xp, x_sec, x_ok = _taps(x_first, wb)
    yp, y_sec, y_ok = _taps(y_first, hb)
    hist = np.zeros((n_orients, hb, wb), np.float32)
    zero = _F(0)
    for jx in range(xp.shape[1]):
        cx = xp[:, jx]
        ddx = dx[cx][None, :]
        for jy in range(yp.shape[1]):
            cy = yp[:, jy]
            ddy = dy[cy][:, None]
            p = ddx * ddy
            right, bottom = x_sec[None, :, jx], y_sec[:, jy, None]
            wt = np.where(right, np.where(bottom, p, ddx - p), np.where(bottom, ddy - p, ((_F(1) - ddx) - ddy) + p))
            wt = np.where(x_ok[None, :, jx] & y_ok[:, jy, None], wt, zero)
            sl = (cy[:, None], cx[None, :])
            _vote(hist, o0[sl], o1[sl], wt * m0[sl], wt * m1[sl])
    return hist


def border_normalize(hist: np.ndarray) -> None:
    """Odd softBin: border cells get 7/8 of the interior weight, so scale column 0, row 0, the last column and
    the last row by ``8.0f/7.0f``, in that order (corners twice, sequentially), in place."""
    f = _F(8.0) / _F(7.0)
    hist[:, :, 0] *= f
    hist[:, 0, :] *= f
    hist[:, :, -1] *= f
    hist[:, -1, :] *= f
