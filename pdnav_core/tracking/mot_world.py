"""World-floor tracking of a recorded sequence, frame by frame, as MOTChallenge results with floor columns.

``pdnav track --calibration`` and the world-tracking study (``scripts/world_tracking_study.py``) share this loop,
so that a swept parameter set scores exactly as the command would.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from typing import Iterable

import numpy as np

from pdnav_core.geometry.calibration import Calibration
from pdnav_core.geometry.floor import floor_to_image
from pdnav_core.tracking.params import WorldTrackerParams
from pdnav_core.tracking.track import TrackEstimate
from pdnav_core.tracking.world import WorldTracker


@dataclass(frozen=True)
class WorldResults:
    """``rows`` (n, 7) frame, id, x, y, w, h, 1 (the track's last box); ``floor`` (n, 2) its position (m)."""

    rows: np.ndarray
    floor: np.ndarray
    rejections: Counter


def track_world_sequence(frames: Iterable[tuple[int, np.ndarray]], calibrations: dict[str, Calibration], camera: str,
                         params: WorldTrackerParams, fps: float, coast: int,
                         foot_refined: bool = False) -> WorldResults:
    """Track ``(frame, boxes (n, 5))`` pairs (1-based frames, stamps ``frame / fps``) seen by ``camera``; report the
    confirmed tracks, including those missed for up to ``coast`` frames (at their predicted position), while their
    floor position lies in the image; in the first ``confirm_hits`` frames, when none can be confirmed yet, the
    tracks detected in that frame (as SORT).
    ``foot_refined``: the boxes' bottoms were refined (``WorldTracker.add_detections``)."""
    tracker = WorldTracker(calibrations, params)
    rows: list[tuple] = []
    floor: list[tuple[float, float]] = []
    for frame, boxes in frames:
        tracker.add_detections(camera, frame / fps, boxes, foot_refined=foot_refined)
        warmup = frame <= params.confirm_hits  # as SORT (and the image-plane results): no track can be confirmed yet
        people = _in_view([t for t in tracker.tracks_at(frame / fps, confirmed_only=not warmup)
                           if t.misses <= (coast if t.confirmed else 0)], calibrations[camera])
        rows += [(frame, t.id, *t.last_box[:4], 1.0) for t in people]
        floor += [(t.x, t.y) for t in people]
    return WorldResults(np.array(rows, dtype=np.float64).reshape(-1, 7), np.array(floor, dtype=np.float64).reshape(-1, 2),
                        tracker.rejections)


def _in_view(people: list[TrackEstimate], cal: Calibration) -> list[TrackEstimate]:
    """``people`` less those whose floor position lies outside the (static) camera's image: they left it, and a MOT
    result holds the people in the image (the tracker keeps them, and counts no misses for them out of view)."""
    if not people:
        return people
    inside = floor_to_image(cal.camera, cal.pose, np.array([[t.x, t.y] for t in people]))[1]
    return [t for t, i in zip(people, inside) if i]
