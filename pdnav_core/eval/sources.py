"""Ground truth and detection inputs of ``pdnav eval detect``.

Ground truth comes from a MOTChallenge ``gt.txt`` (``frame,id,x,y,w,h,conf,...``; conf == 0 is the
"consider" flag off and becomes ignore), a MOTChallenge sequence folder (``gt/gt.txt``, frame count from
``seqinfo.ini`` or ``img1/``), or an INRIA-style annotation folder (``images/`` plus ``annotations/<stem>.txt``
with ``x y w h`` lines; frame = 1-based position of the image in name order, the convention of
``pdnav detect`` on a folder), or a folder of images with VOC XML files beside them (``person`` boxes, truncated
people ignore; an image without its XML is left out, since its people are not known). Detections are a
MOTChallenge det file ``frame,-1,x,y,w,h,score,...``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pdnav_core.errors import DataNotFoundError, InputError
from pdnav_core.io.frames import list_images
from pdnav_core.io.mot import read_detections, read_mot
from pdnav_core.io.sequence import SEQINFO, Sequence


@dataclass
class GroundTruth:
    """Per-frame boxes and ignore flags, and the full list of frame ids (frames without boxes count)."""

    boxes: dict[int, tuple[np.ndarray, np.ndarray]]
    frame_ids: list[int]


def _read_rows(path: Path, min_cols: int, what: str) -> np.ndarray:
    """The first ``min_cols`` columns of a comma/space separated numeric file (MOT reader of pdnav_core.io)."""
    if not path.is_file():
        raise DataNotFoundError(f"{what} file not found: {path}")
    return read_mot(path, min_columns=min_cols)[:, :min_cols]


def _group(frames: np.ndarray, boxes: np.ndarray, extra: np.ndarray) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    out: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for f in np.unique(frames):
        m = frames == f
        out[int(f)] = (boxes[m], extra[m])
    return out


def read_mot_detections(path: str | Path) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """A MOT det file (``pdnav_core.io.mot.read_detections``) as ``{frame: (boxes (n,4), scores (n,))}``."""
    return {f: (b[:, :4], b[:, 4]) for f, b in read_detections(path).items()}


def read_mot_gt(path: str | Path, n_frames: int | None = None) -> GroundTruth:
    """A MOT gt file; rows with conf == 0 are ignore. Frames 1..n_frames (default: the last gt frame)."""
    a = _read_rows(Path(path), 7, "ground-truth")
    frames = a[:, 0].astype(int)
    last = int(frames.max()) if frames.size else 0
    n = n_frames if n_frames is not None else last
    if last > n:
        raise InputError(f"{path}: gt frame {last} beyond the sequence length {n}")
    return GroundTruth(boxes=_group(frames, a[:, 2:6], a[:, 6] == 0), frame_ids=list(range(1, n + 1)))


def read_annotation_folder(folder: str | Path) -> GroundTruth:
    """INRIA-style folder: images in ``images/`` (or the folder itself), frame k = k-th image by name,
    boxes from ``annotations/<stem>.txt`` (``x y w h``)."""
    folder = Path(folder)
    img_dir = folder / "images" if (folder / "images").is_dir() else folder
    images = list_images(img_dir)
    if not images:
        raise DataNotFoundError(f"no images in {img_dir}")
    boxes = {}
    for k, img in enumerate(images, start=1):
        ann = folder / "annotations" / (img.stem + ".txt")
        if not ann.is_file():
            raise DataNotFoundError(f"annotation missing for {img.name}: {ann}")
        a = _read_rows(ann, 4, "annotation")
        boxes[k] = (a, np.zeros(a.shape[0], dtype=bool))
    return GroundTruth(boxes=boxes, frame_ids=list(range(1, len(images) + 1)))


def read_voc_folder(folder: str | Path) -> GroundTruth:
    """A folder of images with VOC XML beside them: frame k = k-th image by name; frames are those with an XML."""
    from pdnav_core.acf.scenes import read_voc_boxes

    images = list_images(folder)
    boxes = {k: read_voc_boxes(img.with_suffix(".xml")) for k, img in enumerate(images, start=1)
             if img.with_suffix(".xml").is_file()}
    if not boxes:
        raise DataNotFoundError(f"no annotated images (image + VOC .xml) in {folder}")
    return GroundTruth(boxes=boxes, frame_ids=sorted(boxes))


def load_ground_truth(path: str | Path) -> GroundTruth:
    """Ground truth from a MOT gt file, a MOT sequence folder, an INRIA annotation folder or a VOC folder."""
    p = Path(path)
    if p.is_file():
        seq = p.parent.parent
        return read_mot_gt(p, Sequence.open(seq).frame_count() if (seq / SEQINFO).is_file() else None)
    if p.is_dir():
        seq = Sequence.open(p)
        if seq.gt_path.is_file():
            return read_mot_gt(seq.gt_path, seq.frame_count())
        if (p / "annotations").is_dir():
            return read_annotation_folder(p)
        if any(p.glob("*.xml")):
            return read_voc_folder(p)
        raise InputError(f"{p}: neither a MOT sequence (gt/gt.txt), an annotation folder (annotations/) nor images "
                         "with VOC .xml files")
    raise DataNotFoundError(f"ground truth not found: {p}")
