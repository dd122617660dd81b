"""Tracker: every camera's detections -> one set of world tracks on the floor.

Subscribes ``cam/*/detections`` (ordered and fused by pdnav_core.stream.tracking.LiveTracker), ``cam/*/info``
(calibrations; a ``--calibration`` file may give them up front) and ``robot/pose`` (for robot-mounted
cameras: the latest pose is used), and publishes Tracks on ``tracks`` after every frame the time policy
admits, stamped on the tracker's time line. Its ``dropped`` counter is the exact end-to-end count of frames
that never reached it; ``rejected_<reason>`` counts what the tracker did not fuse, by reason (e.g.
``rejected_stamp_future``), ``clock_step`` the re-anchored camera clocks, ``restarted`` and ``seq_jump`` the
renumbered sources and wild sequence numbers (docs/WIRE_SCHEMA.md, "Time policy").
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

from pdnav_core.schema import CameraInfo, Detections, RobotPose, check_camera_key
from pdnav_core.stream.tracking import LiveTracker
from pdnav_core.tracking.params import WorldTrackerParams
from services.common import ServiceRuntime, ZenohOptions
from services.config import group, option


@dataclass
class TrackerConfig:
    """What ``pdnav serve tracker`` runs with."""

    calibration: str | None = option(None, "calibration file of the cameras; unset: taken from cam/*/info")
    association: str = option("nn", "data association: nearest neighbour or NN-JPDA", choices=("nn", "nnjpda"))
    reorder_window: float = option(WorldTrackerParams.seq_window_s, "seconds to wait for a missing frame of a "
                                                                    "camera before skipping it")
    all_tracks: bool = option(False, "publish tentative tracks too, not only confirmed ones")
    max_future: float = option(0.5, "refuse detections stamped more than S seconds ahead of this host's clock; a "
                                    "camera whose clock stepped is re-anchored after 5 agreeing messages",
                               metavar="S")
    zenoh: ZenohOptions = group(ZenohOptions, "zenoh and keys")

    def __post_init__(self) -> None:
        self.params()

    def params(self) -> WorldTrackerParams:
        """The tracker parameters these options set (ConfigError when invalid)."""
        return WorldTrackerParams(association=self.association, max_future_s=self.max_future,
                                  seq_window_s=self.reorder_window)


def serve(config: TrackerConfig) -> int:
    from pdnav_core.geometry.calibration import load_calibrations

    calibrations = load_calibrations(config.calibration) if config.calibration else {}
    live = LiveTracker(calibrations, config.params(), confirmed_only=not config.all_tracks)
    rt = ServiceRuntime("tracker", config.zenoh)
    pub = rt.data_publisher(rt.keys.tracks)
    lock = threading.Lock()
    pose: dict[str, RobotPose] = {}

    def on_info(key: str, payload: bytes) -> None:
        info = CameraInfo.decode(payload)
        check_camera_key(rt.keys, key, info)
        with lock:
            if live.add_calibration(info.camera, info.calibration()):
                rt.log.info("calibration of camera %s received", info.camera)

    def on_pose(_key: str, payload: bytes) -> None:
        pose["robot"] = RobotPose.decode(payload)

    def fuse(det: Detections) -> None:
        msg = live.fuse(det, pose.get("robot"), time.time())
        rt.stats.count("processed")
        if msg is None:  # refused by the time policy (counted): nothing to say at that stamp
            return
        pub.put(msg.encode())
        rt.stats.count("published")
        rt.stats.latency("track", msg.timing["track"])
        rt.stats.latency("age", time.time() - msg.stamp)

    def on_detections(key: str, payload: bytes) -> None:
        det = Detections.decode(payload)
        check_camera_key(rt.keys, key, det)
        with lock:
            for msg in live.order(det, time.time()):
                rt.guarded(fuse, msg)
            rt.stats.set_totals(live.counters())

    def expire() -> None:
        with lock:
            for msg in live.expire(time.time()):
                rt.guarded(fuse, msg)
            rt.stats.set_totals(live.counters())

    rt.consume(rt.keys.cam("*", "info"), on_info)
    rt.consume(rt.keys.pose, on_pose)
    rt.consume(rt.keys.cam("*", "detections"), on_detections)
    rt.every(0.02, expire, "reorder")
    return rt.run()
