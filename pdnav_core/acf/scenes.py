"""Training windows from full scenes with person boxes (``shared/datasets/inria/train_pos_full``, Pascal VOC XML).

**Positives at their real sizes**: every boxed, not truncated person at least ``min_height`` px tall, squarified
to the model's aspect (0.41) about its centre, grown to the training window (``modelDsBig / modelDs``), cropped
with edge replication and resampled to the window with the toolbox's ``imResample`` (``windows.crop_window``),
plus its mirror image (the crops folder holds mirrors too).

**Hard negatives on people**: the detector's boxes on these scenes that overlap a boxed person but miss the
IoU >= 0.5 rule (IoU in ``[NEG_IOU_MIN, NEG_IOU_MAX)``): mislocated boxes on people, the false positives that
decide TUD's LAMR. Boxes far from every annotation are *not* used, because the annotation is not exhaustive
(unboxed people are common, MANIFEST §5); the 42 images without XML are never read.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from pdnav_core.acf import windows as W
from pdnav_core.errors import DataNotFoundError, InputError
from pdnav_core.geometry.boxes import box_iou
from pdnav_core.io.frames import images_under, read_image

#: IoU range (with the best-overlapping boxed person) of a detection kept as a hard negative.
NEG_IOU_MIN = 0.1
NEG_IOU_MAX = 0.45


def read_voc_boxes(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """The ``person`` boxes of a VOC XML as ``[x, y, w, h]`` (1-based, inclusive corners) and truncated flags."""
    try:
        root = ET.parse(path).getroot()
        boxes, trunc = [], []
        for obj in root.iter("object"):
            if (obj.findtext("name") or "").strip() != "person":
                continue
            bb = obj.find("bndbox")
            x0, y0, x1, y1 = (float(bb.findtext(k)) for k in ("xmin", "ymin", "xmax", "ymax"))
            boxes.append([x0, y0, x1 - x0 + 1, y1 - y0 + 1])
            trunc.append((obj.findtext("truncated") or "0").strip() == "1")
    except (ET.ParseError, AttributeError, TypeError, ValueError) as exc:
        raise InputError(f"{path}: not a valid VOC annotation ({exc})") from None
    return np.array(boxes, dtype=np.float64).reshape(-1, 4), np.array(trunc, dtype=bool)


def annotated_scenes(folder: Path) -> list[tuple[Path, Path]]:
    """``(image, xml)`` pairs of ``folder``: only images that have an annotation file, sorted by name."""
    if not folder.is_dir():
        raise DataNotFoundError(f"scene folder not found: {folder}")
    pairs = [(img, img.with_suffix(".xml")) for img in images_under(folder) if img.with_suffix(".xml").is_file()]
    if not pairs:
        raise DataNotFoundError(f"no annotated images (image + VOC .xml) in {folder}")
    return pairs


def _object_boxes(boxes: np.ndarray, model_ds: tuple[float, float]) -> np.ndarray:
    """Person boxes squarified to the model's aspect about their centres (toolbox ``squarify`` 3)."""
    return W.squarify(boxes, model_ds[1] / model_ds[0])


def scene_positive_windows(scenes: list[tuple[Path, Path]], out_hw: tuple[int, int], model_ds: tuple[float, float],
                           min_height: float) -> np.ndarray:
    """Windows (and their mirrors) of every boxed, untruncated person >= ``min_height`` px: N x out_hw x 3 uint8."""
    out = []
    for img_path, xml in scenes:
        boxes, trunc = read_voc_boxes(xml)
        keep = ~trunc & (boxes[:, 3] >= min_height)
        if not keep.any():
            continue
        img = read_image(img_path)
        for b in W.window_boxes(_object_boxes(boxes[keep], model_ds), model_ds, out_hw):
            win = W.crop_window(img, b, out_hw)
            out += [win, np.ascontiguousarray(win[:, ::-1])]
    return np.stack(out) if out else np.zeros((0, *out_hw, 3), np.uint8)


def mislocated_boxes(dets: np.ndarray, people: np.ndarray) -> np.ndarray:
    """Detections ``(n, >=4)`` whose best IoU with a boxed person is in ``[NEG_IOU_MIN, NEG_IOU_MAX)``."""
    if dets.shape[0] == 0 or people.shape[0] == 0:
        return dets[:0]
    best = box_iou(dets[:, :4], people).max(axis=1)
    return dets[(best >= NEG_IOU_MIN) & (best < NEG_IOU_MAX)]


def scene_hard_negatives(scenes: list[tuple[Path, Path]], detector, out_hw: tuple[int, int],
                         model_ds: tuple[float, float], n_per: int) -> np.ndarray:
    """Per scene, the ``n_per`` best-scoring mislocated detections on boxed people, as training windows."""
    out = []
    for img_path, xml in scenes:
        people, _ = read_voc_boxes(xml)
        img = read_image(img_path)
        bad = mislocated_boxes(detector.detect(img), people)
        top = bad[np.argsort(-bad[:, 4], kind="stable")[:n_per], :4]
        out += [W.crop_window(img, b, out_hw) for b in W.window_boxes(top, model_ds, out_hw)]
    return np.stack(out) if out else np.zeros((0, *out_hw, 3), np.uint8)
