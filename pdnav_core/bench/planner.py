"""Replanning benchmark: a 20 m x 20 m office-like map at 5 cm (400 x 400 cells) with walking people."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from pdnav_core.planning.grid import OccupancyGrid
from pdnav_core.planning.planner import HumanAwarePlanner, PlannerParams
from pdnav_core.planning.social import Person


def office_map(size_m: float = 20.0, resolution: float = 0.05, seed: int = 0) -> OccupancyGrid:
    """Border walls, two partition walls with doors and a few random boxes (deterministic for ``seed``)."""
    n = round(size_m / resolution)
    occ = np.zeros((n, n), dtype=bool)
    occ[:2, :] = occ[-2:, :] = occ[:, :2] = occ[:, -2:] = True
    for frac, door in ((1 / 3, 0.25), (2 / 3, 0.75)):
        c = round(n * frac)
        occ[:, c : c + 4] = True
        d = round(n * door)
        occ[d - 24 : d + 24, c : c + 4] = False  # 2.4 m door
    rng = np.random.default_rng(seed)
    for _ in range(12):
        y, x = rng.integers(20, n - 40, size=2)
        h, w = rng.integers(10, 30, size=2)
        occ[y : y + h, x : x + w] = True
    return OccupancyGrid.from_array(occ, resolution)


@dataclass
class BenchResult:
    """Plan times in milliseconds and the status of every replan."""

    times_ms: np.ndarray  #: wall time of each replan (same goal as the episode's first plan)
    cpu_ms: np.ndarray  #: process CPU time of each replan (less sensitive to other jobs on a shared machine)
    costmap_ms: np.ndarray  #: the cost-grid part of each replan
    first_plan_ms: np.ndarray  #: each episode's first plan (new goal, includes the cost-to-go Dijkstra)
    baseline_ms: np.ndarray  #: the same replans without people, timed right after each (same machine load)
    statuses: dict[str, int]
    expanded_median: float

    def summary(self) -> dict[str, object]:
        """The figures as a JSON-friendly dict."""
        return {
            "bench": "planner",
            "replans": int(len(self.times_ms)),
            "median_ms": round(float(np.median(self.times_ms)), 2),
            "p95_ms": round(float(np.percentile(self.times_ms, 95)), 2),
            "max_ms": round(float(self.times_ms.max()), 2),
            "cpu_median_ms": round(float(np.median(self.cpu_ms)), 2),
            "cpu_p95_ms": round(float(np.percentile(self.cpu_ms, 95)), 2),
            "costmap_median_ms": round(float(np.median(self.costmap_ms)), 2),
            "first_plan_median_ms": round(float(np.median(self.first_plan_ms)), 2),
            "no_people_median_ms": round(float(np.median(self.baseline_ms)), 2),
            "ratio_to_no_people": round(float(np.median(self.times_ms) / np.median(self.baseline_ms)), 2),
            "expanded_median": self.expanded_median,
            "statuses": self.statuses,
        }


def _free_point(planner: HumanAwarePlanner, rng: np.random.Generator, margin: float = 0.5) -> tuple[float, float]:
    w, h = planner.grid.size_m
    while True:
        x, y = rng.uniform(margin, w - margin), rng.uniform(margin, h - margin)
        if not planner.static_lethal[planner.grid.world_to_cell(x, y)]:
            return float(x), float(y)


def bench_planner(
    n_episodes: int = 20,
    replans_per_episode: int = 10,
    n_people: int = 10,
    seed: int = 1,
    params: PlannerParams | None = None,
) -> BenchResult:
    """Time replanning as a robot would do it: per episode a random start/goal pair at least 10 m apart and
    ``n_people`` people walking at 0-1.5 m/s; then ``replans_per_episode`` replans, each after the people walked
    0.5 s and the robot drove 0.4 m along its plan. The first plan of an episode (a new goal: it also computes the
    goal's static cost-to-go) is timed separately, and each replan is repeated without people as a baseline
    under the same machine load. One warm-up plan first triggers numba's compilation."""
    planner = HumanAwarePlanner(office_map(), params)
    rng = np.random.default_rng(seed)
    planner.plan((1.0, 1.0), (19.0, 19.0))  # warm-up (numba compile or cache load)
    replan_ms, cpu_ms, costmap_ms, first_ms, baseline_ms, statuses, expanded = [], [], [], [], [], {}, []
    for _ in range(n_episodes):
        start = _free_point(planner, rng)
        goal = _free_point(planner, rng)
        while np.hypot(goal[0] - start[0], goal[1] - start[1]) < 10.0:
            goal = _free_point(planner, rng)
        people = []
        for k in range(n_people):
            x, y = _free_point(planner, rng)
            speed, heading = rng.uniform(0.0, 1.5), rng.uniform(-np.pi, np.pi)
            people.append(Person(x, y, speed * np.cos(heading), speed * np.sin(heading), id=k))
        pose = np.array(start)
        for r in range(replans_per_episode + 1):
            cpu0 = time.process_time()
            result = planner.plan((*pose, 0.0), goal, people)
            cpu = (time.process_time() - cpu0) * 1e3
            if r == 0:
                first_ms.append(result.plan_ms)
            else:
                replan_ms.append(result.plan_ms)
                cpu_ms.append(cpu)
                baseline_ms.append(planner.plan((*pose, 0.0), goal).plan_ms)
                costmap_ms.append(result.costmap_ms)
                statuses[result.status] = statuses.get(result.status, 0) + 1
                expanded.append(result.expanded)
            if result.ok and result.length > 0.4:
                pose = _point_along(result.waypoints, 0.4)
            people = [Person(p.x + 0.5 * p.vx, p.y + 0.5 * p.vy, p.vx, p.vy, p.id) for p in people]
    return BenchResult(np.array(replan_ms), np.array(cpu_ms), np.array(costmap_ms), np.array(first_ms),
                       np.array(baseline_ms), statuses,
                       float(np.median(expanded)))


def _point_along(path: np.ndarray, distance: float) -> np.ndarray:
    """The point ``distance`` metres along the polyline ``path``."""
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    k = int(np.searchsorted(np.cumsum(seg), distance))
    k = min(k, len(seg) - 1)
    before = float(np.cumsum(seg)[k] - seg[k])
    return path[k] + (path[k + 1] - path[k]) * ((distance - before) / max(seg[k], 1e-12))
