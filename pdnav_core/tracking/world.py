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

import numba
import numpy as np
from filterpy.kalman import KalmanFilter

from pdnav_core.geometry.calibration import Calibration
from pdnav_core.geometry.camera import CameraModel
from pdnav_core.geometry.floor import FloorNoise, floor_to_image, project_boxes
from pdnav_core.geometry.height_prior import fuse_foot_and_height
from pdnav_core.geometry.transforms import RigidTransform, planar_pose
from pdnav_core.errors import PdnavError
from pdnav_core.tracking.clock import CameraClock
from pdnav_core.tracking.kalman import (bearing_update, cv_process_noise, cv_transition, max_eig2,
                                        new_filter, predict_many, update_information, update_many)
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
    info: np.ndarray | None = None
    info_vector: np.ndarray | None = None
    occluders: np.ndarray | None = None
    """(n, 5) every valid box of the frame (also those giving no floor point: they still hide people), and
    ``own`` (D,) the row of each of ``boxes`` in it (the hidden-feet rule, ``_FloorTrackSet._feet_hidden``)."""
    own: np.ndarray | None = None
    noise: FloorNoise | None = None
    """The foot-pixel noise the boxes were projected with."""


class _FloorTrackSet(TrackSet):
    """Floor tracks ``[x, y, vx, vy]`` (m, m/s); with the ``foot_height`` measurement also the person's height ``H``
    (m, a slow random walk), so that each person's height is learned once and the height prior counts once."""

    def __init__(self, params: WorldTrackerParams) -> None:
        super().__init__(params, dim=2)
        self.wp = params
        self.with_height = params.measurement == "foot_height"
        self.info: np.ndarray | None = None
        """(D, 3, 3) and (D, 3): what the detections being fused say about (x, y, H) (``FloorPoints.info``)."""
        self.info_vector: np.ndarray | None = None
        self.fusing: tuple[CameraModel, _Measurement] | None = None
        """The camera and the message being fused, for the hidden-feet rule (``_feet_hidden``)."""

    def accel_var(self, track: TrackState) -> float:
        return self.wp.accel_std**2

    def init_velocity_std(self, z: np.ndarray) -> float:
        return self.wp.init_velocity_std

    def too_uncertain(self, track: TrackState) -> bool:
        return max_eig2(track.kf.P) > self.wp.max_position_std**2

    def motion(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Transition F and process noise Q over ``dt`` s: constant velocity, and the height's random walk."""
        f, q = cv_transition(2, dt), cv_process_noise(2, dt, self.wp.accel_std**2)
        if not self.with_height:
            return f, q
        f5, q5 = np.eye(5), np.zeros((5, 5))
        f5[:4, :4], q5[:4, :4] = f, q
        q5[4, 4] = self.wp.height_prior.drift_std**2 * dt
        return f5, q5

    def predicted(self, t: TrackState, stamp: float) -> tuple[np.ndarray, np.ndarray]:
        dt = stamp - t.stamp
        if dt <= 0:
            return t.kf.x.copy(), t.kf.P.copy()
        f, q = self.motion(dt)
        return f @ t.kf.x, f @ t.kf.P @ f.T + q

    def predict_filters(self, tracks: list[TrackState], dt: float) -> None:
        """All tracks share one motion model: one batched predict."""
        self._store(tracks, *predict_many(*self._stack(tracks), *self.motion(dt)))

    def update_filters(self, tracks: list[TrackState], det: list[int], z: np.ndarray, r: np.ndarray) -> None:
        """One batched update: the floor point, or with the height state what the box says about (x, y, H)."""
        x, p = self._stack(tracks)
        if self.with_height:
            self._store(tracks, *update_information(x, p, self.info[det], self.info_vector[det], _HEIGHT_SLOTS))
            return
        det = np.asarray(det)
        hidden = self._feet_hidden(x, det)
        full, hid = np.flatnonzero(~hidden), np.flatnonzero(hidden)
        if len(full):
            self._store([tracks[i] for i in full], *update_many(x[full], p[full], z[det[full]], r[det[full]]))
        if len(hid):
            xy_cam = self.fusing[1].world_from_cam.translation[:2]  # the camera's floor position: bearings' origin
            self._store([tracks[i] for i in hid], *bearing_update(x[hid], p[hid], z[det[hid]], r[det[hid]], xy_cam))

    def _feet_hidden(self, x: np.ndarray, det: np.ndarray) -> np.ndarray:
        """Which of the tracks ``x`` (T, n), about to be updated with detections ``det`` (T,), see them with their
        feet hidden (``WorldTrackerParams.hidden_feet_px``): the track's floor position projected into the image
        gives the row where its feet should be. If a stretch of ``feet_span`` of the box's width, centred, on that
        row lies inside another box of the frame reaching at least ``hidden_feet_px`` lower (a nearer person), and
        the box's bottom lies more than ``hidden_feet_sigma`` of its foot-row noise below that row, the bottom is
        taken for a guess pulled toward the nearer person's feet (where the foot refinement tends to put hidden
        feet) and only the box's bearing updates the track. The track's row decides, not the box's: the box's own
        bottom is what the occlusion corrupts. ``foot`` measurement only (``foot_height`` has its own cue rules)."""
        px = self.wp.hidden_feet_px
        if px is None or self.fusing is None or len(self.fusing[1].occluders) < 2:
            return np.zeros(len(det), dtype=bool)
        camera, m = self.fusing
        v = floor_to_image(camera, m.world_from_cam, x[:, :2])[0][:, 1]
        return _hidden_feet_kernel(m.boxes[det, :4], m.own[det], m.occluders[:, :4], v, float(px),
                                   self.wp.feet_span, self.wp.hidden_feet_sigma, m.noise.pixel_sigma,
                                   m.noise.height_frac)

    def new_filter(self, j: int, z: np.ndarray, r: np.ndarray) -> KalmanFilter:
        """At rest; with the height state, the box's (x, y, H) under the height prior."""
        if not self.with_height:
            return super().new_filter(j, z, r)
        prior = self.wp.height_prior
        info, vec = self.info[j].copy(), self.info_vector[j].copy()
        info[2, 2] += 1 / prior.std**2
        vec[2] += prior.mean / prior.std**2
        cov3 = np.linalg.inv(info)
        mean, cov = np.zeros(5), np.zeros((5, 5))
        mean[_HEIGHT_SLOTS] = cov3 @ vec
        cov[np.ix_(_HEIGHT_SLOTS, _HEIGHT_SLOTS)] = cov3
        cov[2, 2] = cov[3, 3] = self.wp.init_velocity_std**2
        return new_filter(mean, cov, 2)

    @staticmethod
    def _stack(tracks: list[TrackState]) -> tuple[np.ndarray, np.ndarray]:
        return np.stack([t.kf.x for t in tracks]), np.stack([t.kf.P for t in tracks])

    @staticmethod
    def _store(tracks: list[TrackState], x: np.ndarray, p: np.ndarray) -> None:
        for t, xt, pt in zip(tracks, x, p):
            t.kf.x, t.kf.P = xt, pt


@numba.njit(cache=True)
def _hidden_feet_kernel(own: np.ndarray, own_row: np.ndarray, occluders: np.ndarray, v: np.ndarray, px: float,
                        span: float, sigmas: float, pixel_sigma: float, height_frac: float) -> np.ndarray:
    """``_FloorTrackSet._feet_hidden`` per pair: box ``own[i]`` (x, y, w, h; row ``own_row[i]`` of ``occluders``)
    seen by a track whose feet project to row ``v[i]``."""
    out = np.zeros(len(own), dtype=np.bool_)
    for i in range(len(own)):
        x, y, w, h = own[i, 0], own[i, 1], own[i, 2], own[i, 3]
        row_std = np.sqrt(pixel_sigma**2 + (height_frac * h) ** 2)
        if not y + h > v[i] + sigmas * row_std:
            continue
        lo, hi = x + 0.5 * w * (1.0 - span), x + 0.5 * w * (1.0 + span)
        for k in range(len(occluders)):
            ox, oy, ow, oh = occluders[k, 0], occluders[k, 1], occluders[k, 2], occluders[k, 3]
            if k != own_row[i] and hi >= ox and lo <= ox + ow and v[i] > oy and oy + oh >= v[i] + px:
                out[i] = True
                break
    return out


_HEIGHT_SLOTS = np.array([0, 1, 4])
"""State entries x, y, H of a floor track with the height state."""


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
        foot_refined: bool = False,
    ) -> int:
        """Queue one camera frame's detections ``(n, 5)`` = x, y, w, h, score (px) taken at ``stamp_s`` (s).

        ``robot_pose`` is the robot's world pose ``(x, y, yaw)`` (or a world←robot RigidTransform) at the
        frame's stamp; robot-mounted cameras need it. ``now`` is the tracker's clock (s, the stamps' epoch) for
        the time policy; None (offline) trusts the stamps. ``foot_refined``: the boxes' bottoms were moved onto
        the feet (``foot_refine``), so their foot rows take ``refined_floor_noise``. Returns the number of boxes
        accepted; everything else is counted in ``rejections``. Fuses whatever the reorder buffer releases.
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
        noise = self.params.refined_floor_noise if foot_refined else self.params.floor_noise
        if self.params.measurement == "foot_height":
            floor = fuse_foot_and_height(cal.camera, world_from_cam, boxes[:, :4], noise, self.params.height_prior)
            reason, why = "no_floor_fit", "no usable range cue, or the fit is too uncertain"
        else:
            floor = project_boxes(cal.camera, world_from_cam, boxes[:, :4], noise)
            reason, why = "ray_misses_floor", "foot ray misses the floor ahead"
        reject(self.rejections, reason, int((~floor.valid).sum()), f"{where}: {why}", logging.DEBUG)
        lo, hi = self.params.height_range
        odd = floor.valid & ((floor.height < lo) | (floor.height > hi))
        reject(self.rejections, "implausible_height", int(odd.sum()), f"{where}: box implies a person outside {lo}-{hi} m",
               logging.DEBUG)
        v = floor.valid & ~odd
        m = _Measurement(camera_id, stamp, floor.xy[v], floor.cov[v], boxes[v], world_from_cam,
                         None if floor.info is None else floor.info[v],
                         None if floor.info_vector is None else floor.info_vector[v], boxes, np.flatnonzero(v), noise)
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

        self._set.info, self._set.info_vector = m.info, m.info_vector
        self._set.fusing = (cal.camera, m)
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
