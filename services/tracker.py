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

import argparse
import threading
import time

from pdnav_core.schema import CameraInfo, Detections, RobotPose, check_camera_key
from pdnav_core.stream.tracking import LiveTracker
from pdnav_core.tracking.params import WorldTrackerParams
from services.common import ServiceRuntime, add_common_args


def add_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--calibration", help="calibration file of the cameras (else taken from cam/*/info)")
    p.add_argument("--association", choices=("nn", "nnjpda"), default="nn",
                   help="data association: nearest neighbour or NN-JPDA (default: nn)")
    p.add_argument("--reorder-window", type=float, default=WorldTrackerParams.seq_window_s,
                   help="seconds to wait for a missing frame of a camera before skipping it "
                        f"(default: {WorldTrackerParams.seq_window_s:g})")
    p.add_argument("--all-tracks", action="store_true", help="publish tentative tracks too (default: confirmed)")
    p.add_argument("--max-future", type=float, default=0.5, metavar="S",
                   help="refuse detections stamped more than S seconds ahead of this host's clock; a camera whose "
                        "clock stepped is re-anchored after 5 agreeing messages (default: 0.5)")
    add_common_args(p)


def serve(args: argparse.Namespace) -> int:
    from pdnav_core.geometry.calibration import load_calibrations

    calibrations = load_calibrations(args.calibration) if args.calibration else {}
    params = WorldTrackerParams(association=args.association, max_future_s=args.max_future,
                                seq_window_s=args.reorder_window)
    live = LiveTracker(calibrations, params, confirmed_only=not args.all_tracks)
    rt = ServiceRuntime("tracker", args)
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
