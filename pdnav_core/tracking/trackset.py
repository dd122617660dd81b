"""The shared core of both trackers: predict, gate, associate, update, confirm, delete, give birth.

``TrackSet`` is a set of constant-velocity tracks in a ``dim``-dimensional measurement space whose first two
coordinates are the position; subclasses say how noisy motion is and when a track is too uncertain.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from filterpy.kalman import KalmanFilter

from pdnav_core.tracking.association import mahalanobis, nearest_neighbour, nn_jpda
from pdnav_core.tracking.kalman import cv_process_noise, cv_transition, new_cv_filter
from pdnav_core.tracking.params import TrackerParams
from pdnav_core.tracking.track import TrackEstimate, TrackState

ExpectedFn = Callable[[np.ndarray], np.ndarray]
"""Given predicted positions (T, 2), which tracks the sensor should have seen (T,) bool."""


class TrackSet:
    """Constant-velocity tracks updated by batches of detections at increasing time stamps."""

    def __init__(self, params: TrackerParams, dim: int) -> None:
        self.params = params
        self.dim = dim
        self.tracks: list[TrackState] = []
        self.stamp: float | None = None
        self._next_id = 1
        self._gate = params.gate(dim)

    # --- model hooks -------------------------------------------------------------------------------------
    def accel_var(self, track: TrackState) -> float:
        """White-noise acceleration variance of a track (the same on every axis)."""
        raise NotImplementedError

    def init_velocity_std(self, z: np.ndarray) -> np.ndarray | float:
        """Velocity std of a track born at measurement ``z``."""
        raise NotImplementedError

    def too_uncertain(self, track: TrackState) -> bool:
        """Whether a track's position is too uncertain to keep."""
        raise NotImplementedError

    # --- filter ------------------------------------------------------------------------------------------
    def predict(self, stamp: float) -> None:
        """Advance every track to ``stamp`` (never backwards)."""
        groups: dict[float, list[TrackState]] = {}
        for t in self.tracks:
            dt = stamp - t.stamp
            if dt > 0:
                groups.setdefault(dt, []).append(t)
        for dt, tracks in groups.items():
            self.predict_filters(tracks, dt)
            for t in tracks:
                t.stamp = stamp
        self.stamp = stamp if self.stamp is None else max(self.stamp, stamp)

    def predict_filters(self, tracks: list[TrackState], dt: float) -> None:
        """Advance the Kalman filters of ``tracks`` by ``dt`` seconds (filterpy, one track at a time)."""
        f = cv_transition(self.dim, dt)
        q_unit = cv_process_noise(self.dim, dt, 1.0)
        for t in tracks:
            t.kf.predict(F=f, Q=q_unit * self.accel_var(t))

    def update_filters(self, tracks: list[TrackState], det: list[int], z: np.ndarray, r: np.ndarray) -> None:
        """Update the Kalman filters of ``tracks`` with detections ``det`` of ``z`` (D, dim), noise ``r`` (D, dim, dim)."""
        for t, j in zip(tracks, det):
            t.kf.update(z[j], R=r[j])

    def new_filter(self, j: int, z: np.ndarray, r: np.ndarray) -> KalmanFilter:
        """The Kalman filter of a track born at detection ``j`` of ``z`` (D, dim) with noise ``r``: at rest."""
        return new_cv_filter(z[j], r[j], self.init_velocity_std(z[j]))

    def step(
        self,
        stamp: float,
        z: np.ndarray,
        r: np.ndarray,
        boxes: np.ndarray,
        camera_id: str,
        expected: ExpectedFn | None = None,
    ) -> list[int]:
        """Fuse detections ``z`` (D, dim) with noise ``r`` (D, dim, dim) taken at ``stamp``.

        ``boxes`` (D, 5) are the detections' boxes, kept on their tracks. Unmatched tracks count a miss only
        where ``expected`` says the sensor should have seen them (all of them when None). Returns, per
        detection, the id of the track it updated or started.
        """
        self.predict(stamp)
        n_det = len(z)
        track_of = [0] * n_det
        pairs: list[tuple[int, int]] = []
        if self.tracks and n_det:
            x = np.stack([t.kf.x for t in self.tracks])
            p = np.stack([t.kf.P for t in self.tracks])
            d = self.dim
            d2, logdet = mahalanobis(x[:, :d], p[:, :d, :d], z, r)
            if self.params.association == "nn":
                pairs = nearest_neighbour(d2, self._gate)
            else:
                pr = self.params
                pairs = nn_jpda(d2, logdet, self._gate, pr.detection_probability, pr.clutter_density, d)
        matched_t = np.zeros(len(self.tracks), dtype=bool)
        matched_d = np.zeros(n_det, dtype=bool)
        if pairs:
            rows, cols = map(list, zip(*pairs))
            self.update_filters([self.tracks[i] for i in rows], cols, z, r)
        for i, j in pairs:
            t = self.tracks[i]
            t.last_box = boxes[j]
            t.camera_id = camera_id
            self.on_update(t, boxes[j])
            t.record(True, self.params.confirm_hits)
            matched_t[i] = matched_d[j] = True
            track_of[j] = t.id
        if not matched_t.all():
            idle = [i for i in range(len(self.tracks)) if not matched_t[i]]
            seen = np.ones(len(idle), dtype=bool)
            if expected is not None:
                seen = expected(np.stack([self.tracks[i].kf.x[:2] for i in idle]))
            for i, s in zip(idle, seen):
                if s:
                    self.tracks[i].record(False, self.params.confirm_hits)
        self._prune()
        unmatched = np.flatnonzero(~matched_d)
        for j in unmatched[self.may_start(boxes[unmatched])]:
            track_of[j] = self._birth(stamp, self.new_filter(j, z, r), boxes[j], camera_id)
        return track_of

    def may_start(self, boxes: np.ndarray) -> np.ndarray:
        """Which unassociated detections (boxes (n, 5)) may start a new track (all, unless a subclass says)."""
        return np.ones(len(boxes), dtype=bool)

    def on_update(self, track: TrackState, box: np.ndarray) -> None:
        """Hook run after a track is updated with detection ``box``."""

    def _prune(self) -> None:
        keep = []
        for t in self.tracks:
            if t.confirmed and t.misses >= self.params.max_misses:
                continue
            if t.hopeless(self.params.confirm_hits) or self.too_uncertain(t):
                continue
            keep.append(t)
        self.tracks = keep

    def _birth(self, stamp: float, kf: KalmanFilter, box: np.ndarray, camera_id: str) -> int:
        t = TrackState(self._next_id, kf, stamp, box, camera_id, self.params.confirm_window)
        self.on_update(t, box)
        if self.params.confirm_hits <= 1:
            t.confirmed = True
        self._next_id += 1
        self.tracks.append(t)
        return t.id

    # --- read-out ----------------------------------------------------------------------------------------
    def predicted(self, t: TrackState, stamp: float) -> tuple[np.ndarray, np.ndarray]:
        """State and covariance of ``t`` extrapolated to ``stamp`` (the track itself is not changed)."""
        dt = stamp - t.stamp
        if dt <= 0:
            return t.kf.x.copy(), t.kf.P.copy()
        f = cv_transition(self.dim, dt)
        q = cv_process_noise(self.dim, dt, self.accel_var(t))
        return f @ t.kf.x, f @ t.kf.P @ f.T + q

    def snapshot(self, t: TrackState, stamp: float, box: np.ndarray | None = None) -> TrackEstimate:
        """The ``TrackEstimate`` of ``t`` at ``stamp``."""
        x, p = self.predicted(t, stamp)
        d = self.dim
        return TrackEstimate(
            id=t.id,
            confirmed=t.confirmed,
            stamp=max(stamp, t.stamp),
            x=float(x[0]),
            y=float(x[1]),
            vx=float(x[d]),
            vy=float(x[d + 1]),
            cov=p[:2, :2].copy(),
            last_box=np.array(t.last_box, dtype=np.float64),
            camera_id=t.camera_id,
            hits=t.hits,
            misses=t.misses,
            box=box,
        )
