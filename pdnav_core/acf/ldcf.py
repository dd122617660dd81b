"""LDCF: the decorrelating filters of every pyramid level and the 2x halving after them (spec §C9), numpy reference.

pdnav's own small LDCF model skips the halving: it scans the filtered level at the pyramid's shrink, so that it
shares the 100-px model's shrink-4 pyramid (``DetectorOptions.ldcf_halve`` False).

acfDetect convolves each level (``C x h x w``) with ``n_filters`` banks of ``w x w`` kernels, one per channel
(output channel ``j`` = input channel ``j mod C`` with bank ``j div C``), as MATLAB ``conv2(·, K, 'same')``, then
halves the ``C*n_filters``-channel result with ``imResample(·, 0.5)``. The reference build evaluates the
convolution as BLAS ``saxpy`` updates with fused multiply-adds, in one order (source column ascending, then
source row descending): the only FMA in the whole detector. Here the FMA is computed exactly in float64
(:func:`fma32`); the numba path (``fast.ldcf_planes``) uses the hardware/LLVM ``fma`` instead.

:func:`decorrelation_filters` learns the filters for training (the toolbox's ``chnsCorrelation``).
"""

from __future__ import annotations

import numpy as np

from pdnav_core.acf.pyramid import matlab_round
from pdnav_core.acf.resample import resample_planes

_F = np.float32


def fma32(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """``fmaf(a, b, c)`` on float32 arrays: ``a*b + c`` rounded once to float32.

    ``a*b`` is exact in float64; the float64 sum ``s`` and its exact error ``e`` (TwoSum) give ``a*b + c``
    rounded to odd (``s`` moved one float64 ulp towards ``e`` when inexact and even), which then rounds to
    float32 correctly (53 >= 24 + 2 bits), so no double-rounding error can occur.
    """
    p = a.astype(np.float64) * b.astype(np.float64)
    c64 = c.astype(np.float64)
    s = p + c64
    bb = s - p
    e = (p - (s - bb)) + (c64 - bb)
    bits = s.view(np.int64)
    to_odd = (e != 0) & ((bits & 1) == 0)
    s = np.where(to_odd, np.nextafter(s, np.where(e > 0, np.inf, -np.inf)), s)
    return s.astype(np.float32)


def conv2_same_fma(x: np.ndarray, k: np.ndarray) -> np.ndarray:
    """MATLAB ``conv2(x, k, 'same')`` of one float32 plane as the reference computes it (spec §C9.2).

    ``D[r, s] = sum_{u, v} k[u, v] * x[r + o - u, s + o - v]`` with ``o = w // 2``, zero outside ``x``; the terms
    are fused in the order ``v = w-1 .. 0`` (outer), ``u = 0 .. w-1`` (inner), starting from +0. Terms outside
    ``x`` are added as ``k * 0``, which leaves the sum's bits unchanged (it never becomes -0).
    """
    kw = k.shape[0]
    o = kw // 2
    h, w = x.shape
    xp = np.zeros((h + 2 * o, w + 2 * o), np.float32)
    xp[o:o + h, o:o + w] = x
    acc = np.zeros((h, w), np.float32)
    for v in range(kw - 1, -1, -1):
        for u in range(kw):
            r0, c0 = 2 * o - u, 2 * o - v
            acc = fma32(np.full((h, w), k[u, v], np.float32), xp[r0:r0 + h, c0:c0 + w], acc)
    return acc


def halved_size(h: int, w: int) -> tuple[int, int]:
    """``imResample(·, 0.5)`` target size: MATLAB ``round`` of half of each side (121 -> 61)."""
    return int(matlab_round(0.5 * h)), int(matlab_round(0.5 * w))


def ldcf_planes(level: np.ndarray, filters: np.ndarray, halve: bool = True) -> np.ndarray:
    """One pyramid level ``(C, h, w)`` -> the ``(C*n, round(h/2), round(w/2))`` float32 array the cascade scans
    (``halve`` False: the filtered ``(C*n, h, w)`` itself, for a model scanning at the pyramid's shrink).

    ``filters`` is the toolbox's ``opts.filters``, ``w x w x C x n`` (MATLAB index order).
    """
    n_chn, h, w = level.shape
    n_filters = filters.shape[3]
    out = np.empty((n_chn * n_filters, h, w), np.float32)
    for j in range(n_chn * n_filters):
        out[j] = conv2_same_fma(level[j % n_chn], filters[:, :, j % n_chn, j // n_chn])
    if not halve:
        return out
    return resample_planes(out, *halved_size(h, w), 1.0)


def decorrelation_filters(chns: np.ndarray, width: int, n_filters: int) -> np.ndarray:
    """LDCF filters from training windows' channels ``(N, C, h, w)``: per channel, the top ``n_filters``
    eigenvectors of the ``width x width`` local covariance (Nam, Dollar & Han, NIPS 2014; ``chnsCorrelation``).

    Per channel: subtract the mean over all windows, take each window's circular autocorrelation (Wiener-Khinchin:
    ``ifft2(|fft2|^2)``), average it over the windows whose mean exceeds 1/50 (all windows if none does), read
    the covariance of two patch positions ``p, q`` as the autocorrelation at ``p - q``, and keep the
    eigenvectors of the largest eigenvalues, flipped in both axes so that conv2 with them is a correlation with
    the eigenvector. Returns float32 ``width x width x C x n_filters`` (the toolbox's ``opts.filters``).
    Eigenvector signs are arbitrary (as in MATLAB's ``eig``); boosting is indifferent to them.
    """
    n, n_chn, h, w = chns.shape
    if width > min(h, w) or n_filters > width * width or n == 0:
        raise ValueError(f"cannot learn {n_filters} filters of {width}x{width} from {n} windows of {h}x{w}")
    wp = 2 * width - 1
    r0, c0 = h // 2 - width + 1, w // 2 - width + 1
    a = np.arange(width)
    pr, pc = np.tile(a, width), np.repeat(a, width)  # patch positions in column-major order
    out = np.zeros((width, width, n_chn, n_filters), np.float32)
    for i in range(n_chn):
        x = chns[:, i].astype(np.float64)
        mus = x.mean(axis=(1, 2))
        spectrum = np.abs(np.fft.fft2(x - mus.mean(), axes=(1, 2))) ** 2
        auto = np.fft.fftshift(np.fft.ifft2(spectrum, axes=(1, 2)).real, axes=(1, 2))[:, r0:r0 + wp, c0:c0 + wp]
        keep = mus > 1 / 50
        sig = auto[keep if keep.any() else slice(None)].mean(axis=0)
        cov = sig[width - 1 + pr[:, None] - pr[None, :], width - 1 + pc[:, None] - pc[None, :]]
        vals, vecs = np.linalg.eigh((cov + cov.T) / 2)
        top = vecs[:, np.argsort(-vals, kind="stable")[:n_filters]]
        out[:, :, i, :] = top.reshape(width, width, n_filters, order="F")[::-1, ::-1]
    return out
