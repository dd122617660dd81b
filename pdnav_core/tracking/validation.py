"""Checks on incoming detections: bad rows are counted in a ``rejections`` counter and logged, never raised."""

from __future__ import annotations

import logging
from collections import Counter

import numpy as np

log = logging.getLogger(__name__)

LOG_FIRST = 10
LOG_EVERY = 100
"""Per reason, the first LOG_FIRST rejections are logged, then one each time the count passes a multiple of
LOG_EVERY (all are counted), so that a flood of bad input cannot flood the log."""


def reject(rejections: Counter, reason: str, count: int, detail: str, level: int = logging.WARNING) -> None:
    """Count ``count`` rejected items under ``reason`` and log why (at ``level``, rate-limited per reason)."""
    if count:
        before = rejections[reason]
        rejections[reason] += count
        if before < LOG_FIRST or before // LOG_EVERY != rejections[reason] // LOG_EVERY:
            log.log(level, "rejected %d %s (%d so far): %s", count, reason.replace("_", " "), rejections[reason],
                    detail)


def clean_boxes(boxes: object, rejections: Counter, min_score: float, where: str) -> np.ndarray | None:
    """The valid rows (n, 5) ``x, y, w, h, score`` of a detection array, or None when the array is malformed.

    Accepts (n, 4) (score 1) or (n, 5) arrays. Rows with NaN/inf, non-positive width or height, or a score
    below ``min_score`` are dropped and counted as ``non_finite_box``, ``non_positive_size``, ``low_score``.
    """
    try:
        b = np.asarray(boxes, dtype=np.float64)
    except (TypeError, ValueError):
        reject(rejections, "bad_shape", 1, f"{where}: detections are not a numeric array")
        return None
    if b.size == 0:
        return np.zeros((0, 5))
    if b.ndim != 2 or b.shape[1] not in (4, 5):
        reject(rejections, "bad_shape", 1, f"{where}: expected an (n, 5) array x,y,w,h,score, got shape {b.shape}")
        return None
    if b.shape[1] == 4:
        b = np.column_stack([b, np.ones(len(b))])
    finite = np.all(np.isfinite(b), axis=1)
    reject(rejections, "non_finite_box", int((~finite).sum()), f"{where}: boxes with NaN or inf")
    b = b[finite]
    positive = (b[:, 2] > 0) & (b[:, 3] > 0)
    reject(rejections, "non_positive_size", int((~positive).sum()), f"{where}: boxes with width or height <= 0")
    b = b[positive]
    strong = b[:, 4] >= min_score
    reject(rejections, "low_score", int((~strong).sum()), f"{where}: boxes scoring below {min_score}", logging.DEBUG)
    return b[strong]
