"""People tracked in the image plane (pixels), for benchmarks whose ground truth is boxes (MOTChallenge).

The measurement is the box centre and height ``(u, v, h)``; its noise, the motion noise and the deletion
threshold scale with the box height. The box width is the track's running mean aspect (w / h) times h.
"""

from __future__ import annotations

from collections import Counter

import numpy as np

from pdnav_core.geometry.boxes import box_iou
from pdnav_core.tracking.kalman import max_eig2
from pdnav_core.tracking.params import ImageTrackerParams
from pdnav_core.tracking.track import TrackEstimate, TrackState
from pdnav_core.tracking.trackset import TrackSet
from pdnav_core.tracking.validation import clean_boxes, reject


class _ImageTrackSet(TrackSet):
    def __init__(self, params: ImageTrackerParams) -> None:
        super().__init__(params, dim=3)
        self.ip = params

    def accel_var(self, track: TrackState) -> float:
        return (self.ip.accel_frac * max(track.kf.x[2], 1.0)) ** 2

    def init_velocity_std(self, z: np.ndarray) -> float:
        return self.ip.init_velocity_frac * z[2]

    def too_uncertain(self, track: TrackState) -> bool:
        h = max(track.kf.x[2], 1.0)
        return max_eig2(track.kf.P) > (self.ip.max_position_frac * h) ** 2

    def box(self, track: TrackState, x: np.ndarray | None = None) -> np.ndarray:
        """The box ``(x, y, w, h)`` of a track state (its filter's state unless ``x`` is given)."""
        x = track.kf.x if x is None else x
        h = max(float(x[2]), 1.0)
        w = track.aspect * h
        return np.array([x[0] - 0.5 * w, x[1] - 0.5 * h, w, h])

    def may_start(self, boxes: np.ndarray) -> np.ndarray:
        """Not a detection overlapping a confirmed track's box by more than ``birth_max_iou`` (a second box on
        a tracked person: a part of them, or them and a neighbour)."""
        confirmed = [t for t in self.tracks if t.confirmed]
        if not confirmed or not len(boxes) or self.ip.birth_max_iou >= 1.0:
            return np.ones(len(boxes), dtype=bool)
        iou = box_iou(boxes[:, :4], np.stack([self.box(t) for t in confirmed]))
        return iou.max(axis=1) <= self.ip.birth_max_iou

    def on_update(self, track: TrackState, box: np.ndarray) -> None:
        aspect = box[2] / box[3]
        if np.isnan(track.aspect):
            track.aspect = aspect
        else:
            track.aspect += self.ip.aspect_smoothing * (aspect - track.aspect)


class ImageTracker:
    """Single-camera tracker in pixel coordinates: ``update(stamp_s, boxes)`` once per frame.

    ``rejections`` counts dropped input by reason (``non_finite_box``, ``non_positive_size``, ``low_score``,
    ``bad_shape``, ``bad_stamp``, ``stamp_backwards``).
    """

    def __init__(self, params: ImageTrackerParams | None = None, camera_id: str = "image") -> None:
        self.params = params or ImageTrackerParams()
        self.camera_id = camera_id
        self.rejections: Counter = Counter()
        self._set = _ImageTrackSet(self.params)
        self._last: float | None = None

    def _measurements(self, boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        h = boxes[:, 3]
        z = np.column_stack([boxes[:, 0] + 0.5 * boxes[:, 2], boxes[:, 1] + 0.5 * h, h])
        sd = np.column_stack([self.params.meas_pos_frac * h, self.params.meas_pos_frac * h, self.params.meas_height_frac * h])
        r = np.zeros((len(boxes), 3, 3))
        idx = np.arange(3)
        r[:, idx, idx] = sd**2
        return z, r

    def update(self, stamp_s: float, boxes_xywhs: np.ndarray) -> list[int]:
        """Fuse one frame's detections ``(n, 5)`` x, y, w, h, score taken at ``stamp_s``.

        Returns, per accepted detection, the id of the track it updated or started (empty if the frame was rejected).
        """
        where = f"frame at {stamp_s!r}"
        stamp = float(stamp_s) if isinstance(stamp_s, (int, float, np.floating, np.integer)) else float("nan")
        if not np.isfinite(stamp):
            reject(self.rejections, "bad_stamp", 1, f"{where}: time stamp is not a finite number")
            return []
        if self._last is not None and stamp <= self._last:
            reject(self.rejections, "stamp_backwards", 1, f"{where}: not after the previous stamp {self._last}")
            return []
        boxes = clean_boxes(boxes_xywhs, self.rejections, self.params.min_score, where)
        if boxes is None:
            return []
        self._last = stamp
        z, r = self._measurements(boxes)
        return self._set.step(stamp, z, r, boxes, self.camera_id)

    def tracks(self, confirmed_only: bool = True) -> list[TrackEstimate]:
        """The current tracks with their estimated boxes ``(x, y, w, h)``."""
        if self._last is None:
            return []
        out = []
        for t in self._set.tracks:
            if confirmed_only and not t.confirmed:
                continue
            x, _ = self._set.predicted(t, self._last)
            out.append(self._set.snapshot(t, self._last, self._set.box(t, x)))
        return out

