"""Fitting the fusion rule on labelled ACF proposals of a held-out sequence (not one the verifier is scored on).

The verifier's own validation split cannot be used: its positives are INRIA crops, which have no ACF score
from a scan of a full frame. Default fitting sequence: ``mot15/ETH-Bahnhof-first11`` (11 onboard frames), which the
evaluation on TUD-Stadtmitte, TUD-Campus and INRIA test never touches.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from pdnav_core.errors import DataNotFoundError
from pdnav_core.geometry.boxes import box_iou
from pdnav_core.verifier.dataset import Detector, list_images, read_rgb
from pdnav_core.verifier.fusion import FusionRule, fit_fusion

MATCH_IOU = 0.5


def sequence_frames(seq: Path) -> list[Path]:
    """A MOT sequence's frames (``img1/``) or a folder's images, in name order (frame k = k-th, 1-based)."""
    folder = seq / "img1" if (seq / "img1").is_dir() else seq
    return list_images(folder)


def labelled_proposals(
    detector: Detector, logits_fn: Callable[[np.ndarray, np.ndarray], np.ndarray], seq: Path,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ACF scores, CNN logits and labels (IoU >= 0.5 with any ground-truth person) of every proposal of ``seq``."""
    from pdnav_core.eval.sources import load_ground_truth

    if not seq.exists():
        raise DataNotFoundError(f"fusion fitting sequence not found: {seq}")
    gt = load_ground_truth(seq)
    acf, logits, labels = [], [], []
    for k, path in enumerate(sequence_frames(seq), start=1):
        rgb = read_rgb(path)
        det = np.asarray(detector.detect(rgb), np.float64).reshape(-1, 5)
        if not len(det):
            continue
        boxes = gt.boxes.get(k, (np.zeros((0, 4)), None))[0]
        hit = box_iou(det[:, :4], np.asarray(boxes, np.float64).reshape(-1, 4)).max(axis=1) >= MATCH_IOU if len(boxes) else np.zeros(len(det), bool)
        acf.append(det[:, 4])
        logits.append(logits_fn(rgb, det))
        labels.append(hit)
    if not acf:
        return np.zeros(0), np.zeros(0), np.zeros(0, bool)
    return np.concatenate(acf), np.concatenate(logits), np.concatenate(labels)


def negative_proposals(
    detector: Detector, logits_fn: Callable[[np.ndarray, np.ndarray], np.ndarray], images: list[Path],
) -> tuple[np.ndarray, np.ndarray]:
    """ACF scores and CNN logits of every proposal on person-free images (all label 0)."""
    acf, logits = [], []
    for path in images:
        rgb = read_rgb(path)
        det = np.asarray(detector.detect(rgb), np.float64).reshape(-1, 5)
        if len(det):
            acf.append(det[:, 4])
            logits.append(logits_fn(rgb, det))
    if not acf:
        return np.zeros(0), np.zeros(0)
    return np.concatenate(acf), np.concatenate(logits)


def fit_fusion_on_sequence(
    detector: Detector, logits_fn: Callable[[np.ndarray, np.ndarray], np.ndarray], seq: Path,
    negative_images: list[Path] = (), veto: bool = False,
) -> FusionRule:
    """The fusion rule fitted on ``seq``'s labelled proposals, plus all proposals on ``negative_images``.

    Extra negatives are sound here: for a logistic model, a change of class balance moves only the intercept
    ``c``, which the fused score does not use, while the ratio ``b / a`` gains from the larger sample. Use images
    the CNN was not trained on (the validation split's).
    """
    acf, logits, labels = labelled_proposals(detector, logits_fn, seq)
    n_acf, n_logits = negative_proposals(detector, logits_fn, list(negative_images))
    acf = np.concatenate([acf, n_acf])
    logits = np.concatenate([logits, n_logits])
    labels = np.concatenate([labels, np.zeros(len(n_acf), bool)])
    source = seq.name + (f" + {len(list(negative_images))} person-free images" if len(negative_images) else "")
    return fit_fusion(acf, logits, labels, source=source, veto=veto)
