"""Detection evaluation sets built from ``../shared`` by code (never stored in the repository).

``small-people``: TUD-Stadtmitte and TUD-Campus scaled by 0.5 (frames with an anti-aliased resize, OpenCV's
``INTER_AREA``, i.e. 2x2 box averages; boxes scaled about the pixel grid) so their people are 50-123 px tall,
plus ETH-Bahnhof-first11 as it is, all in the ``reasonable`` setting (h >= 50). ``tud``: the two TUD sequences at
full size in the ``near`` setting (h >= 100), the figures the 100-px model was judged by. ``pennfudan``: the
Penn-Fudan scenes of ``datasets/pennfudan_partial`` (VOC boxes, people mostly 180-390 px), ``near``, read in place:
neither a training nor an evaluation set, for choosing a recipe without looking at TUD. ``pennfudan-small``: the
same scenes resized by 0.27 as they are read (people 50-89 px, median 79 as in the half-size TUD), ``reasonable``:
for choosing what finds small people, again without looking at TUD.

:func:`build_suite` writes each entry as a MOTChallenge sequence (lossless PNG frames, ``gt/gt.txt``,
``seqinfo.ini``), so ``pdnav detect``, ``pdnav track`` and ``pdnav eval`` read it like any sequence.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from pdnav_core.errors import InputError
from pdnav_core.eval.detection import Curve, evaluate, frames_from_tables
from pdnav_core.eval.sources import load_ground_truth
from pdnav_core.io.frames import iter_frames
from pdnav_core.io.mot import read_mot
from pdnav_core.io.sequence import SEQINFO, Sequence

MOT15 = ("datasets", "mot15")


@dataclass(frozen=True)
class SuiteEntry:
    """One sequence of an evaluation set: a shared MOT15 sequence, the factor it is resized by and the setting;
    or, with ``in_place``, a folder under the shared root that is read as it is (``source`` its path there)."""

    name: str
    source: str  # MOT15 sequence folder name under shared/datasets/mot15, or a folder under shared/ when in_place
    scale: float
    setting: str
    in_place: bool = False

    @property
    def read_scale(self) -> float:
        """The factor frames and boxes are resized by as they are read (in-place entries; a written sequence
        is resized already)."""
        return self.scale if self.in_place else 1.0


SUITES: dict[str, tuple[SuiteEntry, ...]] = {
    "small-people": (
        SuiteEntry("TUD-Stadtmitte-half", "TUD-Stadtmitte", 0.5, "reasonable"),
        SuiteEntry("TUD-Campus-half", "TUD-Campus", 0.5, "reasonable"),
        SuiteEntry("ETH-Bahnhof-first11", "ETH-Bahnhof-first11", 1.0, "reasonable"),
    ),
    "tud": (
        SuiteEntry("TUD-Stadtmitte", "TUD-Stadtmitte", 1.0, "near"),
        SuiteEntry("TUD-Campus", "TUD-Campus", 1.0, "near"),
    ),
    "pennfudan": (SuiteEntry("Penn-Fudan", "datasets/pennfudan_partial", 1.0, "near", in_place=True),),
    "pennfudan-small": (SuiteEntry("Penn-Fudan-0.27", "datasets/pennfudan_partial", 0.27, "reasonable", in_place=True),),
}


def scale_image(rgb: np.ndarray, factor: float) -> np.ndarray:
    """``rgb`` resized by ``factor`` with OpenCV's anti-aliased ``INTER_AREA`` (unchanged at 1)."""
    import cv2

    if factor == 1.0:
        return rgb
    h, w = rgb.shape[:2]
    size = (max(1, int(round(w * factor))), max(1, int(round(h * factor))))
    return cv2.resize(rgb, size, interpolation=cv2.INTER_AREA)


def scale_boxes(boxes: np.ndarray, factor: float) -> np.ndarray:
    """MOT boxes ``[x, y, w, h]`` (1-based, pixel k covers [k - 0.5, k + 0.5]) of an image resized by ``factor``."""
    b = np.array(boxes, dtype=np.float64).reshape(-1, 4)
    b[:, :2] = (b[:, :2] - 0.5) * factor + 0.5
    b[:, 2:] *= factor
    return b


def write_scaled_sequence(src: Path, factor: float, out: Path) -> Path:
    """Write MOT sequence ``src`` resized by ``factor`` to ``out``: PNG frames, gt boxes scaled (other columns
    kept), ``seqinfo.ini`` with the new size. Returns ``out``."""
    import cv2

    seq = Sequence.open(src)
    img_dir = out / "img1"
    img_dir.mkdir(parents=True, exist_ok=True)
    size = None
    for frame, rgb in iter_frames(src):
        small = scale_image(rgb, factor)
        size = small.shape[1], small.shape[0]
        if not cv2.imwrite(str(img_dir / f"{frame:06d}.png"), np.ascontiguousarray(small[:, :, ::-1])):
            raise InputError(f"cannot write {img_dir / f'{frame:06d}.png'}")
    if size is None:
        raise InputError(f"{src}: no frames")
    gt = read_mot(seq.gt_path, min_columns=7)
    gt[:, 2:6] = scale_boxes(gt[:, 2:6], factor)
    (out / "gt").mkdir(exist_ok=True)
    (out / "gt" / "gt.txt").write_text("".join(",".join(_fmt(v) for v in row) + "\n" for row in gt))
    rate = f"frameRate={seq.frame_rate:g}\n" if seq.frame_rate else ""
    (out / SEQINFO).write_text(f"[Sequence]\nname={out.name}\nimDir=img1\n{rate}seqLength={seq.frame_count()}\n"
                               f"imWidth={size[0]}\nimHeight={size[1]}\nimExt=.png\n")
    return out


def _fmt(v: float) -> str:
    return str(int(v)) if float(v).is_integer() else f"{v:.4f}"


def build_suite(name: str, out: Path, shared: Path) -> list[tuple[SuiteEntry, Path]]:
    """Write every sequence of suite ``name`` under ``out`` (sequences already there are kept); returns each entry
    with its folder."""
    if name not in SUITES:
        raise InputError(f"unknown evaluation set {name!r}; choose from {sorted(SUITES)}")
    done = []
    for entry in SUITES[name]:
        if entry.in_place:
            done.append((entry, shared / entry.source))
            continue
        folder = out / entry.name
        if not (folder / SEQINFO).is_file():
            write_scaled_sequence(shared.joinpath(*MOT15, entry.source), entry.scale, folder)
        done.append((entry, folder))
    return done


def evaluate_sequence(folder: Path, setting: str, detect: Callable[[np.ndarray], np.ndarray],
                      scale: float = 1.0) -> Curve:
    """Run ``detect(rgb) -> (n, 5) [x, y, w, h, score]`` on every frame of the sequence that has ground truth and
    evaluate it; ``scale`` resizes every frame (:func:`scale_image`) and ground-truth box first."""
    gt = load_ground_truth(folder)
    annotated = set(gt.frame_ids)
    det = {}
    for frame, rgb in iter_frames(folder):
        if frame not in annotated:
            continue
        boxes = np.asarray(detect(scale_image(rgb, scale)), dtype=np.float64).reshape(-1, 5)
        det[frame] = (boxes[:, :4], boxes[:, 4])
    truth = {f: (scale_boxes(b, scale), ign) for f, (b, ign) in gt.boxes.items()} if scale != 1.0 else gt.boxes
    return evaluate(frames_from_tables(truth, det, gt.frame_ids), setting)
