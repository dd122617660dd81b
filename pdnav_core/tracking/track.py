"""Tracks: the read-only ``TrackEstimate`` the trackers return and the mutable per-track filter state.

The wire type of a tracked person (what the tracker publishes and the planner and viewer read) is
``pdnav_core.schema.Track``; a ``TrackEstimate`` also holds what only the trackers' callers need (life cycle,
last box, image-plane box)."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np
from filterpy.kalman import KalmanFilter


@dataclass(frozen=True)
class TrackEstimate:
    """One tracked person as a tracker estimates it at time ``stamp`` (s).

    World tracker: ``x, y`` floor position (m), ``vx, vy`` (m/s), ``cov`` the 2x2 position covariance (m²).
    Image tracker: the same in pixels of the box centre, and ``box`` the estimated box ``(x, y, w, h)``.
    ``last_box`` is the last associated detection ``(x, y, w, h, score)`` and ``camera_id`` its camera.
    """

    id: int
    confirmed: bool
    stamp: float
    x: float
    y: float
    vx: float
    vy: float
    cov: np.ndarray
    last_box: np.ndarray
    camera_id: str
    hits: int
    misses: int
    box: np.ndarray | None = None


@dataclass(eq=False)
class TrackState:
    """A track's Kalman filter and life-cycle counters (internal to the trackers)."""

    id: int
    kf: KalmanFilter
    stamp: float
    last_box: np.ndarray
    camera_id: str
    confirm_window: int
    aspect: float = float("nan")
    confirmed: bool = False
    hits: int = 1
    misses: int = 0
    history: deque = field(init=False)

    def __post_init__(self) -> None:
        self.history = deque([True], maxlen=self.confirm_window)

    def record(self, hit: bool, confirm_hits: int) -> None:
        """Log whether the track was seen when it was expected, and confirm it after N hits in M."""
        self.history.append(hit)
        if hit:
            self.hits += 1
            self.misses = 0
        else:
            self.misses += 1
        if not self.confirmed and sum(self.history) >= confirm_hits:
            self.confirmed = True

    def hopeless(self, confirm_hits: int) -> bool:
        """A tentative track whose window already holds too many misses to ever reach N hits."""
        return not self.confirmed and (self.history.maxlen - (len(self.history) - sum(self.history))) < confirm_hits
