"""The tracker on live detection streams: both orderings and the fusion, one parameter set.

A live stream needs two orderings, for two different reasons. Each camera's messages first pass the
**sequence order** (SeqReorder, ``seq_window_s`` on the host clock): K proposal/verifier workers deliver a
camera's frames out of order, and the numbers that never come are the end-to-end frame losses. The released
messages then go to the WorldTracker, whose **stamp order** across cameras (``reorder_window_s`` on the
stamps) and time policy decide what is fused and when. Both are configured by one WorldTrackerParams.
"""

from __future__ import annotations

import time

from pdnav_core.geometry.calibration import Calibration
from pdnav_core.schema import MAX_CAMERAS, Detections, LimitError, RobotPose, Track, Tracks
from pdnav_core.stream.reorder import SeqReorder
from pdnav_core.tracking import WorldTracker, WorldTrackerParams


class LiveTracker:
    """Detections messages in (``order``, ``expire``, then ``fuse``), Tracks messages out; not thread-safe.

    ``confirmed_only``: publish confirmed tracks only (else tentative ones too). The tracker keeps the
    calibrations of at most MAX_CAMERAS cameras; the calibrations given up front count towards it."""

    def __init__(self, calibrations: dict[str, Calibration], params: WorldTrackerParams | None = None,
                 confirmed_only: bool = True) -> None:
        self.tracker = WorldTracker(calibrations, params)
        self.seq_order = SeqReorder(self.tracker.params)
        self.confirmed_only = confirmed_only

    def add_calibration(self, camera: str, cal: Calibration) -> bool:
        """Use ``cal`` for ``camera`` from now on; True when the camera is new. LimitError ``too_many_cameras``
        for a new camera past MAX_CAMERAS (known cameras' calibrations are never evicted)."""
        known = self.tracker.calibrations
        new = camera not in known
        if new and len(known) >= MAX_CAMERAS:
            raise LimitError("too_many_cameras", f"{MAX_CAMERAS} cameras known already, calibration of "
                                                 f"{camera!r} refused")
        known[camera] = cal
        return new

    def order(self, det: Detections, now: float) -> list[Detections]:
        """Take one message (``now``: host clock, s); returns the messages its camera's order now releases.

        A camera without a calibration keeps no per-camera state: its message comes straight back, for the
        tracker to refuse and count."""
        if det.camera not in self.tracker.calibrations:
            return [det]
        return self.seq_order.push(det.camera, det.seq, det.stamp, det, det.skipped, now)

    def expire(self, now: float) -> list[Detections]:
        """The messages released by giving up on missing numbers that were waited for long enough."""
        return [msg for _camera, msg in self.seq_order.expire(now)]

    def fuse(self, det: Detections, robot: RobotPose | None, now: float) -> Tracks | None:
        """Fuse one ordered message (``robot``: the latest robot pose, for robot-mounted cameras); returns the
        tracks at its admitted stamp, with the tracking time as ``timing["track"]`` (s), or None when the
        time policy refused it (counted in the tracker's rejections)."""
        t0 = time.perf_counter()
        robot_pose = (robot.x, robot.y, robot.theta) if robot else None
        self.tracker.add_detections(det.camera, det.stamp, det.boxes, robot_pose=robot_pose, now=now,
                                    foot_refined=det.foot_refined)
        stamp = self.tracker.admitted_stamp
        if stamp is None:
            return None
        tracks = [Track(t.id, t.x, t.y, t.vx, t.vy, t.cov)
                  for t in self.tracker.tracks_at(stamp, confirmed_only=self.confirmed_only)]
        return Tracks(stamp, det.camera, det.seq, tracks, {**det.timing, "track": time.perf_counter() - t0})

    def counters(self) -> dict[str, int]:
        """Running totals for the service's stats: frames never received (``dropped``), ``late``, ``seq_jump``,
        ``restarted``, what the tracker refused (``rejected`` and ``rejected_<reason>``) and its events."""
        order, tracker = self.seq_order, self.tracker
        rejected = {f"rejected_{reason}": n for reason, n in tracker.rejections.items()}
        return {"dropped": order.dropped, "late": order.late, "seq_jump": order.jumps, "restarted": order.restarts,
                "rejected": sum(tracker.rejections.values()), **rejected, **tracker.events}
