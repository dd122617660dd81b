"""Cut the CNN's 64x64 input crops out of a frame, one per proposal.

An ACF box is the person's extent (``modelDs`` = 100 x 41 for the INRIA models); the detector itself scores the
larger padded window (``modelDsPad`` = 128 x 64) centred on it. The verifier sees that same padded window, resized
to 64 x 64: this is exactly the 64x128 window of the INRIA training crops, so training and inference crops agree.
Windows reaching outside the image are filled by replicating the border pixels (as the toolbox's ``bbApply('crop',
..., 'replicate')`` does when it samples training windows), so the network never sees a black frame edge.

Resampling, and why: a window several times larger than 64 px must be low-pass filtered before it is sampled, or
thin structures alias. A single ``cv2.resize(INTER_AREA)`` per crop does that, but slowly: non-integer factors
take OpenCV's general path. Instead the frame is halved, with exact 2:1 box averages, as often per axis as the
windows need (both axes: ``INTER_AREA`` at factor 2, its fast path; rows only: the mean of row pairs), each level
built once per frame; each window is then read from the level where its factor is in [1, 2) with one bilinear
``warpAffine`` (border replication built in), which still touches every source pixel. ``pdnav bench verifier``
times both in the same call (:func:`pdnav_core.bench.verifier.bench_crops`; figures in ``results/verifier.json``).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from pdnav_core.errors import InputError

#: Padded window / object box size ratio (height, width) of the INRIA ACF models: 128/100 and 64/41.
DEFAULT_CONTEXT: tuple[float, float] = (128.0 / 100.0, 64.0 / 41.0)


def proposal_windows(boxes: np.ndarray, context: tuple[float, float] = DEFAULT_CONTEXT) -> np.ndarray:
    """ACF boxes ``[x y w h ...]`` (1-based toolbox coordinates) -> 0-based windows ``[x0 y0 w h]``, scaled about
    the box centre by ``context`` (height, width factors)."""
    b = np.asarray(boxes, dtype=np.float64)
    if b.ndim != 2 or b.shape[1] < 4:
        raise InputError(f"boxes must be an (n, >=4) array [x y w h ...], got shape {b.shape}")
    ch, cw = context
    cx = b[:, 0] - 1.0 + b[:, 2] / 2.0
    cy = b[:, 1] - 1.0 + b[:, 3] / 2.0
    w = b[:, 2] * cw
    h = b[:, 3] * ch
    return np.stack([cx - w / 2.0, cy - h / 2.0, w, h], axis=1)


class HalvingPyramid:
    """The frame box-averaged 2:1 ``kx`` times across and ``ky`` times down, each level built on first use.

    Pixel ``i`` of an axis halved ``k`` times covers source pixels ``[i 2^k, (i+1) 2^k)`` (an odd last row or
    column is dropped), so level coordinates are source coordinates divided by ``2^k``.
    """

    def __init__(self, image: np.ndarray) -> None:
        self._levels: dict[tuple[int, int], np.ndarray] = {(0, 0): image}

    def level(self, kx: int, ky: int) -> np.ndarray:
        if (kx, ky) not in self._levels:
            if kx > 0 and ky > 0:  # both axes: OpenCV's integer-factor INTER_AREA path (fast)
                src = self.level(kx - 1, ky - 1)
                h, w = src.shape[0] // 2, src.shape[1] // 2
                lvl = cv2.resize(src[: 2 * h, : 2 * w], (w, h), interpolation=cv2.INTER_AREA)
            elif ky > 0:  # rows only: mean of even and odd rows (strided views, no copy)
                src = self.level(kx, ky - 1)
                h = src.shape[0] // 2
                lvl = cv2.addWeighted(src[0 : 2 * h : 2], 0.5, src[1 : 2 * h : 2], 0.5, 0.0)
            else:  # columns only (windows wider than tall: rare)
                src = self.level(kx - 1, ky)
                w = src.shape[1] // 2
                lvl = cv2.resize(src[:, : 2 * w], (w, src.shape[0]), interpolation=cv2.INTER_AREA)
            self._levels[(kx, ky)] = lvl
        return self._levels[(kx, ky)]


def _halvings(extent: float, size: int, axis_len: int) -> int:
    """How often to halve an axis so that ``extent`` source pixels map onto ``size`` with a factor in [1, 2)."""
    k = int(math.floor(math.log2(extent / size))) if extent >= size else 0
    return min(k, max(int(math.floor(math.log2(axis_len))), 0))


def crop_windows(image: np.ndarray, windows: np.ndarray, size: int = 64) -> np.ndarray:
    """Crop each 0-based window ``[x0 y0 w h]`` (pixel edges, may be fractional or outside the image), pad it by
    border replication where it leaves the image, and resample it to ``size x size`` (anti-aliased when shrinking).

    Returns an (n, size, size, 3) uint8 array.
    """
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise InputError(f"image must be an HxWx3 uint8 array, got shape {image.shape} dtype {image.dtype}")
    win = np.asarray(windows, dtype=np.float64).reshape(-1, 4)
    if not np.all(np.isfinite(win)):
        raise InputError("crop windows contain NaN or inf")
    if np.any(win[:, 2:] <= 0):
        raise InputError("crop windows must have positive width and height")
    out = np.empty((len(win), size, size, 3), dtype=np.uint8)
    pyramid = HalvingPyramid(image)
    ih, iw = image.shape[:2]
    for i, (x0, y0, w, h) in enumerate(win):
        kx, ky = _halvings(w, size, iw), _halvings(h, size, ih)
        fx, fy = 2.0**kx, 2.0**ky
        sx, sy = w / size, h / size
        # Output pixel centre u + 0.5 sits at source x0 + (u + 0.5) sx, i.e. level pixel (x0 + (u + 0.5) sx) / fx - 0.5.
        m = np.array([[sx / fx, 0.0, (x0 + 0.5 * sx) / fx - 0.5], [0.0, sy / fy, (y0 + 0.5 * sy) / fy - 0.5]])
        cv2.warpAffine(pyramid.level(kx, ky), m, (size, size), dst=out[i],
                       flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REPLICATE)
    return out


def crop_proposals(
    image: np.ndarray, boxes: np.ndarray, size: int = 64, context: tuple[float, float] = DEFAULT_CONTEXT
) -> np.ndarray:
    """The verifier's input for each ACF box of ``image``: (n, size, size, 3) uint8."""
    return crop_windows(image, proposal_windows(boxes, context), size)
