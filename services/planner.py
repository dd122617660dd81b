"""Planner: tracks + robot pose + goal -> a human-aware plan on ``robot/plan``.

Subscribes ``tracks`` (latest-wins), ``robot/pose`` and ``robot/goal`` (reliable). Every tick it asks
pdnav_core.stream.planning.LivePlanner for a plan: again when the replan policy (pdnav_core.planning.ReplanPolicy)
says the current plan no longer holds, or at once when the goal changes; the current plan is also re-sent every
second for late subscribers. Without a pose message the robot is assumed to stand at ``--start``. A goal or pose off the map
(however far: 1e308 too) is answered once with status ``invalid_request``, which replaces the previous plan;
tracks with absurd positions or speeds are counted by reason and left out (or kept as standing).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from pdnav_core.errors import ConfigError, InputError
from pdnav_core.schema import Goal, RobotPose, Tracks
from pdnav_core.stream.planning import LivePlanner


def _floats(text: str, n: tuple[int, ...], what: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise ConfigError(f"{what}: expected comma-separated numbers, got {text!r}") from None
    if len(values) not in n or not all(np.isfinite(values)):
        raise ConfigError(f"{what}: expected {' or '.join(map(str, n))} finite numbers, got {text!r}")
    return values


def add_args(p: argparse.ArgumentParser) -> None:
    from services.common import add_common_args

    p.add_argument("--map", required=True, help="ROS map_server YAML of the floor map")
    p.add_argument("--start", default="0,0,0", help="robot pose x,y[,theta] (m, rad) until robot/pose arrives "
                                                    "(default: 0,0,0)")
    p.add_argument("--goal", help="initial goal x,y (m) (default: none, wait for robot/goal)")
    p.add_argument("--tick", type=float, default=0.1, help="seconds between replan checks (default: 0.1)")
    add_common_args(p)


def serve(args: argparse.Namespace) -> int:
    from pdnav_core.planning.grid import OccupancyGrid
    from pdnav_core.planning.planner import HumanAwarePlanner
    from services.common import ServiceRuntime

    start = _floats(args.start, (2, 3), "--start")
    goal = _floats(args.goal, (2,), "--goal") if args.goal else None
    live = LivePlanner(HumanAwarePlanner(OccupancyGrid.from_yaml(args.map)), (start + (0.0,))[:3], goal)
    rt = ServiceRuntime("planner", args)
    pub = rt.control_publisher(rt.keys.plan)

    def on_tracks(_key: str, payload: bytes) -> None:
        msg = Tracks.decode(payload)
        for reason, n in live.on_tracks(msg).items():
            what = "kept as standing" if reason == "track_too_fast" else "left out"
            rt.report(reason, InputError(f"tracks {msg.camera}#{msg.seq}: {n} track(s) {what} ({reason})"))

    def on_goal(_key: str, payload: bytes) -> None:
        msg = Goal.decode(payload)
        live.on_goal(msg)
        rt.log.info("new goal (%.6g, %.6g)", msg.x, msg.y)

    def tick() -> None:
        out = live.tick(time.time())
        if out is None:
            return
        if out.error is not None:
            rt.report("plan_request", out.error)
        rt.stats.latency("plan", out.seconds)
        rt.stats.latency("age", time.time() - out.plan.tracks_stamp)
        pub.put(out.plan.encode())
        rt.stats.count("processed")
        rt.stats.count("published")

    def resend() -> None:
        if live.plan is not None:
            pub.put(live.plan.encode())

    rt.consume(rt.keys.tracks, on_tracks, latest=1)
    rt.consume(rt.keys.pose, lambda _key, payload: live.on_pose(RobotPose.decode(payload)))
    rt.consume(rt.keys.goal, on_goal)
    rt.every(args.tick, tick, "tick")
    rt.every(1.0, resend, "resend")
    return rt.run()
