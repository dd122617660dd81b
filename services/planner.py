"""Planner: tracks + robot pose + goal -> a human-aware plan on ``robot/plan``.

Subscribes ``tracks`` (latest-wins), ``robot/pose`` and ``robot/goal`` (reliable). Every tick it asks the
replan policy (pdnav_core.planning.ReplanPolicy) whether the current plan still holds and plans again
when not, or at once when the goal changes; the current plan is also re-sent every second for late
subscribers. Without a pose message the robot is assumed to stand at ``--start``. A goal or pose off the map
(however far: 1e308 too) is answered once with status ``invalid_request``, which replaces the previous plan;
tracks with absurd positions or speeds are counted by reason and left out (or kept as standing).
"""

from __future__ import annotations

import argparse
import threading
import time
from collections import Counter

import numpy as np

from pdnav_core.errors import ConfigError, InputError
from pdnav_core.schema import Goal, Plan, RobotPose, Tracks


def _floats(text: str, n: tuple[int, ...], what: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise ConfigError(f"{what}: expected comma-separated numbers, got {text!r}") from None
    if len(values) not in n or not all(np.isfinite(values)):
        raise ConfigError(f"{what}: expected {' or '.join(map(str, n))} finite numbers, got {text!r}")
    return values


def track_problems(msg: Tracks) -> Counter:
    """How many of ``msg``'s tracks the planner leaves out or slows down, by reason (see ``usable_person``)."""
    from pdnav_core.planning.planner import usable_person
    from pdnav_core.planning.social import Person

    reasons = Counter(usable_person(Person(t.x, t.y, t.vx, t.vy, t.id))[1] for t in msg.tracks)
    del reasons[""]
    return reasons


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
    from pdnav_core.planning.replan import ReplanPolicy
    from pdnav_core.planning.social import Person
    from services.common import ServiceRuntime

    planner = HumanAwarePlanner(OccupancyGrid.from_yaml(args.map))
    policy = ReplanPolicy()
    start = _floats(args.start, (2, 3), "--start")
    state: dict = {
        "pose": (start + (0.0,))[:3],
        "goal": _floats(args.goal, (2,), "--goal") if args.goal else None,
        "goal_changed": args.goal is not None,
        "tracks": None,
        "plan": None,
    }
    lock = threading.Lock()
    rt = ServiceRuntime("planner", args)
    pub = rt.control_publisher(rt.keys.plan)

    def on_tracks(_key: str, payload: bytes) -> None:
        msg = Tracks.decode(payload)
        with lock:
            state["tracks"] = msg
        for reason, n in track_problems(msg).items():
            what = "kept as standing" if reason == "track_too_fast" else "left out"
            rt.report(reason, InputError(f"tracks {msg.camera}#{msg.seq}: {n} track(s) {what} ({reason})"))

    def on_pose(_key: str, payload: bytes) -> None:
        msg = RobotPose.decode(payload)
        with lock:
            state["pose"] = (msg.x, msg.y, msg.theta)

    def on_goal(_key: str, payload: bytes) -> None:
        msg = Goal.decode(payload)
        with lock:
            state["goal"], state["goal_changed"] = (msg.x, msg.y), True
        rt.log.info("new goal (%.6g, %.6g)", msg.x, msg.y)

    def tick() -> None:
        with lock:
            goal, pose, tracks, changed = state["goal"], state["pose"], state["tracks"], state["goal_changed"]
            state["goal_changed"] = False
        if goal is None:
            return
        people = [Person(t.x, t.y, t.vx, t.vy, t.id) for t in (tracks.tracks if tracks else [])]
        now = time.time()
        if changed:
            replan, reason = True, "goal changed"
        else:
            replan, reason = policy.should_replan(pose, people, now)
        if not replan:
            return
        stamp = tracks.stamp if tracks else now
        t0 = time.perf_counter()
        try:
            result = planner.plan(pose, goal, people, stamp=stamp)
            policy.accept(result, now)
            plan = Plan(now, stamp, result.status, result.waypoints, result.cost if result.ok else 0.0,
                        result.reason or reason, np.array([goal]))
        except InputError as exc:
            rt.report("plan_request", exc)
            plan = Plan(now, stamp, "invalid_request", np.zeros((0, 2)), 0.0, str(exc), np.array([goal]))
            with lock:  # a bad goal is answered once, not retried every tick
                if state["goal"] == goal:
                    state["goal"] = None
        rt.stats.latency("plan", time.perf_counter() - t0)
        rt.stats.latency("age", time.time() - stamp)
        state["plan"] = plan
        pub.put(plan.encode())
        rt.stats.count("processed")
        rt.stats.count("published")

    def resend() -> None:
        if state["plan"] is not None:
            pub.put(state["plan"].encode())

    rt.consume(rt.keys.tracks, on_tracks, latest=1)
    rt.consume(rt.keys.pose, on_pose)
    rt.consume(rt.keys.goal, on_goal)
    rt.every(args.tick, tick, "tick")
    rt.every(1.0, resend, "resend")
    return rt.run()
