"""The human-aware planner: static map + people -> cost grid -> A* -> simplified, smoothed waypoints."""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from typing import Iterable, Literal

import cv2
import numpy as np

from pdnav_core.errors import ConfigError, InputError
from pdnav_core.planning.astar import astar, cost_to_go, segment_cost, shortcut, workspace
from pdnav_core.planning.grid import OccupancyGrid
from pdnav_core.planning.social import Person, SocialParams, add_person_cost, head_on_weight, mark_disk

log = logging.getLogger(__name__)

Status = Literal["ok", "no_path", "goal_blocked"]
MAX_COORD_M = 1e7
"""Tracks farther from the map origin than this [m] are rejected (any map, UTM coordinates included, is nearer)."""
MAX_SPEED_MPS = 50.0
"""A track faster than this [m/s] is no walking person: the planner keeps it where it is, as standing."""


@dataclass(frozen=True)
class PlannerParams:
    """Planner parameters with their defaults."""

    robot_radius: float = 0.25  #: static obstacles are inflated by this and it widens each person's lethal core [m]
    wall_cost: float = 1.0  #: extra per-metre cost right at the inflated wall, keeps paths off walls
    wall_decay: float = 0.3  #: distance over which the wall cost falls by e [m]
    shortcut_tolerance: float = 0.02  #: a shortcut may cost this fraction more than the A* sub-path it replaces
    smooth_iterations: int = 2  #: Chaikin corner-cutting passes for a differential-drive robot (0 = off)
    social_downsample: int = 2  #: social costs are evaluated on cells this many times coarser (smooth, >= 0.33 m sigma)
    social: SocialParams = field(default_factory=SocialParams)  #: human-aware cost parameters


@dataclass
class PlanResult:
    """A plan: ``waypoints`` (n, 2) in world metres from start to goal, its ``cost`` (metres plus social cost),
    ``status`` ``ok`` | ``no_path`` | ``goal_blocked`` with a ``reason`` when not ok."""

    status: Status
    waypoints: np.ndarray
    cost: float
    reason: str = ""
    stamp: float | None = None  #: the ``stamp`` given to :meth:`HumanAwarePlanner.plan` (time of the tracks)
    people: tuple[Person, ...] = ()  #: the (valid) people it was planned around
    rejected_people: int = 0  #: tracks dropped for NaN/inf position or velocity
    expanded: int = 0  #: A* cells expanded
    plan_ms: float = 0.0  #: wall time of the plan call
    costmap_ms: float = 0.0  #: of which building the cost grid (static copy + people)

    @property
    def ok(self) -> bool:
        """Whether a path was found."""
        return self.status == "ok"

    @property
    def length(self) -> float:
        """Path length in metres (0 without a path)."""
        if len(self.waypoints) < 2:
            return 0.0
        return float(np.linalg.norm(np.diff(self.waypoints, axis=0), axis=1).sum())


def _check_point(grid: OccupancyGrid, blocked: np.ndarray, name: str, x: float, y: float) -> tuple[int, int]:
    if not (math.isfinite(x) and math.isfinite(y)):
        raise InputError(f"{name} position must be finite, got ({x}, {y})")
    if not grid.contains(x, y):
        w, h = grid.size_m
        ox, oy = grid.origin
        raise InputError(f"{name} ({x:.6g}, {y:.6g}) is outside the map [{ox}, {ox + w}] x [{oy}, {oy + h}] m")
    cell = grid.world_to_cell(x, y)
    if blocked[cell]:
        raise InputError(f"{name} ({x:.6g}, {y:.6g}) is inside an obstacle (or within the robot radius of one)")
    return cell


def usable_person(person: object) -> tuple[Person | None, str]:
    """``person`` as the planner uses it, and why it was changed: ``(None, reason)`` for a track that is not a
    finite Person or lies farther than MAX_COORD_M from the origin; ``(standing copy, "track_too_fast")`` for one
    faster than MAX_SPEED_MPS (still an obstacle where it is); ``(person, "")`` otherwise."""
    if not isinstance(person, Person) or not person.is_finite():
        return None, "track_not_finite"
    if max(abs(float(person.x)), abs(float(person.y))) > MAX_COORD_M:
        return None, "track_out_of_bounds"
    if person.speed > MAX_SPEED_MPS:
        return Person(person.x, person.y, 0.0, 0.0, person.id), "track_too_fast"
    return person, ""


def split_valid_people(people: Iterable[Person]) -> tuple[list[Person], int]:
    """The people the planner uses (see :func:`usable_person`) and how many were rejected (logged)."""
    people = list(people)
    checked = [usable_person(p) for p in people]
    valid = [p for p, _ in checked if p is not None]
    rejected = len(people) - len(valid)
    if rejected:
        log.warning("rejected %d track(s) with non-finite or absurd position/velocity, or of the wrong type", rejected)
    return valid, rejected


def _chaikin(points: np.ndarray, iterations: int) -> np.ndarray:
    """Chaikin corner cutting, endpoints fixed: each pass replaces a corner by points at 1/4 and 3/4."""
    for _ in range(iterations):
        if len(points) < 3:
            break
        q = 0.75 * points[:-1] + 0.25 * points[1:]
        r = 0.25 * points[:-1] + 0.75 * points[1:]
        mid = np.empty((2 * (len(points) - 1), 2))
        mid[0::2], mid[1::2] = q, r
        points = np.vstack([points[:1], mid[1:-1], points[-1:]])
    return points


class HumanAwarePlanner:
    """A* over the inflated static map plus people's social costs (see :mod:`pdnav_core.planning`).

    It keeps scratch buffers between calls, so use one planner per thread."""

    def __init__(self, grid: OccupancyGrid, params: PlannerParams | None = None) -> None:
        self.grid = grid
        self.params = params or PlannerParams()
        p = self.params
        if not (p.robot_radius >= 0 and p.wall_cost >= 0 and p.wall_decay > 0 and p.shortcut_tolerance >= 0
                and p.smooth_iterations >= 0):
            raise ConfigError(f"planner parameters out of range: {p}")
        p.social.validate()
        dist = grid.obstacle_distance()
        self.static_lethal = grid.inflated(self.params.robot_radius)
        clearance = np.maximum(dist - self.params.robot_radius, 0.0)
        self.static_cost = self.params.wall_cost * np.exp(-clearance / self.params.wall_decay)
        self.static_cost[self.static_lethal] = 0.0
        self._to_go_goal: tuple[int, int] | None = None
        self._to_go = np.zeros((0, 0))
        self._work = workspace(grid.shape)
        k = self.params.social_downsample
        if not (isinstance(k, int) and k >= 1):
            raise ConfigError(f"social_downsample must be an integer >= 1, got {k!r}")
        coarse = np.zeros((-(-grid.shape[0] // k), -(-grid.shape[1] // k)))
        self._layers = (np.empty(grid.shape), np.empty(grid.shape, dtype=bool), coarse,
                        np.empty((coarse.shape[0] * k, coarse.shape[1] * k)))

    def heuristic(self, goal_cell: tuple[int, int]) -> np.ndarray:
        """The static map's cost-to-go to ``goal_cell``, computed once per goal and reused by every replan."""
        if goal_cell != self._to_go_goal:
            self._to_go = cost_to_go(self.static_cost, self.static_lethal, goal_cell, self.grid.resolution)
            self._to_go_goal = goal_cell
        return self._to_go

    def cost_layers(
        self, people: list[Person], start_xy: tuple[float, float] | None = None,
        goal_xy: tuple[float, float] | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The per-cell extra cost and lethal mask for these (valid) people, in buffers reused by the next call.

        The smooth social costs are evaluated every ``social_downsample`` cells and interpolated bilinearly;
        lethal cores are exact. A person whose lethal core would contain the start keeps only their soft costs,
        so a robot that is already close can still move away; so does a walking person beyond the robot's reach
        within ``lethal_horizon_s`` (a person crossing a door 4 m ahead does not close it for the whole plan).
        With ``goal_xy`` too, people walking against the robot's way (start -> goal) get the stronger head-on
        passing cost (``SocialParams.passing_amplitude_head_on``), and while anyone walks against its way, those
        walking its way get the passing cost on their left (``SocialParams.overtake_on_right``)."""
        res, origin = self.grid.resolution, self.grid.origin
        cost, lethal, coarse, fine = self._layers
        np.copyto(lethal, self.static_lethal)
        if not people:
            np.copyto(cost, self.static_cost)
            return cost, lethal
        sp = self.params.social
        core = sp.body_radius + self.params.robot_radius
        reach = sp.robot_speed * sp.lethal_horizon_s + core if sp.lethal_horizon_s > 0 else math.inf
        coarse.fill(0.0)
        directed = start_xy is not None and goal_xy is not None
        way = np.subtract(goal_xy, start_xy) if directed else np.zeros(2)
        way_len = max(float(np.hypot(*way)), 1e-9)
        along = [(q.vx * way[0] + q.vy * way[1]) / way_len for q in people]
        # overtaking on the right only into traffic
        oncoming = sp.overtake_on_right and any(a < -sp.standing_speed for a in along)
        unit = (way[0] / way_len, way[1] / way_len)
        for person, a in zip(people, along):
            same_way = oncoming and a > sp.standing_speed
            head_on = head_on_weight(person, unit, sp) if directed else 0.0
            add_person_cost(coarse, origin, res * self.params.social_downsample, person, sp, start_xy, same_way,
                            head_on)
            if start_xy is not None:
                d = math.hypot(person.x - start_xy[0], person.y - start_xy[1])
                if d <= core or (d > reach and person.speed >= sp.standing_speed):
                    continue
            mark_disk(lethal, origin, res, person.x, person.y, core)
        # cv2 maps fine pixel j to coarse (j + 0.5) / k - 0.5, so cell centres line up
        cv2.resize(coarse, (fine.shape[1], fine.shape[0]), dst=fine, interpolation=cv2.INTER_LINEAR)
        rows, cols = self.grid.shape
        np.maximum(self.static_cost, fine[:rows, :cols], out=cost)
        return cost, lethal

    def plan(
        self,
        start: tuple[float, float, float] | tuple[float, float],
        goal: tuple[float, float],
        people: Iterable[Person] = (),
        stamp: float | None = None,
    ) -> PlanResult:
        """Plan from ``start`` (x, y[, theta]) to ``goal`` (x, y) around ``people``.

        Raises :class:`InputError` for a start/goal that is not finite, off the map or in a static obstacle (for
        the goal: also within the robot radius of one; a start there may back out).
        Tracks with NaN/inf values are rejected and counted in ``rejected_people``.
        """
        t0 = time.perf_counter()
        sx, sy = float(start[0]), float(start[1])
        gx, gy = float(goal[0]), float(goal[1])
        s_cell = _check_point(self.grid, self.grid.obstacle, "start", sx, sy)
        g_cell = _check_point(self.grid, self.static_lethal, "goal", gx, gy)
        valid, rejected = split_valid_people(people)
        cost, lethal = self.cost_layers(valid, (sx, sy), (gx, gy))
        costmap_ms = (time.perf_counter() - t0) * 1e3
        empty = np.zeros((0, 2))

        def result(
            status: Status, waypoints: np.ndarray, total: float, reason: str = "", expanded: int = 0
        ) -> PlanResult:
            return PlanResult(status, waypoints, total, reason, stamp, tuple(valid), rejected, expanded,
                              (time.perf_counter() - t0) * 1e3, costmap_ms)

        if lethal[g_cell]:
            return result("goal_blocked", empty, math.inf, f"goal ({gx:.2f}, {gy:.2f}) is inside a person's body core")
        if self.static_lethal[s_cell]:  # within the robot radius of a wall: let it back out
            self._clear_disk(lethal, sx, sy, self.params.robot_radius)
        lethal[s_cell] = False
        res = self.grid.resolution
        to_go = self.heuristic(g_cell)
        walled_off = not math.isfinite(to_go[s_cell]) and not self.static_lethal[s_cell]
        if walled_off:
            return result("no_path", empty, math.inf, "goal unreachable: the static map walls it off from the start")
        cells, total, expanded = astar(cost, lethal, s_cell, g_cell, res, to_go, *self._work)
        if len(cells) == 0:
            return result("no_path", empty, math.inf,
                          f"goal unreachable: people (or the walls near the start) block every way to it "
                          f"({expanded} cells searched)", expanded)
        keep = shortcut(cost, lethal, cells, res, self.params.shortcut_tolerance)
        xs, ys = self.grid.cell_to_world(cells[keep, 0], cells[keep, 1])
        points = np.stack([xs, ys], axis=1)
        if len(points) == 1:  # start and goal in the same cell
            points = np.vstack([points, points])
        points[0], points[-1] = (sx, sy), (gx, gy)
        smooth = _chaikin(points, self.params.smooth_iterations)
        if self._polyline_clear(smooth, cost, lethal):
            points = smooth
        return result("ok", points, float(total), "", expanded)

    def _clear_disk(self, lethal: np.ndarray, x: float, y: float, radius: float) -> None:
        """Unblock the inflated (not the truly occupied) cells within ``radius`` of (x, y)."""
        disk = np.zeros_like(lethal)
        mark_disk(disk, self.grid.origin, self.grid.resolution, x, y, radius)
        lethal &= ~disk | self.grid.obstacle

    def _polyline_clear(self, points: np.ndarray, cost: np.ndarray, lethal: np.ndarray) -> bool:
        """Whether no segment of the world polyline crosses a lethal cell."""
        res, (ox, oy) = self.grid.resolution, self.grid.origin
        cells = np.stack([(points[:, 1] - oy) / res - 0.5, (points[:, 0] - ox) / res - 0.5], axis=1)
        cells = np.clip(cells, 0, np.array(self.grid.shape) - 1)
        return all(
            math.isfinite(segment_cost(cost, lethal, cells[k], cells[k + 1], res)) for k in range(len(cells) - 1)
        )
