"""Fitting the fused-mode rule and paper mode's threshold on labelled ACF proposals of held-out data (never a
sequence the verifier is scored on).

The verifier's own validation split cannot be used: its crops have no ACF score from a scan of a full frame.
Default fitting data: ``pennfudan_partial`` (131 street and campus scenes with VOC boxes, neither training nor
evaluation data) and ``mot15/ETH-Bahnhof-first11`` (11 onboard frames), which the evaluation on TUD-Stadtmitte,
TUD-Campus and INRIA test never touches. Penn-Fudan's boxing is not exhaustive, so there only proposals touching
a boxed person are labelled (:func:`labelled_proposals`).

Paper mode's threshold (40 in the paper) is on the toolbox model's score scale; :func:`equivalent_threshold`
moves it to another model's scale by keeping the same share of the proposals that match people on the fitting data.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Iterator, Sequence

import numpy as np

from pdnav_core.errors import DataNotFoundError, InputError
from pdnav_core.geometry.boxes import box_iou
from pdnav_core.io.frames import images_under
from pdnav_core.verifier.dataset import Detector, read_rgb
from pdnav_core.verifier.fusion import FusionRule, fit_fusion

MATCH_IOU = 0.5


def sequence_frames(seq: Path) -> list[Path]:
    """A MOT sequence's frames (``img1/``) or a folder's images, in name order (frame k = k-th, 1-based)."""
    folder = seq / "img1" if (seq / "img1").is_dir() else seq
    return images_under(folder)


def is_scene_folder(path: Path) -> bool:
    """True for a folder of images with VOC ``.xml`` person boxes (Penn-Fudan, INRIA full scenes), not a MOT
    sequence."""
    return path.is_dir() and not (path / "img1").is_dir() and any(path.glob("*.xml"))


def labelled_frames(seq: Path) -> Iterator[tuple[Path, np.ndarray, bool]]:
    """Each frame of ``seq`` with its ground-truth boxes ``[x y w h]`` and whether the boxing is exhaustive.

    ``seq`` is a MOT sequence (exhaustive) or a folder of scenes with VOC XML (not exhaustive: unboxed people;
    scenes without XML are skipped)."""
    from pdnav_core.acf.scenes import annotated_scenes, read_voc_boxes
    from pdnav_core.eval.sources import load_ground_truth

    if not seq.exists():
        raise DataNotFoundError(f"labelled sequence or scene folder not found: {seq}")
    if is_scene_folder(seq):
        for img, xml in annotated_scenes(seq):
            yield img, read_voc_boxes(xml)[0], False
        return
    gt = load_ground_truth(seq)
    for k, path in enumerate(sequence_frames(seq), start=1):
        yield path, np.asarray(gt.boxes.get(k, (np.zeros((0, 4)), None))[0], np.float64).reshape(-1, 4), True


def best_iou(det: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Each detection's highest IoU with a ground-truth box (0 without boxes)."""
    return box_iou(det[:, :4], gt).max(axis=1) if len(gt) and len(det) else np.zeros(len(det))


def labelled_proposals(
    detector: Detector, logits_fn: Callable[[np.ndarray, np.ndarray], np.ndarray], seq: Path,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ACF scores, CNN logits and labels (IoU >= 0.5 with any ground-truth person) of the proposals of ``seq``.

    On a scene folder (boxing not exhaustive) only proposals that touch a boxed person (IoU >= 0.1, the
    mislocated-box bound of :mod:`pdnav_core.acf.scenes`) are returned: one far from every box may be an unboxed
    person, so its label is unknown."""
    from pdnav_core.acf.scenes import NEG_IOU_MIN

    acf, logits, labels = [], [], []
    for path, boxes, exhaustive in labelled_frames(seq):
        rgb = read_rgb(path)
        det = np.asarray(detector.detect(rgb), np.float64).reshape(-1, 5)
        iou = best_iou(det, boxes)
        if not exhaustive:
            det, iou = det[iou >= NEG_IOU_MIN], iou[iou >= NEG_IOU_MIN]
        if not len(det):
            continue
        acf.append(det[:, 4])
        logits.append(logits_fn(rgb, det))
        labels.append(iou >= MATCH_IOU)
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


def fit_fusion_on_sequences(
    detector: Detector, logits_fn: Callable[[np.ndarray, np.ndarray], np.ndarray], seqs: Sequence[Path],
    negative_images: Sequence[Path] = (), veto: bool = False,
) -> FusionRule:
    """The fusion rule fitted on the labelled proposals of ``seqs`` (MOT sequences or scene folders), plus all
    proposals on ``negative_images``.

    Extra negatives are sound here: for a logistic model, a change of class balance moves only the intercept
    ``c``, which the fused score does not use, while the ratio ``b / a`` gains from the larger sample. Use images
    the CNN was not trained on (the validation split's).
    """
    parts = [labelled_proposals(detector, logits_fn, Path(s)) for s in seqs]
    n_acf, n_logits = negative_proposals(detector, logits_fn, list(negative_images))
    acf = np.concatenate([p[0] for p in parts] + [n_acf])
    logits = np.concatenate([p[1] for p in parts] + [n_logits])
    labels = np.concatenate([p[2] for p in parts] + [np.zeros(len(n_acf), bool)])
    source = " + ".join(Path(s).name for s in seqs)
    source += f" + {len(negative_images)} person-free images" if len(negative_images) else ""
    return fit_fusion(acf, logits, labels, source=source, veto=veto)


def matched_scores(detector: Detector, seqs: Sequence[Path], min_height: float) -> np.ndarray:
    """ACF scores of the proposals at least ``min_height`` px tall that match a person (IoU >= 0.5) in ``seqs``."""
    out = [np.zeros(0)]
    for seq in seqs:
        for path, boxes, _ in labelled_frames(Path(seq)):
            det = np.asarray(detector.detect(read_rgb(path)), np.float64).reshape(-1, 5)
            hit = (best_iou(det, boxes) >= MATCH_IOU) & (det[:, 3] >= min_height)
            out.append(det[hit, 4])
    return np.concatenate(out)


def equivalent_threshold(ref_scores: np.ndarray, scores: np.ndarray, ref_threshold: float) -> tuple[float, float]:
    """The threshold on ``scores`` that keeps the same share of matched proposals as ``ref_threshold`` keeps of
    ``ref_scores`` (both: scores of proposals on people); returns it and that share."""
    if len(ref_scores) < 5 or len(scores) < 5:
        raise InputError(f"threshold calibration needs >= 5 matched proposals per detector, got "
                         f"{len(ref_scores)} / {len(scores)}")
    share = float(np.mean(np.asarray(ref_scores) >= ref_threshold))
    return float(np.quantile(np.asarray(scores, np.float64), 1.0 - share)), share
