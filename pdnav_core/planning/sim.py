"""Closed-loop simulator: a unicycle robot follows the human-aware plan (pure pursuit) among walking people.

People walk with piecewise-constant velocities and ignore the robot; the planner sees their true positions and
velocities (perfect tracks) at every control tick and the :class:`ReplanPolicy` decides when to replan.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pdnav_core.planning.grid import OccupancyGrid
from pdnav_core.planning.planner import HumanAwarePlanner, PlannerParams, PlanResult
from pdnav_core.planning.replan import ReplanParams, ReplanPolicy, segment_distances
from pdnav_core.planning.social import Person


@dataclass(frozen=True)
class SimPerson:
    """A simulated walker: starts at (x, y); ``moves`` are (t_start, vx, vy), each velocity held until the next."""

    x: float
    y: float
    moves: tuple[tuple[float, float, float], ...] = ()
    id: int | None = None

    def state(self, t: float) -> Person:
        """The person at time ``t`` (position and current velocity)."""
        x, y, vx, vy = self.x, self.y, 0.0, 0.0
        times = [m[0] for m in self.moves] + [math.inf]
        for (t0, mvx, mvy), t1 in zip(self.moves, times[1:]):
            if t < t0:
                break
            dt = min(t, t1) - t0
            x, y, vx, vy = x + mvx * dt, y + mvy * dt, mvx, mvy
        return Person(x, y, vx, vy, self.id)


@dataclass(frozen=True)
class Scenario:
    """A map, the robot's start pose (x, y, theta) and goal, the people, and the time limit."""

    name: str
    description: str
    grid: OccupancyGrid
    start: tuple[float, float, float]
    goal: tuple[float, float]
    people: tuple[SimPerson, ...]
    max_time_s: float = 60.0


@dataclass(frozen=True)
class RobotParams:
    """Unicycle robot and pure-pursuit follower parameters."""

    max_speed: float = 0.8  #: [m/s]
    max_turn_rate: float = 1.5  #: [rad/s]
    lookahead_m: float = 0.6  #: pure-pursuit lookahead distance
    goal_tolerance_m: float = 0.15  #: the goal is reached within this distance
    dt: float = 0.1  #: control and simulation step [s]
    standing_speed: float = 0.1  #: a person slower than this has no heading, so no passing side [m/s]


def pure_pursuit(pose: np.ndarray, path: np.ndarray, p: RobotParams) -> tuple[float, float]:
    """(v, omega) steering the unicycle at ``pose`` (x, y, theta) towards the point ``lookahead_m`` along ``path``
    from the robot's nearest point on it; turns on the spot when that point is behind."""
    seg = segment_distances(pose[None, :2], path)[0]
    k = int(np.argmin(seg))
    a, b = path[k], path[k + 1]
    ab = b - a
    t = float(np.clip(np.dot(pose[:2] - a, ab) / max(np.dot(ab, ab), 1e-12), 0.0, 1.0))
    remaining = p.lookahead_m
    point, target = a + t * ab, path[-1]
    for j in range(k, len(path) - 1):
        end = path[j + 1]
        d = float(np.linalg.norm(end - point))
        if d >= remaining:
            target = point + (end - point) * (remaining / d)
            break
        remaining -= d
        point = end
    dx, dy = target[0] - pose[0], target[1] - pose[1]
    c, s = math.cos(pose[2]), math.sin(pose[2])
    lx, ly = c * dx + s * dy, -s * dx + c * dy
    alpha = math.atan2(ly, lx)
    if abs(alpha) > math.pi / 2:
        return 0.0, math.copysign(p.max_turn_rate, alpha)
    dist = math.hypot(lx, ly)
    goal_dist = float(np.linalg.norm(path[-1] - pose[:2]))
    v = p.max_speed * math.cos(alpha) * min(1.0, goal_dist / p.lookahead_m + 0.2)
    w = v * 2.0 * math.sin(alpha) / max(dist, 1e-6)
    if abs(w) > p.max_turn_rate:
        v *= p.max_turn_rate / abs(w)
        w = math.copysign(p.max_turn_rate, w)
    return v, w


@dataclass
class PassInfo:
    """The robot's closest approach to one person."""

    person_id: int | None
    min_distance_m: float
    time_s: float
    lateral_offset_m: float | None  #: robot's offset to the person's left (+) / right (-), in the person's frame
    on_left: bool | None  #: None when the person was standing (no heading) at the closest approach


@dataclass
class SimResult:
    """Trajectories, plans and metrics of one simulated run."""

    scenario: Scenario
    times: np.ndarray  #: (T,)
    robot: np.ndarray  #: (T, 3) x, y, theta
    people: np.ndarray  #: (P, T, 2)
    plans: list[tuple[float, PlanResult, str]] = field(default_factory=list)  #: (time, plan, reason)
    reached: bool = False
    time_to_goal_s: float | None = None
    path_length_m: float = 0.0
    shortest_length_m: float = 0.0
    passes: list[PassInfo] = field(default_factory=list)
    collisions: int = 0  #: control ticks with the robot's body touching a person's
    planner_params: PlannerParams = field(default_factory=PlannerParams)

    @property
    def length_ratio(self) -> float:
        """Travelled path length over the shortest obstacle-free path (1 = no detour)."""
        return self.path_length_m / self.shortest_length_m if self.shortest_length_m > 0 else math.nan

    def metrics(self) -> dict[str, object]:
        """The figures of the run as a JSON-friendly dict."""
        plan_ms = [pl.plan_ms for _, pl, _ in self.plans]
        return {
            "scenario": self.scenario.name,
            "reached_goal": self.reached,
            "time_to_goal_s": None if self.time_to_goal_s is None else round(self.time_to_goal_s, 2),
            "path_length_m": round(self.path_length_m, 3),
            "shortest_length_m": round(self.shortest_length_m, 3),
            "length_ratio": round(self.length_ratio, 3),
            "collisions": self.collisions,
            "plans": len(self.plans),
            "replan_reasons": sorted({r for _, _, r in self.plans}),
            "plan_ms_median": round(float(np.median(plan_ms)), 2) if plan_ms else None,
            "passes": [
                {
                    "person": p.person_id,
                    "min_distance_m": round(p.min_distance_m, 3),
                    "at_s": round(p.time_s, 2),
                    "lateral_offset_m": None if p.lateral_offset_m is None else round(p.lateral_offset_m, 3),
                    "on_left": p.on_left,
                }
                for p in self.passes
            ],
        }


def _passes(
    times: np.ndarray, robot: np.ndarray, people: np.ndarray, scenario: Scenario, p: RobotParams
) -> list[PassInfo]:
    """Each person's closest approach, with the robot's side in the person's frame when they were walking."""
    out = []
    for k, sp in enumerate(scenario.people):
        d = np.linalg.norm(people[k] - robot[:, :2], axis=1)
        i = int(np.argmin(d))
        state = sp.state(float(times[i]))
        lateral, left = None, None
        if state.speed >= p.standing_speed:
            hx, hy = state.vx / state.speed, state.vy / state.speed
            rx, ry = robot[i, 0] - people[k, i, 0], robot[i, 1] - people[k, i, 1]
            lateral = float(-hy * rx + hx * ry)
            left = lateral > 0
        out.append(PassInfo(sp.id, float(d[i]), float(times[i]), lateral, left))
    return out


def simulate(
    scenario: Scenario,
    planner_params: PlannerParams | None = None,
    robot_params: RobotParams | None = None,
    replan_params: ReplanParams | None = None,
) -> SimResult:
    """Run ``scenario`` until the robot reaches the goal or the time limit; returns trajectories and metrics."""
    pp = planner_params or PlannerParams()
    rp = robot_params or RobotParams()
    planner = HumanAwarePlanner(scenario.grid, pp)
    policy = ReplanPolicy(replan_params)
    pose = np.array(scenario.start, dtype=float)
    goal = np.array(scenario.goal, dtype=float)
    body = pp.robot_radius + pp.social.body_radius
    times, robot, people_xy, plans = [], [], [], []
    reached, t, collisions = False, 0.0, 0
    n_steps = int(math.ceil(scenario.max_time_s / rp.dt))
    for step in range(n_steps + 1):
        t = step * rp.dt
        people = [sp.state(t) for sp in scenario.people]
        times.append(t)
        robot.append(pose.copy())
        people_xy.append([(q.x, q.y) for q in people])
        collisions += sum(math.hypot(q.x - pose[0], q.y - pose[1]) < body for q in people)
        if np.linalg.norm(goal - pose[:2]) <= rp.goal_tolerance_m:
            reached = True
            break
        replan, reason = policy.should_replan(pose, people, t)
        if replan:
            plan = planner.plan(tuple(pose), tuple(goal), people, stamp=t)
            policy.accept(plan, t)
            plans.append((t, plan, reason))
        current = policy.plan
        v, w = pure_pursuit(pose, current.waypoints, rp) if current is not None and current.ok else (0.0, 0.0)
        pose = pose + np.array([v * math.cos(pose[2]) * rp.dt, v * math.sin(pose[2]) * rp.dt, w * rp.dt])
        pose[2] = math.atan2(math.sin(pose[2]), math.cos(pose[2]))
    times_a, robot_a = np.array(times), np.array(robot)
    people_a = np.array(people_xy, dtype=float).reshape(len(times), len(scenario.people), 2).transpose(1, 0, 2)
    shortest = HumanAwarePlanner(scenario.grid, PlannerParams(robot_radius=pp.robot_radius, wall_cost=0.0,
                                                              smooth_iterations=0))
    result = SimResult(scenario, times_a, robot_a, people_a, plans, planner_params=pp)
    result.reached = reached
    result.time_to_goal_s = t if reached else None
    result.path_length_m = float(np.linalg.norm(np.diff(robot_a[:, :2], axis=0), axis=1).sum())
    result.shortest_length_m = shortest.plan(scenario.start, scenario.goal).length
    result.passes = _passes(times_a, robot_a, people_a, scenario, rp)
    result.collisions = int(collisions)
    return result


def _social_snapshot(result: SimResult) -> tuple[float, np.ndarray] | None:
    """(time, social cost grid) the planner saw at the last plan before the first closest approach."""
    moments = [pas.time_s for pas in result.passes]
    plans = [(t, pl) for t, pl, _ in result.plans if pl.people and (not moments or t <= min(moments))]
    if not plans:
        return None
    t, plan = plans[-1]
    i = int(np.argmin(np.abs(result.times - t)))
    planner = HumanAwarePlanner(result.scenario.grid, result.planner_params)
    cost, _ = planner.cost_layers(list(plan.people), (float(result.robot[i, 0]), float(result.robot[i, 1])),
                                  result.scenario.goal)
    return t, cost - planner.static_cost


def plot(result: SimResult, out: str | Path) -> Path:
    """Write a top-down PNG of the map, the people's and the robot's trajectories, the first/last plans and
    the social cost the planner saw just before the first encounter."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grid = result.scenario.grid
    (ox, oy), (w, h) = grid.origin, grid.size_m
    extent = (ox, ox + w, oy, oy + h)
    fig, ax = plt.subplots(figsize=(10, 10 * h / w + 1.2), dpi=110)
    ax.imshow(grid.obstacle, origin="lower", extent=extent, cmap="Greys", vmin=0, vmax=1.5)
    snapshot = _social_snapshot(result)
    if snapshot is not None:
        t_snap, social = snapshot
        shown = np.ma.masked_where((social < result.planner_params.social.cutoff) | grid.obstacle, social)
        image = ax.imshow(shown, origin="lower", extent=extent, cmap="YlOrRd", alpha=0.55)
        fig.colorbar(image, ax=ax, shrink=0.6, label=f"social cost at t={t_snap:.1f} s [m/m]")
    ok_plans = [pl for _, pl, _ in result.plans if pl.ok]
    if ok_plans:
        ax.plot(*ok_plans[0].waypoints.T, ":", color="tab:orange", lw=1.5, label="first plan")
        ax.plot(*ok_plans[-1].waypoints.T, "--", color="tab:purple", lw=1.2, label="last plan")
    ax.plot(result.robot[:, 0], result.robot[:, 1], "-", color="tab:red", lw=2, label="robot")
    for t_idx in range(0, len(result.times), max(len(result.times) // 8, 1)):
        ax.add_patch(plt.Circle(tuple(result.robot[t_idx, :2]), 0.25, color="tab:blue", alpha=0.35))
    for k, traj in enumerate(result.people):
        ax.plot(traj[:, 0], traj[:, 1], "-", color="tab:green", lw=1.5, label="people" if k == 0 else None)
        ax.plot(*traj[0], "o", color="tab:green")
        ax.plot(*traj[-1], "s", color="darkgreen")
        pas = result.passes[k]
        side = "" if pas.on_left is None else (" left" if pas.on_left else " RIGHT")
        ax.annotate(f"{pas.min_distance_m:.2f} m{side}", tuple(traj[-1]), textcoords="offset points", xytext=(4, 4))
    ax.plot(*result.scenario.start[:2], "b^", ms=9, label="start")
    ax.plot(*result.scenario.goal, "r*", ms=12, label="goal")
    m = result.metrics()
    ax.set_title(f"{m['scenario']}: reached={m['reached_goal']} t={m['time_to_goal_s']} s "
                 f"length ratio={m['length_ratio']} plans={m['plans']}")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_xlim(ox, ox + w)
    ax.set_ylim(oy, oy + h)
    ax.set_aspect("equal")
    ax.legend(loc="upper right", fontsize=8)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, bbox_inches="tight")
    plt.close(fig)
    return out
