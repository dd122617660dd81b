"""CLEAR-MOT and identity metrics of a MOTChallenge result file against ground truth (py-motmetrics, IoU 0.5)."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from pdnav_core.errors import DataNotFoundError
from pdnav_core.geometry.boxes import box_iou

METRICS = ("mota", "idf1", "motp", "num_switches", "mostly_tracked", "mostly_lost", "precision", "recall",
           "num_false_positives", "num_misses", "num_unique_objects")


def iou_distances(a: np.ndarray, b: np.ndarray, min_iou: float) -> np.ndarray:
    """``1 - IoU`` between boxes ``a`` (n, 4) and ``b`` (m, 4) in x, y, w, h; NaN (no match) where IoU < ``min_iou``."""
    iou = box_iou(a, b)
    return np.where(iou >= min_iou, 1.0 - iou, np.nan)


def floor_distances(a: np.ndarray, b: np.ndarray, max_dist: float) -> np.ndarray:
    """Euclidean distances (n, m) between floor points ``a`` (n, 2) and ``b`` (m, 2); NaN beyond ``max_dist``."""
    d = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)
    return np.where(d <= max_dist, d, np.nan)


def evaluate_mot(gt_path: str | Path, res_path: str | Path, iou: float = 0.5, world_dist: float | None = None) -> dict[str, float]:
    """MOTA, IDF1 (%), MOTP (mean IoU of matches, %), ID switches, MT/ML and friends.

    With ``world_dist`` (m) boxes are ignored and people are matched by their floor positions (the world
    columns X, Y of both files) within that distance; MOTP is then the mean floor error of matches in m.
    Ground-truth rows with confidence 0 are ignored, as in the MOTChallenge evaluation. The frame-by-frame
    matching is done here (IoU in numpy) because motmetrics 1.4's own helper calls ``np.asfarray``, which
    NumPy 2 removed.
    """
    import motmetrics as mm

    for p in (gt_path, res_path):
        if not Path(p).is_file():
            raise DataNotFoundError(f"file not found: {p}")
    with warnings.catch_warnings():  # motmetrics 1.4 uses a pandas idiom that pandas deprecates
        warnings.simplefilter("ignore")
        gt = mm.io.loadtxt(str(gt_path), fmt="mot15-2D", min_confidence=1)
        res = mm.io.loadtxt(str(res_path), fmt="mot15-2D")
    world_cols = ["ClassId", "Visibility"]  # motmetrics' names for MOT15 columns 8, 9 (the world x, y)
    acc = mm.MOTAccumulator(auto_id=False)
    frames = sorted(set(gt.index.get_level_values(0)) | set(res.index.get_level_values(0)))
    for frame in frames:
        g = gt.loc[frame] if frame in gt.index else gt.iloc[:0]
        r = res.loc[frame] if frame in res.index else res.iloc[:0]
        if world_dist is None:
            gb = g[["X", "Y", "Width", "Height"]].to_numpy(dtype=np.float64)
            rb = r[["X", "Y", "Width", "Height"]].to_numpy(dtype=np.float64)
            dist = iou_distances(gb, rb, iou)
        else:
            dist = floor_distances(g[world_cols].to_numpy(dtype=np.float64), r[world_cols].to_numpy(dtype=np.float64), world_dist)
        acc.update(g.index.to_list(), r.index.to_list(), dist, frameid=frame)
    summary = mm.metrics.create().compute(acc, metrics=list(METRICS), name="seq")
    out = {k: float(summary[k].iloc[0]) for k in METRICS}
    for k in ("mota", "idf1", "precision", "recall"):
        out[k] *= 100.0
    if world_dist is None:
        out["motp"] = 100.0 * (1.0 - out["motp"])
    return out
