"""The planner on live streams: the latest tracks, robot pose and goal in; a human-aware plan out when one is due."""

from __future__ import annotations

import threading
import time
from collections import Counter
from dataclasses import dataclass

import numpy as np

from pdnav_core.errors import InputError
from pdnav_core.planning.planner import HumanAwarePlanner, usable_person
from pdnav_core.planning.replan import ReplanPolicy
from pdnav_core.planning.social import Person
from pdnav_core.schema import Goal, Plan, RobotPose, Tracks


def people(msg: Tracks | None) -> list[Person]:
    """The tracked people of ``msg`` as the planner takes them (none before any tracks)."""
    return [Person(t.x, t.y, t.vx, t.vy, t.id) for t in (msg.tracks if msg else [])]


def track_problems(msg: Tracks) -> Counter:
    """How many of ``msg``'s tracks the planner leaves out or slows down, by reason (see ``usable_person``)."""
    reasons = Counter(usable_person(p)[1] for p in people(msg))
    del reasons[""]
    return reasons


@dataclass(frozen=True)
class Replanned:
    """A new plan, and what it took."""

    plan: Plan
    error: InputError | None
    """Why the request was refused (start or goal off the map, ...): the plan's status is then ``invalid_request``."""
    seconds: float
    """Time spent planning (s)."""


class LivePlanner:
    """What the planner service keeps between messages (thread-safe: each input comes on its own thread).

    ``tick`` plans at once when the goal changed, else when the replan policy says the current plan no longer
    holds. A request the planner refuses (InputError) is answered once with status ``invalid_request``, which
    replaces the previous plan; that goal is then dropped, not retried every tick, until a new one comes.
    Until a pose arrives the robot stands at ``start``."""

    def __init__(self, planner: HumanAwarePlanner, start: tuple[float, float, float],
                 goal: tuple[float, float] | None = None, policy: ReplanPolicy | None = None) -> None:
        self.planner = planner
        self.policy = policy or ReplanPolicy()
        self.plan: Plan | None = None
        """The latest plan (re-sent for late subscribers)."""
        self._lock = threading.Lock()
        self._pose = start
        self._goal = goal
        self._goal_changed = goal is not None
        self._tracks: Tracks | None = None

    def on_tracks(self, msg: Tracks) -> Counter:
        """Take the newest tracks; returns the problems of its tracks by reason (``track_problems``)."""
        with self._lock:
            self._tracks = msg
        return track_problems(msg)

    def on_pose(self, msg: RobotPose) -> None:
        with self._lock:
            self._pose = (msg.x, msg.y, msg.theta)

    def on_goal(self, msg: Goal) -> None:
        with self._lock:
            self._goal, self._goal_changed = (msg.x, msg.y), True

    def tick(self, now: float) -> Replanned | None:
        """Plan again if due at time ``now`` (s, host clock); None when the current plan still holds."""
        with self._lock:
            goal, pose, tracks, changed = self._goal, self._pose, self._tracks, self._goal_changed
            self._goal_changed = False
        if goal is None:
            return None
        crowd = people(tracks)
        if changed:
            reason = "goal changed"
        else:
            replan, reason = self.policy.should_replan(pose, crowd, now)
            if not replan:
                return None
        stamp = tracks.stamp if tracks else now
        t0 = time.perf_counter()
        error = None
        try:
            result = self.planner.plan(pose, goal, crowd, stamp=stamp)
            self.policy.accept(result, now)
            plan = Plan(now, stamp, result.status, result.waypoints, result.cost if result.ok else 0.0,
                        result.reason or reason, np.array([goal]))
        except InputError as exc:
            error = exc
            plan = Plan(now, stamp, "invalid_request", np.zeros((0, 2)), 0.0, str(exc), np.array([goal]))
            with self._lock:
                if self._goal == goal:
                    self._goal = None
        seconds = time.perf_counter() - t0
        with self._lock:
            self.plan = plan
        return Replanned(plan, error, seconds)
