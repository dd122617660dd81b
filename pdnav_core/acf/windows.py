"""Training windows for ACF: geometry, replicate-padded cropping and resizing (ACF_SPEC §14.2).

Boxes are the toolbox's ``[x, y, w, h]``, 1-based (``[1, 1, W, H]`` is the whole image). A window is the
object box (``modelDs`` = 100 x 41, height x width) enlarged about its centre to ``modelDsBig`` =
192 x 128, cropped with edge replication outside the image (``bbApply crop``: first pixel
``round(xy + 0.5 - eps)``, size ``round(wh)``) and resized to exactly 192 x 128 with the toolbox's
bilinear ``imResample`` (uint8 in and out).

**Positives from the INRIA 96x160 crops.** Each crop (W x H = 96 x 160) is the INRIA 64 x 128 window
with a 16-px margin; the person is ~96 px tall and centred, so the crop centre is the person centre:
``(1 + 96/2, 1 + 160/2) = (49, 81)`` in 1-based box coordinates. The toolbox's ground-truth box after
``squarify`` (aspect 0.41) is therefore ``h = 96, w = 0.41*96 = 39.36`` about that centre. Enlarged by
``modelDsBig ./ modelDs = [1.92, 3.1220]`` it becomes ``w x h = 122.88 x 184.32`` at ``x = -12.44,
y = -11.16``, i.e. crop columns -12..110 and rows -11..172 (1-based): 13/14 replicated columns
left/right and 12/12 rows top/bottom, then resized from 123 x 184 to 128 x 192. In the window the person
is then 100 px tall, centred, exactly where ``modelDs`` sits inside ``modelDsPad`` (128 x 64), as for the
toolbox's own windows. **Flips**: the folder already holds the left-right mirror of every crop (1208
windows + 1208 mirrors), which is what the toolbox's ``pJitter.flip = 1`` would add, so the 2416 crops
are used as they are and no further flip is applied (flipping again would count every window twice).

**Vertical centre, measured.** "Centred" is only nominal: running the toolbox detector on 202 of the
crops (upsampled 2x, replicate-bordered) puts the median person centre at (48.3, 78.6), i.e. 2.4 px above
the crop centre, with median height 92-94 px (the pyramid quantises heights in 9 % steps). Trained with
the nominal centre, our detections sat 2 % of the person height lower on TUD than the toolbox's. So the
positives use the box centred at ``y = 81 + INRIA_CROP_DY = 78.6`` (x stays at the symmetric 49, since
every crop's mirror is in the set); the height stays 96. The crop rows then become -13..170.

**Part-of-person negatives** (optional, not in the toolbox): the head-and-torso and the legs of every
crop, each a window whose object box is 0.7 x the person (IoU 0.49, i.e. a false positive under the
Caltech rule). They target the detector's high-scoring boxes on the lower or upper body of a person.

**The small (50-px) model** (``modelDs`` 50 x 20.5, ``modelDsPad`` 64 x 32, the toolbox's Caltech geometry)
uses the same window regions resampled to 96 x 64 (:func:`train_window_hw`): the person is then 50 px tall.

**Too-big negatives** (optional, not in the toolbox): per crop, the window of a box 1.45 x the person about
its centre (IoU 0.48). They target boxes far too tall for the person inside (the top false positives on
TUD-Campus are such boxes, 1.4 x the person). The scored 128 x 64 region then needs 9 replicated rows above
and below the crop.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from pdnav_core.errors import InputError
from pdnav_core.io.frames import images_under, read_image

#: Object size inside the window (rows, cols) = toolbox ``modelDs``.
MODEL_DS = (100.0, 41.0)
#: Training window size (rows, cols) = toolbox ``modelDsBig`` = max(8*shrink, modelDsPad) + max(2, 64/shrink)*shrink.
MODEL_DS_BIG = (192, 128)
#: Person height (px) and crop size (W, H) of the INRIA normalised positives.
INRIA_CROP_PERSON_H = 96.0
INRIA_CROP_WH = (96, 160)
#: Vertical offset (px) of the person centre from the crop centre, measured (see the module docstring).
INRIA_CROP_DY = -2.4

_EPS = 2.220446049250313e-16


def matlab_round(x: np.ndarray | float) -> np.ndarray:
    """MATLAB ``round``: halves away from zero."""
    a = np.asarray(x, dtype=np.float64)
    return np.sign(a) * np.floor(np.abs(a) + 0.5)


def model_ds_big(model_ds_pad: tuple[int, int] = (128, 64), shrink: int = 4) -> tuple[int, int]:
    """``modelDsBig = max(8*shrink, modelDsPad) + max(2, ceil(64/shrink))*shrink`` (rows, cols)."""
    extra = max(2, math.ceil(64 / shrink)) * shrink
    return tuple(int(max(8 * shrink, d) + extra) for d in model_ds_pad)  # type: ignore[return-value]


def train_window_hw(model_ds_pad: tuple[int, int]) -> tuple[int, int]:
    """The training window (rows, cols) of a model whose scanned window is ``model_ds_pad``: ``MODEL_DS_BIG``
    scaled with it (192 x 128 for 128 x 64; 96 x 64 for the small model's 64 x 32), so the object sits at the
    same relative place and every window region is the same as for the INRIA model."""
    f = model_ds_pad[0] / 128
    hw = (MODEL_DS_BIG[0] * f, MODEL_DS_BIG[1] * f)
    if model_ds_pad[1] * 2 != model_ds_pad[0] or any(v != int(v) for v in hw):
        raise InputError(f"model_ds_pad {model_ds_pad} must be 2:1 and a multiple of 128 x 64 / 8")
    return int(hw[0]), int(hw[1])


def resize_boxes(bbs: np.ndarray, hr: float, wr: float) -> np.ndarray:
    """Scale boxes about their centres by hr (height) and wr (width) (``bbApply resize``)."""
    b = np.array(bbs, dtype=np.float64).reshape(-1, 4)
    nw, nh = b[:, 2] * wr, b[:, 3] * hr
    b[:, 0] -= (nw - b[:, 2]) / 2
    b[:, 1] -= (nh - b[:, 3]) / 2
    b[:, 2], b[:, 3] = nw, nh
    return b


def squarify(bbs: np.ndarray, aspect: float) -> np.ndarray:
    """Keep each box's height and set its width to ``aspect * h`` about the centre (``squarify`` flag 3)."""
    b = np.array(bbs, dtype=np.float64).reshape(-1, 4)
    nw = b[:, 3] * aspect
    b[:, 0] -= (nw - b[:, 2]) / 2
    b[:, 2] = nw
    return b


def window_boxes(obj_boxes: np.ndarray, model_ds: tuple[float, float] = MODEL_DS,
                 big: tuple[int, int] = MODEL_DS_BIG) -> np.ndarray:
    """Object boxes (modelDs-shaped) grown to training-window boxes (``modelDsBig ./ modelDs``)."""
    return resize_boxes(obj_boxes, big[0] / model_ds[0], big[1] / model_ds[1])


def _resize_u8(patch: np.ndarray, out_hw: tuple[int, int]) -> np.ndarray:
    """uint8 bilinear resize with the toolbox's imResample (the engine's uint8 path)."""
    if patch.shape[:2] == tuple(out_hw):
        return patch
    from pdnav_core.acf.channels import im_resample

    return im_resample(patch, out_hw[0], out_hw[1])


def crop_window(img: np.ndarray, box: np.ndarray, out_hw: tuple[int, int] = MODEL_DS_BIG) -> np.ndarray:
    """Crop ``box`` ([x y w h], 1-based) from an H x W x 3 uint8 image with edge replication, resize to out_hw."""
    x, y, w, h = (float(v) for v in box)
    c0 = int(matlab_round(x + 0.5 - _EPS))
    r0 = int(matlab_round(y + 0.5 - _EPS))
    nw, nh = int(matlab_round(w)), int(matlab_round(h))
    if nw < 1 or nh < 1:
        raise InputError(f"crop box {box} is empty")
    rows = np.clip(np.arange(r0, r0 + nh) - 1, 0, img.shape[0] - 1)
    cols = np.clip(np.arange(c0, c0 + nw) - 1, 0, img.shape[1] - 1)
    patch = np.ascontiguousarray(img[rows[:, None], cols[None, :]])
    return _resize_u8(patch, out_hw)


def inria_crop_box(crop_wh: tuple[int, int] = INRIA_CROP_WH, person_h: float = INRIA_CROP_PERSON_H,
                   dy: float = 0.0, model_ds: tuple[float, float] = MODEL_DS) -> np.ndarray:
    """The squarified person box of an INRIA normalised crop: height ``person_h`` about the crop centre,
    moved down by ``dy`` pixels (negative = up)."""
    cw, ch = crop_wh
    h = person_h
    w = h * model_ds[1] / model_ds[0]
    cx, cy = 1 + cw / 2, 1 + ch / 2 + dy
    return np.array([cx - w / 2, cy - h / 2, w, h])


def negative_grid_boxes(h: int, w: int, n: int = 25, model_ds: tuple[float, float] = MODEL_DS) -> np.ndarray:
    """Up to ``n`` modelDs boxes on a regular grid over an h x w image (stage-0 negatives, ``sampleWins``)."""
    mh, mw = model_ds
    if h < mh or w < mw:
        return np.zeros((0, 4))
    ny0 = math.sqrt(n * h / w)
    nx, ny = math.ceil(n / ny0), math.ceil(ny0)
    xs = np.linspace(1, w - mw, nx)
    ys = np.linspace(1, h - mh, ny)
    gx, gy = np.meshgrid(xs, ys)  # column-major flattening below = MATLAB's (:) order
    xy = np.stack([gx.ravel(order="F"), gy.ravel(order="F")], axis=1)[:n]
    return np.column_stack([xy, np.full(len(xy), mw), np.full(len(xy), mh)])


def inria_part_windows(folder: Path, limit: int | None = None, dy: float = INRIA_CROP_DY,
                       frac: float = 0.7, out_hw: tuple[int, int] = MODEL_DS_BIG) -> np.ndarray:
    """Part-of-person negatives: per crop, a squarified box ``frac`` of the person's height at the top
    (head and torso) and one at the bottom (legs). With frac 0.7 each has IoU 0.49 with the person box,
    so a detection there is a false positive under the IoU >= 0.5 rule. N x out_hw x 3 uint8."""
    files = images_under(folder)
    if limit is not None:
        files = files[:limit]
    person = inria_crop_box(dy=dy)
    h = person[3] * frac
    w = h * MODEL_DS[1] / MODEL_DS[0]
    cx = person[0] + person[2] / 2
    parts = np.array([[cx - w / 2, person[1], w, h], [cx - w / 2, person[1] + person[3] - h, w, h]])
    boxes = window_boxes(parts)
    out = np.empty((len(files) * 2, *out_hw, 3), dtype=np.uint8)
    for i, f in enumerate(files):
        img = read_image(f)
        for j, b in enumerate(boxes):
            out[2 * i + j] = crop_window(img, b, out_hw)
    return out


def inria_big_windows(folder: Path, limit: int | None = None, dy: float = INRIA_CROP_DY,
                      scale: float = 1.45, out_hw: tuple[int, int] = MODEL_DS_BIG) -> np.ndarray:
    """Too-big negatives: per crop, the window of a squarified box ``scale`` x the person about its centre
    (IoU ``1 / scale**2`` = 0.48 at 1.45: a false positive under the IoU >= 0.5 rule). N x out_hw x 3 uint8."""
    files = images_under(folder)
    if limit is not None:
        files = files[:limit]
    person = inria_crop_box(dy=dy)
    cx, cy = person[0] + person[2] / 2, person[1] + person[3] / 2
    w, h = person[2] * scale, person[3] * scale
    box = window_boxes(np.array([[cx - w / 2, cy - h / 2, w, h]]))[0]
    out = np.empty((len(files), *out_hw, 3), dtype=np.uint8)
    for i, f in enumerate(files):
        out[i] = crop_window(read_image(f), box, out_hw)
    return out


def jitter_shifts(n_trn: int = 1, m_trn: float = 0.0) -> np.ndarray:
    """Translations (dx, dy) of the toolbox's ``jitterImage``: ``linspace(-mTrn, mTrn, nTrn)`` on each axis."""
    if n_trn < 1:
        raise InputError(f"n_trn must be >= 1, got {n_trn}")
    t = np.linspace(-m_trn, m_trn, n_trn) if n_trn > 1 else np.zeros(1)
    dx, dy = np.meshgrid(t, t)
    return np.column_stack([dx.ravel(order="F"), dy.ravel(order="F")])


def inria_positive_windows(folder: Path, limit: int | None = None, dy: float = INRIA_CROP_DY,
                           shifts: np.ndarray | None = None, out_hw: tuple[int, int] = MODEL_DS_BIG) -> np.ndarray:
    """All INRIA 96x160 crops of ``folder`` as N x out_hw x 3 uint8 training windows (no extra flips).

    ``dy`` is the person centre's vertical offset from the crop centre; ``shifts`` (k x 2, crop pixels,
    default one zero shift) jitters every crop's box, giving k windows per crop, crop-major. A smaller
    ``out_hw`` (e.g. 96 x 64 for the 50-px model) resamples the same window region to it in one imResample.
    """
    files = images_under(folder)
    if limit is not None:
        files = files[:limit]
    shifts = np.zeros((1, 2)) if shifts is None else np.asarray(shifts, dtype=np.float64).reshape(-1, 2)
    box = window_boxes(inria_crop_box(dy=dy))[0]
    boxes = box[None, :] + np.column_stack([shifts, np.zeros((len(shifts), 2))])
    out = np.empty((len(files) * len(boxes), *out_hw, 3), dtype=np.uint8)
    for i, f in enumerate(files):
        img = read_image(f)
        if img.shape[:2] != (INRIA_CROP_WH[1], INRIA_CROP_WH[0]):
            raise InputError(f"{f}: expected a {INRIA_CROP_WH[0]}x{INRIA_CROP_WH[1]} INRIA crop, got "
                             f"{img.shape[1]}x{img.shape[0]}")
        for j, b in enumerate(boxes):
            out[i * len(boxes) + j] = crop_window(img, b, out_hw)
    return out
