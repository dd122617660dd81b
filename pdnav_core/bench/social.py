"""Social-navigation benchmark: the planner drives a robot through crowds of reactive pedestrians.

Pedestrians follow the Extended Social Force model of ``pysocialforce`` (Helbing & Molnar 1995, Moussaid et al.
2010): each pedestrian ``a`` relaxes towards its desired velocity and is pushed by others and by walls,

    dv_a/dt = (v0_a e_a - v_a) / tau + sum_b f_ab + sum_W f_aW,

where the robot is one more agent ``b`` (its row of the state is overwritten with the robot's true pose and
velocity every step), so pedestrians react to it; a share of *non-yielding* pedestrians gets the forces of a
scene without the robot. Pedestrians walk through a list of waypoints (the next one once within 0.8 m) and leave
the scene at the last one (they would otherwise stand there, e.g. on the robot's goal at a corridor's end).

Bodies: pysocialforce's pedestrians are points (its social force acts on centre distances and nothing keeps
bodies apart; only its wall force subtracts an agent radius), so walkers passing head-on overlapped and a
yielding walker stepped round a standing robot closer than contact (the figures are in the README, *Human-aware
planning*). Each agent therefore has a disc, :data:`PERSON_RADIUS` for pedestrians and the planner's
``robot_radius`` for the robot (the radii the collision metric uses), and every pedestrian also feels the body
repulsion of the social-force model of Helbing, Farkas & Vicsek (2000, "Simulating dynamical features of escape
panic", Nature 407),

    f_ab = A exp((R_a + R_b - d_ab) / B) n_ab,  A = 2000 N / 80 kg,  B = 0.08 m,

from every other pedestrian and, if it yields, from the robot (the robot's motion is its controller's; the
non-yielding still ignore it). Its parameters are the paper's, not fitted here. That paper's contact terms
(body compression k = 1.2e5 kg/s^2 and sliding friction, acting only once bodies overlap) are left out: their
stiffness needs a step under 0.05 s against the bench's 0.1 s, and a contact is already counted when it happens.
CrowdNav's ORCA humans and robot likewise avoid each other's discs (radius 0.3 m).

The robot is a unicycle following pdnav's plan by pure pursuit (:func:`pdnav_core.planning.sim.pure_pursuit`,
speed and turn-rate limits in :class:`~pdnav_core.planning.sim.RobotParams`) and replans as the planner service
does (:class:`~pdnav_core.planning.replan.ReplanPolicy`). The planner sees people through
:class:`TrackerNoise` (or perfectly). Three planners run on the same episodes (same scene, crowd and noise seed):
``pdnav`` (social costs, tracker-like perception), ``pdnav_perfect`` (social costs, true states) and
``no_social`` (A* with people as inflated obstacles only: no personal-space or passing cost, tracker-like
perception). Each episode is also run without people for the time and path-length references.

Distances between robot and people are *clearances*: centre distance minus the robot's and the person's radius
(negative = collision).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from pdnav_core.errors import ConfigError
from pdnav_core.planning.grid import OccupancyGrid
from pdnav_core.planning.planner import HumanAwarePlanner, PlannerParams
from pdnav_core.planning.replan import ReplanPolicy
from pdnav_core.planning.safety import SafetyLayer
from pdnav_core.planning.sim import RobotParams, pure_pursuit
from pdnav_core.planning.social import Person, SocialParams

SCENES = ("hall", "corridor", "doorway", "plaza")
PLANNERS = ("pdnav", "pdnav_perfect", "no_social")
RESOLUTION = 0.1  #: map cell size of the benchmark's scenes [m]
PERSON_RADIUS = 0.3  #: pedestrian body radius (the planner's ``SocialParams.body_radius``) [m]
WAYPOINT_REACHED_M = 0.8  #: a pedestrian switches to its next waypoint within this distance
EXIT_M = 1.0
"""A walker this close to its last waypoint leaves the scene (parked far away, no longer tracked). Waypoints at
the border are 0.3 m from the wall, whose repulsion stops walkers 0.6-1.2 m short of them (measured in corridor
scenes): with 0.6 m two thirds of the corridor's walkers stayed, standing on the robot's goal."""
DOOR_X_M = 7.0
"""The doorway scene's wall (0.2 m thick) stands at this x, across the 14 m x 10 m room."""
DOOR_WAYPOINT_M = 1.2
"""A doorway walker heads for a point this far in front of the door, then one this far behind it (both in its
lane, on its right of the door's middle, as walkers in counterflow keep to one side), then on to its destination.
With the door itself as the one waypoint, a walker switched to its destination up to :data:`WAYPOINT_REACHED_M`
before the door, walked into the wall beside it and stood there, pinned by the wall's repulsion; and two walkers
in the same lane could stand nose to nose in the door."""
SPAWN_CLEAR_M = 1.5  #: pedestrians start at least this far (centres) from the robot's start [m]
STANDING_MPS = 0.05  #: a robot slower than this at a first contact was standing: the person walked into it
PARKED = 1e4  #: coordinate where pedestrians who left the scene are parked [m]


@dataclass(frozen=True)
class TrackerNoise:
    """What the planner sees of a true pedestrian state: delayed, noisy and sometimes missing.

    Position and velocity errors are first-order Gauss-Markov (tracker errors are correlated in time):

        e_k = a e_{k-1} + sqrt(1 - a^2) sigma w_k,  a = exp(-dt / tau),  w_k ~ N(0, I),

    so each has standard deviation ``sigma`` and correlation time ``tau``. Each track is visible or dropped, a
    two-state Markov chain: visible -> dropped with rate ``dropout_rate`` per second, dropped for a mean of
    ``dropout_mean_s``. A visible track reports the state ``latency_s`` old (no extrapolation).
    """

    pos_sigma: float = 0.10  #: [m]
    vel_sigma: float = 0.15  #: [m/s]
    tau_s: float = 1.0  #: correlation time of the errors [s]
    dropout_rate: float = 0.1  #: track losses per second per person
    dropout_mean_s: float = 0.5  #: mean duration of a loss [s]
    latency_s: float = 0.2  #: age of the state the planner gets [s]
    perfect: bool = False  #: True: the true current states, nothing dropped

    def validate(self) -> None:
        """Raise :class:`ConfigError` for a parameter out of range."""
        if not (self.pos_sigma >= 0 and self.vel_sigma >= 0 and self.tau_s > 0 and self.dropout_rate >= 0
                and self.dropout_mean_s > 0 and self.latency_s >= 0):
            raise ConfigError(f"tracker noise parameters out of range: {self}")


class Perception:
    """Turns the true pedestrian history into the tracks the planner gets (see :class:`TrackerNoise`)."""

    def __init__(self, n: int, noise: TrackerNoise, dt: float, rng: np.random.Generator) -> None:
        noise.validate()
        self.noise, self.dt, self.rng = noise, dt, rng
        self.a = math.exp(-dt / noise.tau_s)
        self.err = rng.normal(size=(n, 4)) * np.array([noise.pos_sigma] * 2 + [noise.vel_sigma] * 2)
        self.visible = np.ones(n, dtype=bool)
        self.delay = int(round(noise.latency_s / dt))

    def observe(self, history: Sequence[np.ndarray]) -> list[Person]:
        """Tracks from ``history`` (one (n, 4) x, y, vx, vy array per tick, the last is now); pedestrians who
        have left the scene (parked at :data:`PARKED`) are not tracked."""
        n = self.noise
        present = history[-1][:, 0] < PARKED / 2
        if n.perfect:
            return [Person(*map(float, s), id=i) for i, s in enumerate(history[-1]) if present[i]]
        sig = np.array([n.pos_sigma] * 2 + [n.vel_sigma] * 2)
        self.err = self.a * self.err + math.sqrt(1 - self.a**2) * sig * self.rng.normal(size=self.err.shape)
        p_drop = 1 - math.exp(-n.dropout_rate * self.dt)
        p_back = 1 - math.exp(-self.dt / n.dropout_mean_s)
        u = self.rng.random(len(self.visible))
        self.visible = np.where(self.visible, u >= p_drop, u < p_back)
        state = history[max(len(history) - 1 - self.delay, 0)] + self.err
        return [Person(*map(float, s), id=i) for i, s in enumerate(state) if self.visible[i] and present[i]]


@dataclass
class Scene:
    """A map (walls as rectangles), robot start pose and goal, and pedestrians.

    ``peds`` rows are (x, y, vx, vy) at t = 0; ``routes[i]`` the waypoints of pedestrian ``i`` (empty =
    standing); ``groups`` lists of pedestrian indices that walk together; ``non_yielding`` pedestrians ignore
    the robot."""

    name: str
    size: tuple[float, float]
    walls: list[tuple[float, float, float, float]]  #: (x0, y0, x1, y1) rectangles
    start: tuple[float, float, float]
    goal: tuple[float, float]
    peds: np.ndarray
    routes: list[list[tuple[float, float]]]
    groups: list[list[int]] = field(default_factory=list)
    non_yielding: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    max_time_s: float = 40.0

    def grid(self) -> OccupancyGrid:
        """The scene's occupancy grid (border walls included)."""
        w, h = self.size
        nx, ny = round(w / RESOLUTION), round(h / RESOLUTION)
        occ = np.zeros((ny, nx), dtype=bool)
        occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
        for x0, y0, x1, y1 in self.walls:
            occ[max(int(y0 / RESOLUTION), 0): int(math.ceil(y1 / RESOLUTION)),
                max(int(x0 / RESOLUTION), 0): int(math.ceil(x1 / RESOLUTION))] = True
        return OccupancyGrid.from_array(occ, RESOLUTION)

    def wall_lines(self) -> list[tuple[float, float, float, float]]:
        """Wall edges as pysocialforce obstacles (startx, endx, starty, endy), the border included."""
        w, h = self.size
        rects = [*self.walls, (0, 0, w, 0), (0, h, w, h), (0, 0, 0, h), (w, 0, w, h)]
        out = []
        for x0, y0, x1, y1 in rects:
            out += [(x0, x1, y0, y0), (x0, x1, y1, y1), (x0, x0, y0, y1), (x1, x1, y0, y1)]
        return list(dict.fromkeys(line for line in out if line[0] != line[1] or line[2] != line[3]))


def _walker(rng: np.random.Generator, start: np.ndarray, route: list[tuple[float, float]],
            speed: tuple[float, float] = (0.9, 1.4)) -> np.ndarray:
    d = np.subtract(route[0], start)
    v = rng.uniform(*speed) * d / max(np.linalg.norm(d), 1e-9)
    return np.array([start[0], start[1], v[0], v[1]])


def _clear_of(start: tuple[float, ...], draw: Callable[[], Any]) -> Any:
    """``draw()`` again until its start point (the value, or its first item) lies ``SPAWN_CLEAR_M`` or more from
    the robot's ``start``: a pedestrian placed on the robot would be a collision at t = 0 that no planner causes."""
    while True:
        out = draw()
        a = out[0] if isinstance(out, tuple) else out
        if math.dist(a[:2], start[:2]) >= SPAWN_CLEAR_M:
            return out


def _plaza_crossing(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Start and end of a walk across the plaza, from one side to the opposite one."""
    u = rng.uniform
    side = rng.integers(4)
    pts = [np.array([u(1, 13), 0.7]), np.array([u(1, 13), 13.3]), np.array([0.7, u(1, 13)]),
           np.array([13.3, u(1, 13)])]
    return pts[side], pts[side ^ 1]


def make_scene(kind: str, rng: np.random.Generator, n_people: int | None = None,
               non_yielding_share: float = 0.2) -> Scene:
    """A random scene of type ``kind`` (one of :data:`SCENES`) with ``n_people`` (default: 5-25 at random)."""
    if kind not in SCENES:
        raise ConfigError(f"unknown scene {kind!r}; choose from {', '.join(SCENES)}")
    n = int(rng.integers(5, 26)) if n_people is None else n_people
    u = rng.uniform
    peds, routes, groups, walls = [], [], [], []
    if kind == "hall":  # 14 m x 10 m, robot left to right, flows crossing top <-> bottom and diagonally
        size, start, goal = (14.0, 10.0), (1.0, u(3, 7), 0.0), (13.0, u(3, 7))
        for _ in range(n):
            x0 = u(3, 11)
            a, b = np.array([x0, u(0.6, 1.5)]), (x0 + u(-4, 4), u(8.5, 9.4))
            if rng.random() < 0.5:
                a, b = np.array([b[0], b[1]]), (float(a[0]), float(a[1]))
            a[0], b = float(np.clip(a[0], 0.6, 13.4)), (float(np.clip(b[0], 0.6, 13.4)), b[1])
            peds.append(_walker(rng, a, [b]))
            routes.append([b])
    elif kind == "corridor":  # 18 m x 3.6 m, groups of 1-3 coming towards the robot, some walking its way
        size, start, goal = (18.0, 3.6), (1.0, 1.8, 0.0), (17.0, 1.8)
        while len(peds) < n:
            k = min(int(rng.integers(1, 4)), n - len(peds))
            oncoming = rng.random() < 0.75
            x, y = (u(8, 17.5) if oncoming else u(3, 10)), u(0.8, 2.8)
            end = (0.3, y) if oncoming else (17.7, y)
            groups.append(list(range(len(peds), len(peds) + k)))
            speed = u(0.8, 1.3)
            for j in range(k):
                p = np.array([x + 0.3 * rng.normal(), float(np.clip(y + 0.7 * (j - (k - 1) / 2), 0.5, 3.1))])
                goal_j = (end[0], float(p[1]))
                peds.append(_walker(rng, p, [goal_j], (speed, speed)))
                routes.append([goal_j])
    elif kind == "doorway":  # 14 m x 10 m split at x = 7 by a wall with a 1.8 m door, both ways through it
        size, start, goal = (14.0, 10.0), (2.0, u(2, 8), 0.0), (12.0, u(2, 8))
        door_y = u(4, 6)
        x0, x1 = DOOR_X_M - 0.1, DOOR_X_M + 0.1
        walls = [(x0, 0, x1, door_y - 0.9), (x0, door_y + 0.9, x1, 10.0)]
        for _ in range(n):
            left = rng.random() < 0.5
            a = _clear_of(start, lambda: np.array([u(0.8, 5.5) if left else u(8.5, 13.2), u(0.8, 9.2)]))
            b = (u(8.5, 13.2) if left else u(0.8, 5.5), u(0.8, 9.2))
            way = 1.0 if left else -1.0  # walking +x or -x; each keeps to its right in the door
            lane = door_y - way * u(0.05, 0.3)
            route = [(DOOR_X_M - way * DOOR_WAYPOINT_M, lane), (DOOR_X_M + way * DOOR_WAYPOINT_M, lane), b]
            peds.append(_walker(rng, a, route))
            routes.append(route)
    else:  # plaza: 14 m x 14 m, standing groups of 2-4 in rings, the rest walking across
        size, start, goal = (14.0, 14.0), (1.0, u(2, 12), 0.0), (13.0, u(2, 12))
        standing = n // 2
        while len(peds) < standing:
            k = min(int(rng.integers(2, 5)), standing - len(peds))
            c = np.array([u(3.5, 10.5), u(2, 12)])
            r = 0.45 + 0.1 * k
            phase = u(0, 2 * math.pi)
            groups.append(list(range(len(peds), len(peds) + k)))
            for j in range(k):
                ang = phase + 2 * math.pi * j / k
                peds.append(np.array([c[0] + r * math.cos(ang), c[1] + r * math.sin(ang), 0.0, 0.0]))
                routes.append([])
        while len(peds) < n:
            a, b = _clear_of(start, lambda: _plaza_crossing(rng))
            peds.append(_walker(rng, a, [(float(b[0]), float(b[1]))]))
            routes.append([(float(b[0]), float(b[1]))])
    state = np.array(peds, dtype=float).reshape(-1, 4)
    non_yielding = rng.random(len(state)) < non_yielding_share
    return Scene(kind, size, walls, start, goal, state, routes, groups, non_yielding)


def _import_pysocialforce() -> Any:
    """Import ``pysocialforce`` without its import-time side effects: it sets the root logger to DEBUG, adds a
    console handler and opens ``file.log`` in the working directory. The import runs in a temporary directory
    and the root logger's level and handlers are restored."""
    import logging
    import os
    import sys
    import tempfile

    if "pysocialforce" in sys.modules:
        return sys.modules["pysocialforce"]
    root = logging.getLogger()
    level, handlers = root.level, list(root.handlers)
    cwd, disabled = os.getcwd(), logging.root.manager.disable
    with tempfile.TemporaryDirectory() as tmp:
        os.chdir(tmp)
        logging.disable(logging.INFO)  # matplotlib logs its setup at DEBUG while the root logger is at DEBUG
        try:
            import pysocialforce
        finally:
            os.chdir(cwd)
            logging.disable(disabled)
            for h in root.handlers[:]:
                if h not in handlers:
                    root.removeHandler(h)
                    h.close()
            root.setLevel(level)
    return pysocialforce


BODY_A = 2000.0 / 80.0
"""Body repulsion at contact, A / m of Helbing, Farkas & Vicsek 2000 (A = 2000 N, m = 80 kg) [m/s^2]."""
BODY_B = 0.08  #: its range, B of Helbing, Farkas & Vicsek 2000 [m]


def body_force(pos: np.ndarray, radii: np.ndarray, feels: np.ndarray) -> np.ndarray:
    """(n, 2) accelerations of the bodies' repulsion, A exp((R_a + R_b - d_ab) / B) along n_ab (Helbing, Farkas &
    Vicsek 2000), on each agent from every other; ``feels[a, b]`` False drops b's force on a. Coincident centres
    (no direction) give none."""
    diff = pos[:, None, :] - pos[None, :, :]
    d = np.linalg.norm(diff, axis=2)
    np.fill_diagonal(d, np.inf)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        mag = np.where(feels & (d > 0) & np.isfinite(d),
                       BODY_A * np.exp((radii[:, None] + radii[None, :] - d) / BODY_B) / d, 0.0)
    return (mag[:, :, None] * diff).sum(axis=1)


def wall_force(pos: np.ndarray, points: np.ndarray, radius: float, threshold: float, sigma: float,
               factor: float) -> np.ndarray:
    """(n, 2) wall forces of pysocialforce's ``ObstacleForce`` computed for all agents at once, bit-identical to
    its per-agent loop: ``factor * sum_w e_aw exp(-d_aw / sigma)`` over the wall sample points ``w`` whose clearance
    ``d_aw = |p_a - w| - radius`` is below ``threshold`` (e_aw: unit vector from w to p_a).

    Why: the library's loop normalises every agent-to-point vector (one numba call per agent); here a squared
    distance drops the points clearly out of range first (a relative margin of 1e-9 keeps every point the
    library's test could accept), and the rest go through the library's own ``normalize``, ``np.exp`` and an
    in-order sum per agent (``np.bincount``, sequential like the library's ``np.sum(axis=0)``)."""
    n = len(pos)
    if not len(points):
        return np.zeros((n, 2))
    stateutils = _import_pysocialforce().utils.stateutils
    diff = pos[:, None, :] - points[None, :, :]  # (n, m, 2) p_a - w
    cut = (threshold + radius) * (1.0 + 1e-9)
    near = diff[..., 0] ** 2 + diff[..., 1] ** 2 < cut * cut
    agent = np.nonzero(near)[0]
    directions, dist = stateutils.normalize(np.ascontiguousarray(diff[near]))
    dist = dist - radius
    keep = dist < threshold
    directions = directions[keep] * np.exp(-dist[keep].reshape(-1, 1) / sigma)
    agent = agent[keep]
    force = np.stack([np.bincount(agent, directions[:, 0], n), np.bincount(agent, directions[:, 1], n)], axis=1)
    return force * factor


class Crowd:
    """The pedestrians of a scene, stepped by pysocialforce with the robot as the last agent.

    Bodies: pedestrians have :data:`PERSON_RADIUS`, the robot ``robot_radius``; besides pysocialforce's forces,
    which treat agents as points, each pedestrian feels :func:`body_force` from the others and (if it yields)
    from the robot."""

    def __init__(self, scene: Scene, dt: float, robot_radius: float = PlannerParams().robot_radius) -> None:
        psf = _import_pysocialforce()
        self.scene, self.n = scene, len(scene.peds)
        self.radii = np.append(np.full(self.n, PERSON_RADIUS), robot_radius)
        self.feels = ~np.eye(self.n + 1, dtype=bool)
        self.feels[-1, :] = False  # the robot follows its controller
        if self.n:
            self.feels[: self.n, -1] = ~scene.non_yielding  # who does not yield ignores the robot
        self.next_wp = np.zeros(self.n, dtype=int)
        goals = np.array([r[0] if r else s[:2] for r, s in zip(scene.routes, scene.peds)], dtype=float).reshape(-1, 2)
        robot = np.array([[*scene.start[:2], 1e-3, 0.0, *scene.goal]])
        peds = np.hstack([scene.peds, goals]) if self.n else np.zeros((0, 6))
        self.state = np.vstack([peds, robot])
        obstacles = scene.wall_lines()
        self.sim = psf.Simulator(self.state.copy(), groups=scene.groups, obstacles=obstacles)
        self.sim.peds.step_width = dt
        self.alone = None
        if self.n and scene.non_yielding.any():
            self.alone = psf.Simulator(peds.copy(), groups=scene.groups, obstacles=None)
            self.alone.peds.step_width = dt
        self.social_index = next(i for i, f in enumerate(self.sim.forces) if type(f) is psf.forces.SocialForce)
        self.wall_index = next(i for i, f in enumerate(self.sim.forces) if type(f) is psf.forces.ObstacleForce)
        walls = self.sim.forces[self.wall_index]
        self.wall_points = np.vstack(self.sim.get_obstacles()) if self.sim.get_obstacles() else np.zeros((0, 2))
        self.wall_params = (self.sim.peds.agent_radius, walls.config("threshold", 0.2) + self.sim.peds.agent_radius,
                            walls.config("sigma", 0.2), walls.factor)

    def positions(self) -> np.ndarray:
        """(n, 4) x, y, vx, vy of the pedestrians now."""
        return self.sim.peds.state[: self.n, :4].copy()

    def step(self, robot_pose: np.ndarray, robot_vel: np.ndarray) -> None:
        """Advance the pedestrians one step with the robot at ``robot_pose`` moving at ``robot_vel``."""
        if not self.n:
            return
        st = self.sim.peds.state
        st[-1, :2], st[-1, 2:4] = robot_pose[:2], robot_vel
        st[-1, 4:6] = robot_pose[:2] + robot_vel * 10.0
        for i, route in enumerate(self.scene.routes):
            k = self.next_wp[i]
            if route and k + 1 < len(route) and math.dist(st[i, :2], route[k]) < WAYPOINT_REACHED_M:
                self.next_wp[i] = k + 1
                st[i, 4:6] = route[k + 1]
        with np.errstate(divide="ignore", invalid="ignore"):  # the library divides by zero speeds, then masks
            self.sim.peds.state = st
            parts = [wall_force(self.sim.peds.pos(), self.wall_points, *self.wall_params) if i == self.wall_index
                     else f.get_force() for i, f in enumerate(self.sim.forces)]
            force = sum(parts)
            if self.alone is not None:  # only the social force differs without the robot (it is in no group)
                self.alone.peds.state = st[: self.n].copy()
                k = self.social_index
                ny = self.scene.non_yielding
                force[: self.n][ny] += (self.alone.forces[k].get_force() - parts[k][: self.n])[ny]
            force += body_force(st[:, :2], self.radii, self.feels)
            force[-1] = 0.0
            self.sim.peds.step(force)
        st = self.sim.peds.state
        for i, route in enumerate(self.scene.routes):  # walkers at their destination leave the scene
            if route and self.next_wp[i] == len(route) - 1 and math.dist(st[i, :2], route[-1]) < EXIT_M:
                st[i, :6] = (PARKED + 10 * i, PARKED, 0, 0, PARKED + 10 * i, PARKED)
        self.sim.peds.state = st
        bad = ~np.isfinite(st[: self.n, :4]).all(axis=1)
        if bad.any():
            raise RuntimeError(f"pysocialforce produced non-finite states for pedestrians {np.flatnonzero(bad)}")


@dataclass
class Episode:
    """One run's trajectories and figures."""

    scene: str
    planner: str
    reached: bool
    time_s: float
    path_m: float
    collisions: int  #: pedestrians the robot touched (each counted once)
    intrusion_0_5m: float  #: share of the episode's time with a clearance < 0.5 m to anyone
    intrusion_1_2m: float
    min_distance: float  #: smallest clearance [m]
    irregularity: float  #: summed absolute heading change per metre travelled [rad/m]
    jerk: float  #: RMS jerk of the robot's position [m/s^3]
    head_on: int  #: head-on encounters (see :func:`head_on_passes`)
    left_passes: int  #: of which the robot passed on the person's left
    replans_per_s: float
    plan_ms: list[float]
    robot: np.ndarray  #: (T, 3)
    people: np.ndarray  #: (T, n, 4)
    wall_hit: bool = False  #: the robot's centre entered a wall cell (the episode stops there, failed)
    collisions_standing: int = 0  #: of the collisions, those whose first contact found the robot standing
    pedestrian_contacts: int = 0  #: pairs of pedestrians whose bodies touched (the crowd's own contacts)
    time_ratio: float = math.nan  #: time to goal over the episode without people (successes only)
    path_ratio: float = math.nan


def head_on_passes(robot: np.ndarray, people: np.ndarray, dt: float, within_m: float = 1.5,
                   angle_deg: float = 135.0) -> tuple[int, int]:
    """(head-on encounters, passed on the person's left).

    An encounter is a person's closest approach with a clearance below ``within_m`` while both move (> 0.3 m/s)
    with headings more than ``angle_deg`` apart; the robot's side is the sign of its offset in the person's
    frame, ``w = -h_y r_x + h_x r_y`` (h: person's heading, r: robot minus person), left when ``w > 0``."""
    if people.shape[1] == 0 or len(robot) < 3:
        return 0, 0
    rv = np.gradient(robot[:, :2], dt, axis=0)
    body = PlannerParams().robot_radius + PERSON_RADIUS
    count = left = 0
    for k in range(people.shape[1]):
        d = np.linalg.norm(people[:, k, :2] - robot[:, :2], axis=1) - body
        i = int(np.argmin(d))
        pv, v = people[i, k, 2:4], rv[i]
        sp, sv = float(np.linalg.norm(pv)), float(np.linalg.norm(v))
        if d[i] >= within_m or sp < 0.3 or sv < 0.3:
            continue
        if np.dot(pv, v) / (sp * sv) > math.cos(math.radians(angle_deg)):
            continue
        h = pv / sp
        r = robot[i, :2] - people[i, k, :2]
        count += 1
        left += int(-h[1] * r[0] + h[0] * r[1] > 0)
    return count, left


def pedestrian_contacts(people: np.ndarray) -> int:
    """Distinct pairs of pedestrians whose bodies came into contact (centres closer than twice
    :data:`PERSON_RADIUS`) at some step of ``people`` (T, n, 4) after not touching at the step before, so a pair
    drawn overlapping at the start counts only if it touches again; those who left the scene are parked far
    apart. Context for the robot's collisions: how often the crowd's own members touch."""
    xy = people[:, :, :2]
    touch = np.linalg.norm(xy[:, :, None] - xy[:, None], axis=3) < 2 * PERSON_RADIUS  # (T, n, n)
    came = (touch[1:] & ~touch[:-1]).any(axis=0)
    return int(np.triu(came, 1).sum())


def planner_params(name: str) -> PlannerParams:
    """The planner of ``name``: pdnav's defaults, or (``no_social``) people as inflated obstacles only."""
    if name == "no_social":
        return PlannerParams(social=SocialParams(amplitude=0.0, passing_amplitude=0.0, passing_amplitude_head_on=0.0))
    if name in ("pdnav", "pdnav_perfect"):
        return PlannerParams()
    raise ConfigError(f"unknown planner {name!r}; choose from {', '.join(PLANNERS)}")


def run_episode(scene: Scene, planner: str, seed: int, noise: TrackerNoise | None = None,
                robot: RobotParams | None = None, people: bool = True) -> Episode:
    """Drive the robot from ``scene.start`` to ``scene.goal`` among the crowd (or, ``people=False``, alone)."""
    rp = robot or RobotParams(max_speed=1.0, max_turn_rate=1.5)
    noise = noise or TrackerNoise()
    if planner == "pdnav_perfect":
        noise = replace(noise, perfect=True)
    grid = scene.grid()
    pl = HumanAwarePlanner(grid, planner_params(planner))
    policy = ReplanPolicy()
    sc = scene if people else replace(scene, peds=np.zeros((0, 4)), routes=[], groups=[],
                                      non_yielding=np.zeros(0, dtype=bool))
    crowd = Crowd(sc, rp.dt, pl.params.robot_radius)
    perception = Perception(crowd.n, noise, rp.dt, np.random.default_rng(seed))
    pose = np.array(sc.start, dtype=float)
    goal = np.array(sc.goal, dtype=float)
    history: list[np.ndarray] = []
    poses, plan_ms, reached, t = [], [], False, 0.0
    body = pl.params.robot_radius + PERSON_RADIUS
    safety = SafetyLayer(grid, pl.params.robot_radius, rp.max_speed, rp.max_turn_rate)
    age = 0.0 if noise.perfect else noise.latency_s
    wall_hit = False
    for step in range(int(sc.max_time_s / rp.dt) + 1):
        t = step * rp.dt
        history.append(crowd.positions())
        poses.append(pose.copy())
        if not grid.contains(pose[0], pose[1]) or grid.obstacle[grid.world_to_cell(pose[0], pose[1])]:
            wall_hit = True  # the robot's centre entered a wall cell: the episode fails
            break
        if np.linalg.norm(goal - pose[:2]) <= rp.goal_tolerance_m:
            reached = True
            break
        tracks = perception.observe(history)
        replan, _ = policy.should_replan(pose, tracks, t)
        if replan:
            plan = pl.plan(tuple(pose), tuple(goal), tracks, stamp=t)
            policy.accept(plan, t)
            plan_ms.append(plan.plan_ms)
        cur = policy.plan
        v, w = pure_pursuit(pose, cur.waypoints, rp) if cur is not None and cur.ok else (0.0, 0.0)
        v, w, _ = safety.command(pose, v, w, tracks, t, age)
        vel = np.array([v * math.cos(pose[2]), v * math.sin(pose[2])])
        new = pose + np.array([vel[0] * rp.dt, vel[1] * rp.dt, w * rp.dt])
        new[2] = math.atan2(math.sin(new[2]), math.cos(new[2]))
        crowd.step(pose, vel)
        pose = new
    robot_a = np.array(poses)
    people_a = np.array(history).reshape(len(history), crowd.n, 4)
    episode = _figures(sc.name, planner, robot_a, people_a, reached, t, plan_ms, rp.dt, body)
    episode.wall_hit = wall_hit
    return episode


def _figures(scene: str, planner: str, robot: np.ndarray, people: np.ndarray, reached: bool, t: float,
             plan_ms: list[float], dt: float, body: float) -> Episode:
    """The episode's metrics from its trajectories."""
    steps = np.diff(robot[:, :2], axis=0)
    path = float(np.linalg.norm(steps, axis=1).sum())
    if people.shape[1]:
        clear = np.linalg.norm(people[:, :, :2] - robot[:, None, :2], axis=2) - body  # (T, n)
        nearest = clear.min(axis=1)
        touched = (clear < 0).any(axis=0)
        collisions = int(touched.sum())
        first = np.argmax(clear[:, touched] < 0, axis=0)
        speed = np.linalg.norm(np.gradient(robot[:, :2], dt, axis=0), axis=1) if len(robot) > 1 else np.zeros(1)
        standing = int((speed[first] < STANDING_MPS).sum())
        min_d = float(nearest.min())
    else:
        nearest, collisions, standing, min_d = np.full(len(robot), np.inf), 0, 0, math.inf
    dtheta = np.abs(np.angle(np.exp(1j * np.diff(robot[:, 2]))))
    irregular = float(dtheta.sum() / path) if path > 0 else math.nan
    jerk = float(np.sqrt(np.mean((np.linalg.norm(np.diff(robot[:, :2], 3, axis=0), axis=1) / dt**3) ** 2))) \
        if len(robot) > 4 else 0.0
    head_on, left = head_on_passes(robot, people, dt)
    return Episode(scene, planner, reached, t, path, collisions, float((nearest < 0.5).mean()),
                   float((nearest < 1.2).mean()), min_d, irregular, jerk, head_on, left,
                   len(plan_ms) / max(t, dt), plan_ms, robot, people, collisions_standing=standing,
                   pedestrian_contacts=pedestrian_contacts(people))


def _ci_mean(values: Sequence[float]) -> dict[str, float | None]:
    """Mean and normal-approximation 95% interval, mean +- 1.96 s / sqrt(n), of the finite values."""
    x = np.asarray([v for v in values if math.isfinite(v)], dtype=float)
    if not len(x):
        return {"mean": None, "ci95": None}
    half = 1.96 * float(x.std(ddof=1)) / math.sqrt(len(x)) if len(x) > 1 else 0.0
    return {"mean": round(float(x.mean()), 4), "ci95": [round(float(x.mean()) - half, 4),
                                                         round(float(x.mean()) + half, 4)]}


def wilson(k: int, n: int, z: float = 1.96) -> list[float] | None:
    """Wilson score 95% interval of a proportion k / n."""
    if n == 0:
        return None
    p = k / n
    c = (p + z * z / (2 * n)) / (1 + z * z / n)
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return [round(c - h, 4), round(c + h, 4)]


def aggregate(episodes: Sequence[Episode]) -> dict[str, Any]:
    """One planner's figures over its episodes: rates with Wilson intervals, means with 95% intervals."""
    n = len(episodes)
    ok = sum(e.reached for e in episodes)
    head_on = sum(e.head_on for e in episodes)
    left = sum(e.left_passes for e in episodes)
    ms = [m for e in episodes for m in e.plan_ms]
    out: dict[str, Any] = {
        "episodes": n,
        "success_rate": round(ok / n, 4) if n else None, "success_ci95": wilson(ok, n),
        "collisions": sum(e.collisions for e in episodes),
        "collision_episodes": sum(e.collisions > 0 for e in episodes),
        "collisions_standing": sum(e.collisions_standing for e in episodes),
        "pedestrian_contacts_per_pedestrian": round(2 * sum(e.pedestrian_contacts for e in episodes)
                                                    / max(sum(e.people.shape[1] for e in episodes), 1), 4),
        "wall_hits": sum(e.wall_hit for e in episodes),
        "left_pass_rate": round(left / head_on, 4) if head_on else None, "left_pass_ci95": wilson(left, head_on),
        "head_on_encounters": head_on,
        "plan_ms_median": round(float(np.median(ms)), 2) if ms else None,
    }
    for key in ("intrusion_0_5m", "intrusion_1_2m", "min_distance", "time_ratio", "path_ratio", "irregularity",
                "jerk", "replans_per_s"):
        stats = _ci_mean([getattr(e, key) for e in episodes])
        out[key], out[key + "_ci95"] = stats["mean"], stats["ci95"]
    return out


@dataclass
class BenchResult:
    """Every planner's episodes, in the same order of scenes."""

    episodes: dict[str, list[Episode]]
    scenes: list[Scene]
    seconds: float

    def summary(self) -> dict[str, Any]:
        """The JSON-friendly figures: one object per planner with its per-scene success rates, time ratios and
        collisions."""
        out: dict[str, Any] = {"bench": "social", "episodes": len(self.scenes), "seconds": round(self.seconds, 1)}
        for name, eps in self.episodes.items():
            agg = aggregate(eps)
            scenes = {s: aggregate([e for e in eps if e.scene == s]) for s in SCENES if any(e.scene == s for e in eps)}
            for key, field_ in (("by_scene", "success_rate"), ("time_ratio_by_scene", "time_ratio"),
                                ("collisions_by_scene", "collisions")):
                agg[key] = {s: a[field_] for s, a in scenes.items()}
            out[name] = agg
        return out


def bench_social(n_episodes: int = 200, seed: int = 0, planners: Sequence[str] = PLANNERS,
                 noise: TrackerNoise | None = None, non_yielding_share: float = 0.2,
                 progress: Callable[[int, float], None] | None = None) -> BenchResult:
    """Run ``n_episodes`` random episodes (scene types in turn) with each planner on the same episodes;
    ``progress(done, seconds)`` is called after each episode."""
    if n_episodes < 1:
        raise ConfigError(f"--episodes must be >= 1, got {n_episodes}")
    for name in planners:
        planner_params(name)
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    scenes = [make_scene(SCENES[i % len(SCENES)], rng, non_yielding_share=non_yielding_share)
              for i in range(n_episodes)]
    episodes: dict[str, list[Episode]] = {p: [] for p in planners}
    for i, scene in enumerate(scenes):
        empty = run_episode(scene, "pdnav_perfect", seed + i, noise, people=False)
        for name in planners:
            e = run_episode(scene, name, seed + i, noise)
            if e.reached and empty.reached:
                e.time_ratio, e.path_ratio = e.time_s / empty.time_s, e.path_m / empty.path_m
            episodes[name].append(e)
        if progress is not None:
            progress(i + 1, time.perf_counter() - t0)
    return BenchResult(episodes, scenes, time.perf_counter() - t0)


def plot(result: BenchResult, out: str | Path, count: int = 4, planner: str = "pdnav") -> Path:
    """A top-down PNG of the first ``count`` episodes: walls, pedestrians' and the robot's trajectories and
    personal-space discs (0.5 m clearance) at a few moments."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    count = min(count, len(result.scenes))
    fig, axes = plt.subplots(1, count, figsize=(4.5 * count, 4.8), dpi=100, squeeze=False)
    for ax, scene, ep in zip(axes[0], result.scenes, result.episodes[planner]):
        grid = scene.grid()
        w, h = scene.size
        ax.imshow(grid.obstacle, origin="lower", extent=(0, w, 0, h), cmap="Greys", vmin=0, vmax=1.5)
        for k in range(ep.people.shape[1]):
            tr = ep.people[:, k, :2][ep.people[:, k, 0] < PARKED / 2]
            color = "tab:orange" if scene.non_yielding[k] else "tab:green"
            ax.plot(tr[:, 0], tr[:, 1], "-", color=color, lw=1)
            for i in range(0, len(tr), max(len(tr) // 4, 1)):
                ax.add_patch(plt.Circle(tuple(tr[i]), PERSON_RADIUS + 0.5, color=color, alpha=0.12))
        ax.plot(ep.robot[:, 0], ep.robot[:, 1], "-", color="tab:red", lw=2)
        ax.plot(*scene.start[:2], "b^")
        ax.plot(*scene.goal, "r*", ms=10)
        ax.set_title(f"{scene.name}, {ep.people.shape[1]} people: {'goal' if ep.reached else 'FAILED'} "
                     f"{ep.time_s:.1f} s\nmin clearance {ep.min_distance:.2f} m, collisions {ep.collisions}",
                     fontsize=9)
        ax.set_xlim(0, w)
        ax.set_ylim(0, h)
        ax.set_aspect("equal")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out, bbox_inches="tight")
    plt.close(fig)
    return out
