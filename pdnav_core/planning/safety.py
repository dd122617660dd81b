"""Speed-and-separation safety layer between the path follower and the wheels.

The path follower (pure pursuit) steers along the plan and knows nothing of where people will be in the next
second; the plan itself is refreshed only when :class:`~pdnav_core.planning.replan.ReplanPolicy` asks. This layer
checks every command against people's predicted positions, the way speed-and-separation monitoring does on
industrial robots (ISO/TS 15066): it keeps a protective clearance to every predicted person that grows with the
prediction time,

    required(t) = margin_m + margin_growth * t,   clearance = |p_robot(t) - p_person(t)| - body_m,

where the robot rolls out a command ``(v, w)`` held constant (unicycle, the simulator's Euler step) and people
walk on at their tracked velocity, their track first brought forward by its age (latency). In order:

1. **slow down**: the largest share ``s`` of the follower's command ``(s v, s w)`` (same curvature) that stays
   clear for ``stop_horizon_s`` and does not drive the robot's centre into a wall within ``wall_horizon_s`` (a
   follower cutting a door's corner from the inflated band would);
2. **stop** (turning in place is allowed) when standing still stays clear for ``evade_horizon_s``;
3. **evade**: someone would walk into the stopped robot (a person who does not yield), so it picks, from a
   window of speeds (backwards included) and turn rates, each driven for ``evade_move_s`` and then standing
   (get out of the way, then wait), the command with the most slack over ``evade_horizon_s`` (counted up to
   ``evade_buffer_m``) that does not enter the inflated static map, less ``evade_nearness`` times its distance
   ``|dv| + 0.3 |dw|`` from the follower's command (from the last evasive command while evading, so that it does
   not chatter between sides).

Every command also keeps to a braking envelope (``brake_decel`` > 0; 0 turns it off): its speed towards each
person within ``brake_range_m`` is at most ``sqrt(2 a (clearance - brake_standoff_m))``, the speed from which
braking at ``a`` stops before them, so the robot never drives fast at anyone, whatever the roll-outs predict
(tracks are noisy and late, and people swerve); standing is always inside it.

Tracks that disappear (tracker drop-outs) are remembered for ``memory_s`` and coasted at their last velocity.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from pdnav_core.errors import ConfigError
from pdnav_core.planning.grid import OccupancyGrid
from pdnav_core.planning.social import Person

Mode = Literal["follow", "slow", "stop", "evade"]


@dataclass(frozen=True)
class SafetyParams:
    """Parameters of :class:`SafetyLayer`, with their defaults."""

    body_m: float = 0.55  #: robot radius + person body radius: centre distance of contact [m]
    margin_m: float = 0.2  #: protective clearance kept beyond contact, now [m]
    margin_growth: float = 0.1  #: extra clearance per second of prediction (velocity uncertainty) [m/s]
    stop_horizon_s: float = 1.5  #: the (slowed) follower command must stay clear this long [s]
    evade_horizon_s: float = 3.0  #: a stopped robot evades a person predicted to reach it within this [s]
    reverse_speed: float = 0.3  #: fastest backwards speed when evading [m/s]
    evade_speed: float = 1.0  #: fastest forward speed when evading (at most the robot's) [m/s]
    evade_move_s: float = 1.0  #: an evasive command is rolled out for this long, then the robot stands [s]
    speed_steps: int = 6  #: slow-down shares and evasion speeds tried
    turn_steps: int = 7  #: evasion turn rates tried, from -max to +max
    evade_buffer_m: float = 0.3  #: evading, extra slack up to this is worth more than staying near the follower [m]
    evade_nearness: float = 0.05  #: slack [m] traded for a unit of distance from the follower's command
    memory_s: float = 2.0  #: a track that disappears is coasted this long [s]
    wall_horizon_s: float = 0.5  #: the follower's command may not drive the robot's centre into a wall this soon [s]
    brake_decel: float = 0.5  #: braking envelope, speed towards a person <= sqrt(2 a (clearance - standoff)) [m/s^2]
    brake_standoff_m: float = 0.1  #: clearance at which the envelope allows no approach at all [m]
    brake_range_m: float = 2.0  #: people within this clearance bound the speed [m]
    dt: float = 0.1  #: roll-out step [s]

    def validate(self) -> None:
        """Raise :class:`ConfigError` naming the first parameter out of range."""
        checks = {
            "body_m": self.body_m >= 0, "margin_m": self.margin_m >= 0, "margin_growth": self.margin_growth >= 0,
            "stop_horizon_s": self.stop_horizon_s > 0, "evade_horizon_s": self.evade_horizon_s > 0,
            "reverse_speed": self.reverse_speed >= 0, "evade_speed": self.evade_speed > 0,
            "evade_move_s": self.evade_move_s > 0, "speed_steps": self.speed_steps >= 2,
            "turn_steps": self.turn_steps >= 2, "memory_s": self.memory_s >= 0, "dt": self.dt > 0,
            "wall_horizon_s": self.wall_horizon_s > 0,
            "evade_buffer_m": self.evade_buffer_m >= 0, "evade_nearness": self.evade_nearness >= 0,
            "brake_decel": self.brake_decel >= 0, "brake_standoff_m": self.brake_standoff_m >= 0,
            "brake_range_m": self.brake_range_m > 0,
        }
        for name, ok in checks.items():
            if not ok:
                raise ConfigError(f"safety parameter {name}={getattr(self, name)!r} is out of range")


def rollout(pose: np.ndarray, commands: np.ndarray, steps: int, dt: float, moving: int | None = None) -> np.ndarray:
    """(C, steps, 2) positions after 1..steps Euler steps of each command (C, 2) = (v, w) from ``pose``; with
    ``moving``, the robot stands still after that many steps."""
    theta = pose[2] + commands[:, 1:2] * dt * np.arange(steps)[None, :]  # heading at the start of each step
    v = commands[:, :1] * dt * (np.arange(steps)[None, :] < (steps if moving is None else moving))
    x = pose[0] + np.cumsum(v * np.cos(theta), axis=1)
    y = pose[1] + np.cumsum(v * np.sin(theta), axis=1)
    return np.stack([x, y], axis=2)


class SafetyLayer:
    """Filters the follower's ``(v, w)`` against predicted people (see the module docstring). One per robot."""

    def __init__(self, grid: OccupancyGrid, robot_radius: float, max_speed: float, max_turn_rate: float,
                 params: SafetyParams | None = None) -> None:
        self.params = params or SafetyParams()
        self.params.validate()
        if not (max_speed > 0 and max_turn_rate > 0 and robot_radius >= 0):
            raise ConfigError(f"safety layer needs max_speed, max_turn_rate > 0 and robot_radius >= 0, got "
                              f"{max_speed}, {max_turn_rate}, {robot_radius}")
        self.grid = grid
        self.blocked = grid.inflated(robot_radius)
        p = self.params
        speeds = np.linspace(-p.reverse_speed, min(p.evade_speed, max_speed), p.speed_steps)
        turns = np.linspace(-max_turn_rate, max_turn_rate, p.turn_steps)
        self._window = np.stack(np.meshgrid(speeds, turns, indexing="ij"), axis=-1).reshape(-1, 2)
        self._shares = np.linspace(1.0, 0.0, p.speed_steps)[:-1]
        self._seen: dict[int, tuple[float, Person]] = {}
        self._last: tuple[float, float, Mode] = (0.0, 0.0, "follow")

    def people_now(self, people: list[Person], now: float, age_s: float) -> np.ndarray:
        """(n, 4) x, y, vx, vy of the tracks (``age_s`` old) brought forward to ``now``, plus remembered tracks
        that dropped out less than ``memory_s`` ago, coasted at their last velocity."""
        for q in people:
            if q.id is not None:
                self._seen[q.id] = (now - age_s, q)
        ids = {q.id for q in people}
        rows = [(q, age_s) for q in people]
        for key, (stamp, q) in list(self._seen.items()):
            if key in ids:
                continue
            if now - stamp > self.params.memory_s + age_s:
                del self._seen[key]
            else:
                rows.append((q, now - stamp))
        out = np.array([(q.x + q.vx * a, q.y + q.vy * a, q.vx, q.vy) for q, a in rows], dtype=float)
        return out.reshape(-1, 4)

    def _slack(self, pose: np.ndarray, commands: np.ndarray, people: np.ndarray, horizon_s: float,
               moving: int | None = None) -> np.ndarray:
        """Per command (driven for ``moving`` steps, then standing), the smallest clearance beyond the required
        one over ``horizon_s`` (< 0: too close)."""
        p = self.params
        steps = max(int(round(horizon_s / p.dt)), 1)
        t = p.dt * np.arange(1, steps + 1)
        robot = rollout(pose, commands, steps, p.dt, moving)  # (C, K, 2)
        if not len(people):
            return np.full(len(commands), np.inf)
        future = people[None, :, :2] + t[:, None, None] * people[None, :, 2:4]  # (1, K, n, 2)
        clear = np.linalg.norm(robot[:, :, None, :] - future, axis=3) - p.body_m  # (C, K, n)
        return (clear.min(axis=2) - (p.margin_m + p.margin_growth * t)[None]).min(axis=1)

    def _within_envelope(self, pose: np.ndarray, commands: np.ndarray, people: np.ndarray) -> np.ndarray:
        """Per command, whether its speed towards each person nearby stays within the braking envelope
        ``v . u <= sqrt(2 a max(clearance - standoff, 0))`` (u: unit vector robot -> person), so that braking at
        ``brake_decel`` stops the robot before it reaches them; always true with the envelope off."""
        p = self.params
        if p.brake_decel <= 0 or not len(people):
            return np.ones(len(commands), dtype=bool)
        rel = people[:, :2] - pose[None, :2]
        dist = np.linalg.norm(rel, axis=1)
        near = dist - p.body_m < p.brake_range_m
        if not near.any():
            return np.ones(len(commands), dtype=bool)
        u = rel[near] / np.maximum(dist[near, None], 1e-9)
        limit = np.sqrt(2 * p.brake_decel * np.maximum(dist[near] - p.body_m - p.brake_standoff_m, 0.0))
        heading = pose[2] + commands[:, 1] * p.dt
        vel = commands[:, :1] * np.stack([np.cos(heading), np.sin(heading)], axis=1)  # (C, 2)
        return (vel @ u.T <= limit[None] + 1e-9).all(axis=1)

    def _enters_map(self, pose: np.ndarray, commands: np.ndarray, horizon_s: float, moving: int | None,
                    inflated: bool = True) -> np.ndarray:
        """Per command, whether its roll-out leaves the map or enters the inflated static map (the truly
        occupied cells only, when the robot already stands in the inflated band or ``inflated`` is False)."""
        steps = max(int(round(horizon_s / self.params.dt)), 1)
        pts = rollout(pose, commands, steps, self.params.dt, moving).reshape(-1, 2)
        res, (ox, oy) = self.grid.resolution, self.grid.origin
        ix = np.floor((pts[:, 0] - ox) / res).astype(int)
        iy = np.floor((pts[:, 1] - oy) / res).astype(int)
        rows, cols = self.grid.shape
        inside = (ix >= 0) & (ix < cols) & (iy >= 0) & (iy < rows)
        here = self.grid.world_to_cell(pose[0], pose[1]) if self.grid.contains(pose[0], pose[1]) else None
        mask = self.blocked if inflated and here is not None and not self.blocked[here] else self.grid.obstacle
        bad = ~inside
        bad[inside] = mask[iy[inside], ix[inside]]
        return bad.reshape(len(commands), steps).any(axis=1)

    def command(self, pose: np.ndarray, v: float, w: float, people: list[Person], now: float,
                age_s: float = 0.0) -> tuple[float, float, Mode]:
        """The safe ``(v, w)`` for the follower's ``(v, w)`` at ``pose`` (x, y, theta), and what was done.

        ``people`` are the current tracks, ``age_s`` old at time ``now`` [s]."""
        self._last = self._command(np.asarray(pose, dtype=float), v, w, people, now, age_s)
        return self._last

    def _command(self, pose: np.ndarray, v: float, w: float, people: list[Person], now: float,
                 age_s: float) -> tuple[float, float, Mode]:
        p = self.params
        crowd = self.people_now(people, now, age_s)
        if abs(v) > 1e-9:
            nominal = np.stack([self._shares * v, self._shares * w], axis=1)
            clear = (self._slack(pose, nominal, crowd, p.stop_horizon_s) >= 0) \
                & self._within_envelope(pose, nominal, crowd)
            ok = np.flatnonzero(clear & ~self._enters_map(pose, nominal, p.wall_horizon_s, None, inflated=False))
            if len(ok):
                k = int(ok[0])
                return float(nominal[k, 0]), float(nominal[k, 1]), ("follow" if k == 0 else "slow")
        stop = np.array([[0.0, w]])
        if self._slack(pose, stop, crowd, p.evade_horizon_s)[0] >= 0:
            return 0.0, float(w), "stop"
        window = np.vstack([self._window, [[v, w]], stop])
        moving = max(int(round(p.evade_move_s / p.dt)), 1)
        slack = self._slack(pose, window, crowd, p.evade_horizon_s, moving)
        barred = self._enters_map(pose, window, p.evade_horizon_s, moving) | ~self._within_envelope(pose, window, crowd)
        slack[barred] = -np.inf
        ref_v, ref_w = (self._last[0], self._last[1]) if self._last[2] == "evade" else (v, w)  # no chattering
        near = np.abs(window[:, 0] - ref_v) + 0.3 * np.abs(window[:, 1] - ref_w)
        k = int(np.argmax(np.minimum(slack, p.evade_buffer_m) - p.evade_nearness * near))
        return float(window[k, 0]), float(window[k, 1]), "evade"
