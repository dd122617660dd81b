"""Planner: tracks + robot pose + goal -> a human-aware plan on ``robot/plan``.

Subscribes ``tracks`` (latest-wins), ``robot/pose`` and ``robot/goal`` (reliable). Every tick it asks
pdnav_core.stream.planning.LivePlanner for a plan: again when the replan policy (pdnav_core.planning.ReplanPolicy)
says the current plan no longer holds, or at once when the goal changes; the current plan is also re-sent every
second for late subscribers. Without a pose message the robot is assumed to stand at ``--start``. A goal or
pose off the map (however far: 1e308 too) is answered once with status ``invalid_request``, which replaces the
previous plan; tracks with absurd positions or speeds are counted by reason and left out (or kept as standing).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from pdnav_core.errors import ConfigError, InputError
from pdnav_core.schema import Goal, RobotPose, Tracks
from pdnav_core.stream.planning import LivePlanner
from services.common import ServiceRuntime, ZenohOptions
from services.config import group, option


def _check_point(values: tuple[float, ...] | None, n: tuple[int, ...], what: str) -> None:
    if values is not None and (len(values) not in n or not all(np.isfinite(values))):
        raise ConfigError(f"{what}: expected {' or '.join(map(str, n))} finite numbers, got {values}")


@dataclass
class PlannerConfig:
    """What ``pdnav serve planner`` runs with."""

    map: str = option(help="ROS map_server YAML of the floor map")
    start: tuple[float, ...] = option((0.0, 0.0, 0.0), "robot pose x,y[,theta] (m, rad) until robot/pose arrives",
                                      metavar="X,Y[,THETA]")
    goal: tuple[float, ...] | None = option(None, "initial goal x,y (m); unset: wait for robot/goal", metavar="X,Y")
    tick: float = option(0.1, "seconds between replan checks")
    zenoh: ZenohOptions = group(ZenohOptions, "zenoh and keys")

    def __post_init__(self) -> None:
        _check_point(self.start, (2, 3), "--start")
        _check_point(self.goal, (2,), "--goal")


def serve(config: PlannerConfig) -> int:
    from pdnav_core.planning.grid import OccupancyGrid
    from pdnav_core.planning.planner import HumanAwarePlanner

    live = LivePlanner(HumanAwarePlanner(OccupancyGrid.from_yaml(config.map)), (config.start + (0.0,))[:3],
                       config.goal)
    rt = ServiceRuntime("planner", config.zenoh)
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
    rt.every(config.tick, tick, "tick")
    rt.every(1.0, resend, "resend")
    return rt.run()
