"""chnsPyramid: the multi-scale channel pyramid with power-law approximated scales (spec §4)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Callable, Iterator

import numpy as np

from pdnav_core.acf.channels import chns_compute_planes, im_pad_planes
from pdnav_core.acf.conv import conv_tri_planes
from pdnav_core.acf.options import PyramidOptions
from pdnav_core.acf.resample import resample_planes

# channel slices of the three channel types (colour, gradient magnitude, gradient histogram)
TYPE_SLICES = (slice(0, 3), slice(3, 4), slice(4, None))


def matlab_round(x):
    """MATLAB ``round``: halves away from zero (numpy rounds half to even)."""
    return np.sign(x) * np.floor(np.abs(x) + 0.5)


@dataclass
class Pyramid:
    """Channel pyramid: ``data[i]`` is ``(10, h_i/shrink + 2*pad_r, w_i/shrink + 2*pad_c)`` float32 planes."""

    data: list[np.ndarray]
    scales: np.ndarray  # (n,) float64, nominal scale of each level
    scaleshw: np.ndarray  # (n, 2) float64, exact per-axis (h, w) resize factor of each level
    is_real: np.ndarray  # (n,) bool, computed from pixels (True) or approximated

    @property
    def n_scales(self) -> int:
        return len(self.data)

    def level_hwc(self, i: int) -> np.ndarray:
        """Level ``i`` as ``H x W x C`` (the toolbox's ``P.data{i+1}`` index order)."""
        return np.moveaxis(self.data[i], 0, -1)


def pyramid_scales(h: int, w: int, n_per_oct: int, n_oct_up: int, min_ds: tuple[int, int],
                   shrink: int) -> tuple[np.ndarray, np.ndarray]:
    """getScales of chnsPyramid.m: scales nudged so both sides land near multiples of ``shrink``; float64."""
    if h == 0 or w == 0:
        return np.zeros(0), np.zeros((0, 2))
    ratio = min(h / min_ds[0], w / min_ds[1])
    if ratio <= 0:
        return np.zeros(0), np.zeros((0, 2))
    n = math.floor(n_per_oct * (n_oct_up + math.log2(ratio)) + 1)
    if n <= 0:
        return np.zeros(0), np.zeros((0, 2))
    scales = np.power(2.0, -np.arange(n) / n_per_oct + n_oct_up)
    d0, d1 = (h, w) if h < w else (w, h)
    frac = np.arange(100) * 0.01
    for i, s in enumerate(scales):
        base = matlab_round(d0 * s / shrink) * shrink
        s0 = (base - 0.25 * shrink) / d0
        s1 = (base + 0.25 * shrink) / d0
        ss = frac * (s1 - s0) + s0
        es0 = d0 * ss
        es0 = np.abs(es0 - matlab_round(es0 / shrink) * shrink)
        es1 = d1 * ss
        es1 = np.abs(es1 - matlab_round(es1 / shrink) * shrink)
        scales[i] = ss[int(np.argmin(np.maximum(es0, es1)))]
    keep = np.append(scales[:-1] != scales[1:], True)
    scales = scales[keep]
    scaleshw = np.stack(
        [matlab_round(h * scales / shrink) * shrink / h, matlab_round(w * scales / shrink) * shrink / w], axis=1
    )
    return scales, scaleshw


def real_and_source(n: int, n_approx: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices (0-based) of the computed scales, and for every scale the computed scale it comes from."""
    is_r = np.arange(0, n, n_approx + 1)
    bounds = np.concatenate([[0], (is_r[:-1] + 1 + is_r[1:] + 1) // 2, [n]])
    source = np.empty(n, np.int64)
    for k, r in enumerate(is_r):
        source[bounds[k] : bounds[k + 1]] = r
    return is_r, source


@dataclass(frozen=True)
class PyramidPlan:
    """Everything of a pyramid that depends only on the image size and the options (cached per size)."""

    scales: np.ndarray
    scaleshw: np.ndarray
    real: tuple[int, ...]  # computed scales, in order
    real_sizes: tuple[tuple[int, int], ...]  # their pixel sizes (multiples of shrink)
    approx: tuple[tuple[int, int, int, int, tuple[float, float, float]], ...]  # (i, source, h_cells, w_cells, ratios)
    per_channel_ratios: tuple[np.ndarray, ...]  # per approximated scale: its ratios repeated per channel (10,)


@lru_cache(maxsize=64)
def pyramid_plan(h: int, w: int, opts: PyramidOptions) -> PyramidPlan:
    """The scales, computed/approximated split, level sizes and power-law ratios for an ``h x w`` image."""
    shrink = opts.chns.shrink
    scales, scaleshw = pyramid_scales(h, w, opts.n_per_oct, opts.n_oct_up, opts.min_ds, shrink)
    for a in (scales, scaleshw):
        a.setflags(write=False)
    n = scales.size
    if n == 0:
        return PyramidPlan(scales, scaleshw, (), (), (), ())
    is_r, source = real_and_source(n, opts.n_approx)
    sizes = [tuple(int(v) for v in matlab_round(np.array([h, w]) * scales[i] / shrink) * shrink) for i in is_r]
    approx, per_chan = [], []
    n_types = [3, 1, opts.chns.n_orients]
    for i in range(n):
        if i in set(is_r.tolist()):
            continue
        h1, w1 = (int(v) for v in matlab_round(np.array([h, w]) * scales[i] / shrink))
        ratios = tuple((scales[i] / scales[source[i]]) ** (-opts.lambdas[t]) for t in range(3))
        approx.append((i, int(source[i]), h1, w1, ratios))
        per_chan.append(np.concatenate([np.full(k, r) for k, r in zip(n_types, ratios)]))
    return PyramidPlan(scales, scaleshw, tuple(int(i) for i in is_r), tuple(sizes), tuple(approx), tuple(per_chan))


def _kernels(fast: bool) -> tuple[Callable[..., np.ndarray], Callable[..., np.ndarray]]:
    """(resample, chns_compute) of the numba path or of the numpy reference (:func:`finish_level` picks its
    own smoothing and padding)."""
    if fast:
        from pdnav_core.acf import fast as kernels

        return kernels.resample_planes, kernels.chns_compute_planes
    return resample_planes, chns_compute_planes


def real_inputs(luv: np.ndarray, plan: PyramidPlan, opts: PyramidOptions, fast: bool = True) -> Iterator[np.ndarray]:
    """The LUV image each computed scale of ``plan`` is computed from, in ``plan.real`` order: the image resized
    to that scale, from the half-size image for the scales below it (as chnsPyramid). Lazily, so that a caller
    can start on the full-size one before the others are resized."""
    resample = _kernels(fast)[0]
    h, w = luv.shape[1:]
    img = luv
    for i, (h1, w1) in zip(plan.real, plan.real_sizes):
        img1 = img if (h1, w1) == (h, w) else resample(img, h1, w1, 1.0)
        if plan.scales[i] == 0.5 and (opts.n_approx > 0 or opts.n_per_oct == 1):
            img = img1
        yield img1


def level_group(img: np.ndarray, k: int, plan: PyramidPlan, opts: PyramidOptions,
                fast: bool = True) -> dict[int, np.ndarray]:
    """The final (smoothed, padded) levels of the ``k``-th computed scale, from its input ``img``
    (:func:`real_inputs`), and of every scale approximated from it, by level index. Groups are independent, so
    they can be computed in any order or in parallel."""
    resample, compute = _kernels(fast)
    src_i = plan.real[k]
    data = {src_i: compute(img, opts.chns)}
    for (i, s, h1, w1, ratios), per_chan in zip(plan.approx, plan.per_channel_ratios):
        if s != src_i:
            continue
        if fast:  # one call for all channels, each with its type's ratio
            data[i] = resample(data[src_i], h1, w1, per_chan)
        else:
            data[i] = np.concatenate([resample(data[src_i][sl], h1, w1, ratios[t])
                                      for t, sl in enumerate(TYPE_SLICES)])
    return {i: finish_level(d, opts, fast) for i, d in data.items()}


def finish_level(d: np.ndarray, opts: PyramidOptions, fast: bool = True) -> np.ndarray:
    """A level's last step: convTri(``smooth``) then imPad (colour replicated, the other channels zero)."""
    pr, pc = opts.pad[0] // opts.chns.shrink, opts.pad[1] // opts.chns.shrink
    if fast:
        from pdnav_core.acf import fast as kernels

        return kernels.smooth_pad_planes(d, opts.smooth, pr, pc, 3)
    d = conv_tri_planes(d, opts.smooth)
    return np.concatenate([im_pad_planes(d[TYPE_SLICES[0]], pr, pc, True), im_pad_planes(d[3:], pr, pc, False)],
                          axis=0)


def empty_pyramid(plan: PyramidPlan) -> Pyramid:
    """A pyramid of ``plan``'s scales whose ``data`` is still to be filled (``None`` per level)."""
    n = plan.scales.size
    real = np.zeros(n, bool)
    real[list(plan.real)] = True
    return Pyramid([None] * n, plan.scales, plan.scaleshw, real)


def chns_pyramid_luv(luv: np.ndarray, opts: PyramidOptions = PyramidOptions(), fast: bool = True) -> Pyramid:
    """chnsPyramid on ``(3, H, W)`` float32 LUV planes (the image is converted to LUV once, before any resize)."""
    plan = pyramid_plan(*luv.shape[1:], opts)
    pyr = empty_pyramid(plan)
    for k, img in enumerate(real_inputs(luv, plan, opts, fast)):
        for i, level in level_group(img, k, plan, opts, fast).items():
            pyr.data[i] = level
    return pyr
