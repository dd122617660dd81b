"""Score calibration of the default detector's small model against its large one (:mod:`pdnav_core.acf.pair`).

The two models' windows go through one NMS and one ranking, so a score must mean the same for both: otherwise
the large model's too-big box on a 75-px person (its smallest boxes are 100 px) outranks the small model's
right-sized one, or the small model's false positives outrank the large model's people. The small model's
scores are shifted by one offset ``c``, chosen on annotated scenes that are not an evaluation set (the INRIA
training scenes, resized so that most people are 50-130 px): the offset with the lowest ``reasonable`` LAMR of
the pair there, from a grid. The shift is baked into the small model (:func:`with_score_offset`), so the
shipped file is an ordinary model.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from pdnav_core.acf.model import AcfModel
from pdnav_core.acf.nms import bb_nms
from pdnav_core.errors import InputError


def with_score_offset(model: AcfModel, offset: float) -> AcfModel:
    """A copy of ``model`` whose every window score is ``offset`` higher, with the same soft-cascade decisions:
    the first tree's leaves and the rejection threshold ``casc_thr`` both move by ``offset``."""
    hs = model.hs.copy()
    leaves = model.child[:, 0] == 0
    hs[leaves, 0] += np.float32(offset)
    opts = replace(model.opts, casc_thr=float(model.opts.casc_thr + offset))
    info = {**model.info, "score_offset": float(model.info.get("score_offset", 0.0)) + float(offset)}
    return replace(model, hs=hs, opts=opts, info=info)


def calibration_frames(scenes: list[tuple[Path, Path]], scale: float):
    """``(rgb, gt boxes, gt ignore)`` of every annotated scene resized by ``scale`` (truncated people: ignore)."""
    from pdnav_core.acf.scenes import read_voc_boxes
    from pdnav_core.eval.suites import scale_boxes, scale_image
    from pdnav_core.io.frames import read_image

    for img_path, xml in scenes:
        boxes, trunc = read_voc_boxes(xml)
        yield scale_image(read_image(img_path), scale), scale_boxes(boxes, scale), trunc


def fit_offset(pair, frames, offsets: np.ndarray) -> tuple[float, list[tuple[float, float]]]:
    """The offset of ``offsets`` giving ``pair`` (an AcfPairDetector) its lowest ``reasonable`` LAMR on ``frames``
    (from :func:`calibration_frames`); every window is detected once, NMS and matching run per offset.
    Returns the best offset (the smallest among ties) and ``(offset, lamr)`` for each."""
    from pdnav_core.eval.detection import Frame, evaluate

    raws, gts = [], []
    large_h = pair.model.opts.model_ds[0]
    for rgb, gt, ignore in frames:
        raws.append(pair.detect_raw(rgb))
        gts.append((gt, ignore))
    if not raws:
        raise InputError("no calibration scenes")
    table = []
    for c in offsets:
        evals = []
        for raw, (gt, ignore) in zip(raws, gts):
            r = raw.copy()
            r[r[:, 4] < large_h - 1e-9, 5] += c  # the small model's windows (below the large model's height)
            b = bb_nms(r[:, 1:], pair.model.opts.nms)
            evals.append(Frame(gt=gt, gt_ignore=ignore, dt=b[:, :4], scores=b[:, 4]))
        table.append((float(c), evaluate(evals, "reasonable").lamr))
    best = min(table, key=lambda t: (t[1], t[0]))[0]
    return best, table
