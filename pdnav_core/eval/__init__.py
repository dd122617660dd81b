"""Evaluation of detections against ground truth (Caltech / Dollár protocol)."""

from pdnav_core.eval.detection import (
    REF_FPPI,
    SETTINGS,
    Curve,
    Frame,
    Setting,
    evaluate,
    frames_from_tables,
    match_frame,
    perfect_rerank,
    plot_curves,
)
from pdnav_core.eval.sources import GroundTruth, load_ground_truth, read_mot_detections

__all__ = [
    "REF_FPPI",
    "SETTINGS",
    "Curve",
    "Frame",
    "GroundTruth",
    "Setting",
    "evaluate",
    "frames_from_tables",
    "load_ground_truth",
    "match_frame",
    "perfect_rerank",
    "plot_curves",
    "read_mot_detections",
]
