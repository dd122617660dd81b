"""Tracker: every camera's detections -> one set of world tracks on the floor.

Subscribes ``cam/*/detections`` (each camera's order restored by services.reorder), ``cam/*/info``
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

from pdnav_core.schema import (MAX_CAMERAS, CameraInfo, Detections, LimitError, RobotPose, Track, Tracks,
                               check_camera_key)
from services.common import ServiceRuntime, add_common_args
from services.reorder import SeqReorder


def add_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--calibration", help="calibration file of the cameras (else taken from cam/*/info)")
    p.add_argument("--association", choices=("nn", "nnjpda"), default="nn",
                   help="data association: nearest neighbour or NN-JPDA (default: nn)")
    p.add_argument("--reorder-window", type=float, default=0.15,
                   help="seconds to wait for a missing frame of a camera before skipping it (default: 0.15)")
    p.add_argument("--all-tracks", action="store_true", help="publish tentative tracks too (default: confirmed)")
    p.add_argument("--max-future", type=float, default=0.5, metavar="S",
                   help="refuse detections stamped more than S seconds ahead of this host's clock; a camera whose "
                        "clock stepped is re-anchored after 5 agreeing messages (default: 0.5)")
    add_common_args(p)


def serve(args: argparse.Namespace) -> int:
    from pdnav_core.geometry.calibration import load_calibrations
    from pdnav_core.tracking import WorldTracker, WorldTrackerParams

    calibrations = load_calibrations(args.calibration) if args.calibration else {}
    tracker = WorldTracker(calibrations, WorldTrackerParams(association=args.association, max_future_s=args.max_future))
    reorder = SeqReorder(args.reorder_window)
    rt = ServiceRuntime("tracker", args)
    pub = rt.data_publisher(rt.keys.tracks)
    lock = threading.Lock()
    pose: dict[str, RobotPose] = {}

    def on_info(key: str, payload: bytes) -> None:
        info = CameraInfo.decode(payload)
        check_camera_key(rt.keys, key, info)
        with lock:
            if info.camera not in tracker.calibrations:
                if len(tracker.calibrations) >= MAX_CAMERAS:  # real cameras' calibrations are never evicted
                    raise LimitError("too_many_cameras", f"{key}: {MAX_CAMERAS} cameras known already, "
                                                         f"calibration of {info.camera!r} refused")
                rt.log.info("calibration of camera %s received", info.camera)
            tracker.calibrations[info.camera] = info.calibration()

    def on_pose(_key: str, payload: bytes) -> None:
        pose["robot"] = RobotPose.decode(payload)

    def fuse(det: Detections) -> None:
        t0 = time.perf_counter()
        robot = pose.get("robot")
        robot_pose = (robot.x, robot.y, robot.theta) if robot else None
        tracker.add_detections(det.camera, det.stamp, det.boxes, robot_pose=robot_pose, now=time.time())
        rt.stats.count("processed")
        stamp = tracker.admitted_stamp
        if stamp is None:  # refused by the time policy (counted): nothing to say at that stamp
            return
        tracks = [Track(t.id, t.x, t.y, t.vx, t.vy, t.cov)
                  for t in tracker.tracks_at(stamp, confirmed_only=not args.all_tracks)]
        dt = time.perf_counter() - t0
        pub.put(Tracks(stamp, det.camera, det.seq, tracks, {**det.timing, "track": dt}).encode())
        rt.stats.count("published")
        rt.stats.latency("track", dt)
        rt.stats.latency("age", time.time() - stamp)

    def sync_counts() -> None:
        rejected = {f"rejected_{reason}": n for reason, n in tracker.rejections.items()}
        rt.stats.set_totals({"dropped": reorder.dropped, "late": reorder.late, "seq_jump": reorder.jumps,
                             "restarted": reorder.restarts, "rejected": sum(tracker.rejections.values()),
                             **rejected, **tracker.events})

    def on_detections(key: str, payload: bytes) -> None:
        det = Detections.decode(payload)
        check_camera_key(rt.keys, key, det)
        with lock:
            if det.camera not in tracker.calibrations:  # refused and counted; keeps no per-camera state
                rt.guarded(fuse, det)
            else:
                for msg in reorder.push(det.camera, det.seq, det.stamp, det, det.skipped, time.time()):
                    rt.guarded(fuse, msg)
            sync_counts()

    def expire() -> None:
        with lock:
            for _camera, msg in reorder.expire(time.time()):
                rt.guarded(fuse, msg)
            sync_counts()

    rt.consume(rt.keys.cam("*", "info"), on_info)
    rt.consume(rt.keys.pose, on_pose)
    rt.consume(rt.keys.cam("*", "detections"), on_detections)
    rt.every(0.02, expire, "reorder")
    return rt.run()
