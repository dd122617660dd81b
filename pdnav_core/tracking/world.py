"""People tracked on the world floor from one or more cameras, static or on the robot.

Each camera's detections are back-projected onto the floor (``pdnav_core.geometry``) and fused into
one set of constant-velocity tracks, in time-stamp order. Cameras deliver with different delays, so
measurements pass a **reorder buffer**: a message is fused once every calibrated camera has reported at
or after its stamp, or once the newest stamp seen is ``reorder_window_s`` past it (so a silent camera
delays fusion by at most the window).
A message older than what was already fused (later than the window) is not fused: it is counted in
``rejections["late"]`` and logged. Misses are only counted for tracks inside the reporting camera's
view, so a person outside one camera is not deleted by it.

Before any of that, each message passes the **time policy** (``pdnav_core.tracking.clock``): given the
tracker's clock ``now``, one stamped more than ``max_future_s`` ahead is refused (``stamp_future``), so it can
push neither the camera's last stamp nor the fused time; a camera whose clock steps (either way) is
re-anchored after ``resync_messages`` consecutive agreeing messages, counted in ``events["clock_step"]``.
The reorder horizon never runs ahead of the clock.
"""

from __future__ import annotations

import heapq
import itertools
import logging
from collections import Counter
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from pdnav_core.geometry.calibration import Calibration
from pdnav_core.geometry.floor import floor_to_image, project_boxes
from pdnav_core.geometry.height_prior import fuse_foot_and_height
from pdnav_core.geometry.transforms import RigidTransform, planar_pose
from pdnav_core.errors import PdnavError
from pdnav_core.tracking.clock import CameraClock
from pdnav_core.tracking.kalman import cv_process_noise, cv_transition, max_eig2, predict_many, update_many
from pdnav_core.tracking.params import WorldTrackerParams
from pdnav_core.tracking.track import TrackEstimate, TrackState
from pdnav_core.tracking.trackset import TrackSet
from pdnav_core.tracking.validation import clean_boxes, reject

log = logging.getLogger(__name__)

_REFUSALS = {
    "stamp_future": "stamped more than max_future_s ahead of the tracker clock",
    "stamp_backwards": "not after this camera's previous stamp",
}


@dataclass(frozen=True)
class _Measurement:
    camera_id: str
    stamp: float
    xy: np.ndarray
    cov: np.ndarray
    boxes: np.ndarray
    world_from_cam: RigidTransform


class _FloorTrackSet(TrackSet):
    def __init__(self, params: WorldTrackerParams) -> None:
        super().__init__(params, dim=2)
        self.wp = params

    def accel_var(self, track: TrackState) -> float:
        return self.wp.accel_std**2

    def init_velocity_std(self, z: np.ndarray) -> float:
        return self.wp.init_velocity_std

    def too_uncertain(self, track: TrackState) -> bool:
        return max_eig2(track.kf.P) > self.wp.max_position_std**2

    def predict_filters(self, tracks: list[TrackState], dt: float) -> None:
        """All tracks share one motion noise: one batched predict."""
        q = cv_process_noise(2, dt, self.wp.accel_std**2)
        x, p = predict_many(np.stack([t.kf.x for t in tracks]), np.stack([t.kf.P for t in tracks]), cv_transition(2, dt), q)
        for t, xt, pt in zip(tracks, x, p):
            t.kf.x, t.kf.P = xt, pt

    def update_filters(self, tracks: list[TrackState], z: np.ndarray, r: np.ndarray) -> None:
        """One batched update of the associated tracks."""
        x, p = update_many(np.stack([t.kf.x for t in tracks]), np.stack([t.kf.P for t in tracks]), z, r)
        for t, xt, pt in zip(tracks, x, p):
            t.kf.x, t.kf.P = xt, pt


class WorldTracker:
    """Tracks people on the floor (m) from detections of calibrated cameras; see the module docstring.

    ``rejections`` counts everything not fused, by reason: ``unknown_camera``, ``bad_stamp``,
    ``stamp_future``, ``stamp_backwards``, ``bad_shape``, ``missing_robot_pose``, ``bad_robot_pose``,
    ``non_finite_box``, ``non_positive_size``, ``low_score``, ``ray_misses_floor`` (``foot``) or ``no_floor_fit``
    (``foot_height`` measurement), ``implausible_height``
    (boxes), ``late`` (messages). ``events["clock_step"]`` counts re-anchored camera time bases.
    ``admitted_stamp`` is the last message's stamp on the tracker's time line, None if the time policy refused it.
    """

    def __init__(self, calibrations: dict[str, Calibration], params: WorldTrackerParams | None = None) -> None:
        self.params = params or WorldTrackerParams()
        self.calibrations = dict(calibrations)
        self.rejections: Counter = Counter()
        self.events: Counter = Counter()
        self.admitted_stamp: float | None = None
        self._set = _FloorTrackSet(self.params)
        self._buffer: list[tuple[float, int, _Measurement]] = []
        self._seq = itertools.count()
        self._clocks: dict[str, CameraClock] = {}
        self._newest = -np.inf
        self._fused_until = -np.inf

    def add_detections(
        self,
        camera_id: str,
        stamp_s: float,
        boxes_xywhs: np.ndarray,
        robot_pose: Sequence[float] | RigidTransform | None = None,
        now: float | None = None,
    ) -> int:
        """Queue one camera frame's detections ``(n, 5)`` = x, y, w, h, score (px) taken at ``stamp_s`` (s).

        ``robot_pose`` is the robot's world pose ``(x, y, yaw)`` (or a world←robot RigidTransform) at the
        frame's stamp; robot-mounted cameras need it. ``now`` is the tracker's clock (s, the stamps' epoch) for
        the time policy; None (offline) trusts the stamps. Returns the number of boxes accepted; everything
        else is counted in ``rejections``. Fuses whatever the reorder buffer releases.
        """
        self.admitted_stamp = None
        where = f"camera {camera_id!r} at {stamp_s!r}"
        cal = self.calibrations.get(camera_id)
        if cal is None:
            reject(self.rejections, "unknown_camera", 1, f"{where}: not in the calibrations {sorted(self.calibrations)}")
            return 0
        stamp = self._admit(camera_id, stamp_s, now, where)
        if stamp is None:
            return 0
        self.admitted_stamp = stamp
        if stamp < self._fused_until:
            reject(self.rejections, "late", 1, f"{where}: older than the fused time {self._fused_until:.3f} s")
            return 0
        world_from_cam = self._camera_pose(cal, robot_pose, where)
        if world_from_cam is None:
            return 0
        boxes = clean_boxes(boxes_xywhs, self.rejections, self.params.min_score, where)
        if boxes is None:
            return 0
        if self.params.measurement == "foot_height":
            floor = fuse_foot_and_height(cal.camera, world_from_cam, boxes[:, :4], self.params.floor_noise,
                                         self.params.height_prior)
            reason, why = "no_floor_fit", "no usable range cue, or the fit is too uncertain"
        else:
            floor = project_boxes(cal.camera, world_from_cam, boxes[:, :4], self.params.floor_noise)
            reason, why = "ray_misses_floor", "foot ray misses the floor ahead"
        reject(self.rejections, reason, int((~floor.valid).sum()), f"{where}: {why}", logging.DEBUG)
        lo, hi = self.params.height_range
        odd = floor.valid & ((floor.height < lo) | (floor.height > hi))
        reject(self.rejections, "implausible_height", int(odd.sum()), f"{where}: box implies a person outside {lo}-{hi} m",
               logging.DEBUG)
        v = floor.valid & ~odd
        m = _Measurement(camera_id, stamp, floor.xy[v], floor.cov[v], boxes[v], world_from_cam)
        heapq.heappush(self._buffer, (stamp, next(self._seq), m))
        self._newest = max(self._newest, stamp if now is None else min(stamp, float(now)))
        self._release(self._newest - self.params.reorder_window_s)
        return int(v.sum())

    def _admit(self, camera_id: str, stamp_s: object, now: float | None, where: str) -> float | None:
        """The time policy (module doc): the message's tracker time, or None when refused (counted, logged)."""
        try:
            stamp = float(stamp_s)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            stamp = float("nan")
        if not np.isfinite(stamp):
            reject(self.rejections, "bad_stamp", 1, f"{where}: time stamp is not a finite number")
            return None
        clock = self._clocks.setdefault(camera_id, CameraClock())
        reason = clock.refusal(stamp, now, self.params.max_future_s)
        if reason is not None:
            step = clock.suspect(stamp, now, self.params, max(self._newest, self._fused_until))
            if step is None:
                reject(self.rejections, reason, 1, f"{where}: {_REFUSALS[reason]} (tracker clock {now!r})")
                return None
            self.events["clock_step"] += 1
            log.warning("%s: clock step of %+.3f s: %d agreeing messages re-anchored this camera's time base",
                        where, step, self.params.resync_messages)
        return clock.accept(stamp, now)

    def _camera_pose(self, cal: Calibration, robot_pose: object, where: str) -> RigidTransform | None:
        if cal.mount == "static":
            return cal.pose
        if robot_pose is None:
            reject(self.rejections, "missing_robot_pose", 1, f"{where}: robot-mounted camera needs robot_pose")
            return None
        try:
            return cal.world_from_camera(planar_pose(robot_pose))  # type: ignore[arg-type]
        except PdnavError as exc:
            reject(self.rejections, "bad_robot_pose", 1, f"{where}: {exc}")
            return None

    def _release(self, horizon: float) -> None:
        """Fuse buffered messages in stamp order up to the later of ``horizon`` and every camera's last stamp."""
        waiting_for = min(self._camera_last(cid) for cid in self.calibrations)
        limit = max(horizon, waiting_for)
        while self._buffer and self._buffer[0][0] <= limit:
            _, _, m = heapq.heappop(self._buffer)
            self._fuse(m)

    def _camera_last(self, camera_id: str) -> float:
        clock = self._clocks.get(camera_id)
        return -np.inf if clock is None or clock.last is None else clock.last

    def _fuse(self, m: _Measurement) -> None:
        cal = self.calibrations[m.camera_id]

        def expected(xy: np.ndarray) -> np.ndarray:
            return floor_to_image(cal.camera, m.world_from_cam, xy)[1]

        self._set.step(m.stamp, m.xy, m.cov, m.boxes, m.camera_id, expected)
        self._fused_until = m.stamp

    def flush(self) -> None:
        """Fuse everything still in the reorder buffer (end of a recording)."""
        self._release(np.inf)

    def tracks_at(self, stamp_s: float, confirmed_only: bool = False) -> list[TrackEstimate]:
        """The tracks extrapolated to ``stamp_s`` (s); first fuses buffered messages older than the reorder window."""
        self._release(float(stamp_s) - self.params.reorder_window_s)
        return [self._set.snapshot(t, float(stamp_s)) for t in self._set.tracks if t.confirmed or not confirmed_only]

    @property
    def buffered(self) -> int:
        """Number of messages waiting in the reorder buffer."""
        return len(self._buffer)
