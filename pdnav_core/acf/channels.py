"""chnsCompute and the public single-image channel functions (``H x W x C`` arrays, MATLAB index order).

``fast=True`` (the default) runs the numba kernels of :mod:`pdnav_core.acf.fast`; ``fast=False`` runs the numpy
reference of the toolbox's "exact" build. Both give the same bits (checked by the parity tests).
"""

from __future__ import annotations

import numpy as np

from pdnav_core.acf.color import input_nrm, rgb_planes_to_luv
from pdnav_core.acf.conv import conv_tri_planes
from pdnav_core.acf.gradient import grad_hist_planes, grad_mag_norm_planes
from pdnav_core.acf.options import ChnsOptions
from pdnav_core.acf.resample import resample_planes
from pdnav_core.errors import InputError

_F = np.float32


def to_planes(x: np.ndarray) -> np.ndarray:
    """``H x W`` or ``H x W x C`` -> contiguous ``(C, H, W)`` planes."""
    if x.ndim == 2:
        return np.ascontiguousarray(x[None])
    if x.ndim == 3:
        return np.ascontiguousarray(np.moveaxis(x, -1, 0))
    raise InputError(f"expected an H x W or H x W x C array, got shape {x.shape}")


def from_planes(p: np.ndarray, like_ndim: int = 3) -> np.ndarray:
    """``(C, H, W)`` planes -> ``H x W x C`` (or ``H x W`` when ``like_ndim`` is 2)."""
    if like_ndim == 2:
        return p[0]
    return np.ascontiguousarray(np.moveaxis(p, 0, -1))


def _float32(x: np.ndarray, name: str) -> np.ndarray:
    if not isinstance(x, np.ndarray) or x.dtype != np.float32:
        raise InputError(f"{name} must be a float32 numpy array, got {getattr(x, 'dtype', type(x))}")
    return x


def im_pad_planes(p: np.ndarray, rows: int, cols: int, replicate: bool) -> np.ndarray:
    """imPad: ``rows`` rows top and bottom, ``cols`` columns left and right, edge-replicated or zero."""
    width = [(0, 0)] * (p.ndim - 2) + [(rows, rows), (cols, cols)]
    return np.pad(p, width, mode="edge" if replicate else "constant")


def chns_compute_planes(luv: np.ndarray, opts: ChnsOptions = ChnsOptions(), fast: bool = False) -> np.ndarray:
    """chnsCompute on ``(3, H, W)`` float32 LUV planes -> ``(10, H/shrink, W/shrink)`` float32 (unsmoothed, unpadded).

    Steps (spec §5, §C5): crop to multiples of shrink, convTri(colour, color_smooth) (0 = the input itself),
    gradient magnitude of the smoothed colour (normalised), orientation histogram per cell (softBin 0 or 1),
    shrink x area reduction of colour and magnitude.
    """
    if fast:
        from pdnav_core.acf import fast as kernels

        return kernels.chns_compute_planes(luv, opts)
    s = opts.shrink
    h, w = (luv.shape[1] // s) * s, (luv.shape[2] // s) * s
    if h == 0 or w == 0:
        raise InputError(f"image {luv.shape[1]}x{luv.shape[2]} is smaller than one {s}x{s} cell")
    luv = luv[:, :h, :w]
    smooth = conv_tri_planes(luv, opts.color_smooth)
    mag, orient = grad_mag_norm_planes(smooth, opts.norm_rad, opts.norm_const)
    hist = grad_hist_planes(mag, orient, opts.bin_size, opts.n_orients, opts.soft_bin)
    out = np.empty((opts.n_channels, h // s, w // s), np.float32)
    out[0:3] = resample_planes(smooth, h // s, w // s, 1.0)
    out[3] = resample_planes(mag[None], h // s, w // s, 1.0)[0]
    hb, wb = h // opts.bin_size, w // opts.bin_size
    if (hb, wb) != (h // s, w // s):
        hist = resample_planes(hist, h // s, w // s, 1.0)
    out[4:] = hist
    return out


def rgb_to_luv(rgb: np.ndarray, fast: bool = True) -> np.ndarray:
    """rgbConvert(I, 'luv'): ``H x W x 3`` uint8 (or float in [0, 1]) RGB -> ``H x W x 3`` float32 LUV."""
    if not isinstance(rgb, np.ndarray) or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise InputError(f"rgb_to_luv expects an H x W x 3 array, got {getattr(rgb, 'shape', type(rgb))}")
    if rgb.dtype != np.uint8 and rgb.dtype not in (np.float32, np.float64):
        raise InputError(f"rgb_to_luv expects uint8 or float input, got {rgb.dtype}")
    if fast:
        from pdnav_core.acf import fast as kernels

        return from_planes(kernels.rgb_to_luv_planes(rgb, input_nrm(rgb.dtype)))
    return from_planes(rgb_planes_to_luv(to_planes(rgb), input_nrm(rgb.dtype)))


def conv_tri(x: np.ndarray, r: float, fast: bool = True) -> np.ndarray:
    """convTri(I, r) on an ``H x W`` or ``H x W x C`` float32 array (each channel separately)."""
    x = _float32(x, "conv_tri input")
    planes = to_planes(x)
    if fast:
        from pdnav_core.acf import fast as kernels

        return from_planes(kernels.conv_tri_planes(planes, r), x.ndim)
    return from_planes(conv_tri_planes(planes, r), x.ndim)


def im_resample(x: np.ndarray, h: int, w: int, nrm: float = 1.0, fast: bool = True) -> np.ndarray:
    """imResampleMex(A, h, w, nrm) on an ``H x W [x C]`` float32 or uint8 array.

    uint8 input is resampled in float32 and written back as ``uint8(trunc(v + 0.5))`` (the mex's rounding);
    note that imResample.m (not the mex) returns the input unchanged when the size is already right.
    """
    if not isinstance(x, np.ndarray) or x.dtype not in (np.float32, np.uint8):
        raise InputError(f"im_resample expects a float32 or uint8 array, got {getattr(x, 'dtype', type(x))}")
    if h < 1 or w < 1 or x.shape[0] < 1 or x.shape[1] < 1:
        raise InputError(f"im_resample cannot resample {x.shape[:2]} to {(h, w)}")
    planes = to_planes(x).astype(np.float32, copy=False)
    if fast:
        from pdnav_core.acf import fast as kernels

        out = kernels.resample_planes(planes, h, w, nrm)
    else:
        out = resample_planes(planes, h, w, nrm)
    if x.dtype == np.uint8:
        out = np.clip(np.floor(out.astype(np.float64) + 0.5), 0, 255).astype(np.uint8)
    return from_planes(out, x.ndim)


def chns_compute(luv: np.ndarray, opts: ChnsOptions = ChnsOptions(), fast: bool = True) -> np.ndarray:
    """chnsCompute on an ``H x W x 3`` float32 LUV image -> ``(H/shrink) x (W/shrink) x 10`` float32 channels.

    Channel order L, U, V, gradient magnitude, orientation bins 0..5; no smoothing or padding (acfTrain
    applies ``conv_tri(chns, 1)`` itself; the pyramid adds both).
    """
    luv = _float32(luv, "chns_compute input")
    if luv.ndim != 3 or luv.shape[2] != 3:
        raise InputError(f"chns_compute expects H x W x 3 LUV, got shape {luv.shape}")
    return from_planes(chns_compute_planes(to_planes(luv), opts, fast))
