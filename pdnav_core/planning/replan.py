"""When to replan: a person enters the current path's cost band, the tracks change, or the robot deviates."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pdnav_core.planning.planner import MAX_COORD_M, PlanResult, split_valid_people
from pdnav_core.planning.social import Person


@dataclass(frozen=True)
class ReplanParams:
    """Thresholds of :class:`ReplanPolicy`, with their defaults."""

    band_m: float = 1.0  #: a person (now or predicted over ``horizon_s``) this close to the remaining path...
    horizon_s: float = 6.0  #: ...within this horizon, who was not that close at plan time, triggers a replan
    track_shift_m: float = 0.5  #: a person this far from where the plan-time track predicted them
    velocity_change: float = 0.3  #: a person whose velocity changed by this much [m/s]
    deviation_m: float = 0.5  #: the robot this far from the path
    max_age_s: float = 5.0  #: replan at least this often [s]
    retry_s: float = 0.5  #: retry a failed plan after this long [s]


def segment_distances(points: np.ndarray, path: np.ndarray) -> np.ndarray:
    """Distance (k, n-1) from each of ``points`` (k, 2) to each segment of the polyline ``path`` (n >= 2, 2)."""
    a, b = path[:-1], path[1:]
    ab = b - a
    denom = np.maximum((ab**2).sum(axis=1), 1e-12)
    t = np.clip(((points[:, None, :] - a[None]) * ab[None]).sum(axis=2) / denom[None], 0.0, 1.0)
    nearest = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(points[:, None, :] - nearest, axis=2)


class ReplanPolicy:
    """Decides, at every control tick, whether the current plan is still good. Call :meth:`accept` with each new
    plan and :meth:`should_replan` with the robot pose, the current tracks and the time (seconds)."""

    def __init__(self, params: ReplanParams | None = None) -> None:
        self.params = params or ReplanParams()
        self.plan: PlanResult | None = None
        self.plan_time = -math.inf
        self._near_at_plan: list[bool] = []

    def accept(self, plan: PlanResult, now: float) -> None:
        """Remember ``plan`` (made from ``plan.people`` at time ``now``) as the one being followed."""
        self.plan, self.plan_time = plan, now
        self._near_at_plan = [self._near_path(p, plan.waypoints, 0) for p in plan.people] if plan.ok else []

    def _near_path(self, person: Person, path: np.ndarray, start_index: int) -> bool:
        steps = np.linspace(0.0, self.params.horizon_s, 7)
        pts = np.stack([person.x + person.vx * steps, person.y + person.vy * steps], axis=1)
        return bool(segment_distances(pts, path[start_index:]).min() < self.params.band_m)

    def _match(self, person: Person, elapsed: float) -> int:
        """Index of the plan-time person this one is (same id, else the nearest predicted position)."""
        old = self.plan.people if self.plan else ()
        if person.id is not None:
            for k, o in enumerate(old):
                if o.id == person.id:
                    return k
        d = [math.hypot(*np.subtract(o.at(elapsed), (person.x, person.y))) for o in old]
        return int(np.argmin(d))

    def should_replan(self, pose: tuple[float, ...], people: list[Person], now: float) -> tuple[bool, str]:
        """``(True, reason)`` when a new plan is needed for the robot at ``pose`` (x, y[, theta])."""
        p = self.params
        plan = self.plan
        age = now - self.plan_time
        if plan is None:
            return True, "no plan yet"
        if not plan.ok:
            return (age >= p.retry_s), f"retry after {plan.status}"
        if age >= p.max_age_s:
            return True, "plan too old"
        robot = np.array([[float(pose[0]), float(pose[1])]])
        if not np.all(np.abs(robot) <= MAX_COORD_M):  # the planner will answer invalid_request
            return True, "robot pose far off the map"
        to_robot = segment_distances(robot, plan.waypoints)[0]
        if to_robot.min() > p.deviation_m:
            return True, "robot deviated from the path"
        valid, _ = split_valid_people(people)
        if len(valid) != len(plan.people):
            return True, f"number of tracks changed ({len(plan.people)} -> {len(valid)})"
        nearest_seg = int(np.argmin(to_robot))  # the remaining path starts at the segment nearest the robot
        for person in valid:
            k = self._match(person, age)
            old = plan.people[k]
            ox, oy = old.at(age)
            if math.hypot(person.x - ox, person.y - oy) > p.track_shift_m:
                return True, f"person {person.id} moved off their predicted track"
            if math.hypot(person.vx - old.vx, person.vy - old.vy) > p.velocity_change:
                return True, f"person {person.id} changed velocity"
            if not self._near_at_plan[k] and self._near_path(person, plan.waypoints, nearest_seg):
                return True, f"person {person.id} entered the path's cost band"
        return False, ""
