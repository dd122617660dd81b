"""Human-aware costs around tracked people: personal space, a lethal body core and a passing-side cost.

Each person's personal space is Kirby's asymmetric Gaussian (R. Kirby, *Social Robot Navigation*, PhD thesis,
Carnegie Mellon University, 2010); ROS ``social_navigation_layers`` (proxemic layer) uses the same idea with
sigma 0.5 m at rest and the along-velocity variance scaled by ``1 + 5 v``. In the person's frame (``u`` along the
walking direction, ``w`` to their left):

    cost(u, w) = A * exp(-u^2 / (2 s_u^2) - w^2 / (2 s_side^2)),  s_u = s_front if u > 0 else s_rear,
    s_front = max(2 [s] * v, 0.5 m),  s_side = 2/3 s_front,  s_rear = 1/2 s_front,

so the space is longer in front and grows with the walking speed ``v``. We cap ``s_front`` at ``sigma_max`` so a
fast or mis-tracked person cannot blank the whole map. A standing person (speed < ``standing_speed``) has no
known heading and gets a circular Gaussian of ``sigma_min``.

Prediction: the Gaussian slides along the person's predicted segment over ``horizon_s`` (``u`` measured from the
nearest point of it), with weights falling linearly to ``horizon_min_weight`` at the horizon end. It is
time-aware: a cell only sees the part of the segment the person walks within ``time_window_s`` of the time the
robot (at ``robot_speed``, in a straight line) could reach that cell, so the robot passes behind a crossing person
instead of fleeing the whole segment; beyond the horizon the person is assumed to stay at its end.

Passing side: a half Gaussian on the person's right (``w < 0``, like the ROS passing layer), lateral sigma
``passing_sigma``, tapered by ``1 - (w / passing_reach)^2`` to nothing at ``passing_reach`` (a person walking by
farther away costs nothing), makes the robot overtake and meet people on their LEFT; its peak is higher for a
person meeting the robot head-on (``passing_amplitude_head_on``). Cells within
``body_radius + robot_radius`` of the person's current position are lethal.

Costs are extra metres per metre travelled; the planner adds them to the path length.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from pdnav_core.errors import ConfigError


@dataclass(frozen=True)
class Person:
    """A tracked person in the world frame: position (m), velocity (m/s) and an optional track id."""

    x: float
    y: float
    vx: float = 0.0
    vy: float = 0.0
    id: int | None = None

    def is_finite(self) -> bool:
        """Whether position and velocity are all finite numbers (NaN/inf tracks are rejected by the planner)."""
        try:
            return all(math.isfinite(float(v)) for v in (self.x, self.y, self.vx, self.vy))
        except (TypeError, ValueError):
            return False

    @property
    def speed(self) -> float:
        """Walking speed in m/s."""
        return math.hypot(self.vx, self.vy)

    def at(self, dt: float) -> tuple[float, float]:
        """Position predicted ``dt`` seconds ahead at constant velocity."""
        return self.x + self.vx * dt, self.y + self.vy * dt


@dataclass(frozen=True)
class SocialParams:
    """Parameters of the human-aware cost (defaults: Kirby 2010 sigmas; the personal-space amplitude tuned on the
    scenarios, the passing cost on `pdnav bench social` seeds 5-7)."""

    amplitude: float = 8.0  #: peak personal-space cost (extra metres per metre travelled)
    sigma_speed_gain: float = 2.0  #: Kirby: s_front = max(gain * speed, sigma_min)  [s]
    sigma_min: float = 0.5  #: Kirby's lower bound of s_front, also the circular sigma of a standing person [m]
    sigma_max: float = 2.0  #: cap on s_front (ours, keeps the cost window bounded) [m]
    side_ratio: float = 2.0 / 3.0  #: Kirby: s_side = side_ratio * s_front
    rear_ratio: float = 0.5  #: Kirby: s_rear = rear_ratio * s_front
    passing_amplitude: float = 12.0  #: peak extra cost of the half Gaussian on the person's right
    passing_amplitude_head_on: float = 36.0
    """The passing cost's peak for a person walking straight against the robot's way (start -> goal): where the
    two must pick a side, the robot's is charged harder. It blends linearly in the cosine of the angle off
    straight-against, from this at 0 to ``passing_amplitude`` at ``head_on_deg`` and beyond, so a noisy heading
    moves the cost smoothly (chosen on `pdnav bench social` seeds 1-4, see README *Human-aware planning*)."""
    head_on_deg: float = 60.0  #: a person heading within this of straight against the robot's way meets it head-on
    passing_sigma: float = 2.0  #: lateral sigma of the passing cost, to the person's right [m]
    passing_reach: float = 3.0  #: the passing cost tapers, ``1 - (w / reach)^2``, to 0 this far to the right [m]
    overtake_on_right: bool = True
    """While someone walks against the robot's way (start -> goal), people walking its way get the passing cost on
    their LEFT: the robot stays behind or to their right, in its own lane, instead of overtaking through the
    oncoming people's (with nobody oncoming it overtakes on the left as before; chosen on `pdnav bench social`
    seeds 1-8, see README *Human-aware planning*)."""
    body_radius: float = 0.3  #: person's body radius; the lethal core adds the robot radius [m]
    standing_speed: float = 0.1  #: below this speed a person counts as standing (no heading) [m/s]
    max_speed: float = 2.5  #: speeds above this are clipped (tracker glitches) [m/s]
    cutoff: float = 0.25  #: costs below this are not written (sets the window size around each person)
    horizon_s: float = 6.0  #: how far ahead people's positions are predicted [s]
    horizon_min_weight: float = 0.5  #: cost weight at the horizon end (1 at the current position)
    robot_speed: float = 0.8  #: robot speed for the arrival-time estimate of time-aware prediction (0 = off) [m/s]
    time_window_s: float = 1.5  #: slack around that arrival time [s]
    lethal_horizon_s: float = 0.0
    """A walking person's lethal core (at their current position) is marked only within the distance the robot
    covers at ``robot_speed`` in this time (plus the core): farther away they will have moved on, and their
    time-aware soft cost charges where they will be (0 = always, the default: see README *Human-aware
    planning* for the crowd benchmark with 2 s) [s]."""

    def validate(self) -> None:
        """Raise :class:`ConfigError` naming the first parameter out of its range."""
        checks = {
            "amplitude": self.amplitude >= 0, "passing_amplitude": self.passing_amplitude >= 0,
            "passing_amplitude_head_on": self.passing_amplitude_head_on >= 0,
            "head_on_deg": 0 <= self.head_on_deg <= 180,
            "sigma_min": self.sigma_min > 0, "sigma_max": self.sigma_max >= self.sigma_min,
            "side_ratio": self.side_ratio > 0, "rear_ratio": self.rear_ratio > 0,
            "passing_sigma": self.passing_sigma > 0, "passing_reach": self.passing_reach > 0,
            "body_radius": self.body_radius >= 0,
            "horizon_s": self.horizon_s >= 0, "horizon_min_weight": 0 <= self.horizon_min_weight <= 1,
            "cutoff": self.cutoff > 0, "robot_speed": self.robot_speed >= 0, "time_window_s": self.time_window_s >= 0,
            "lethal_horizon_s": self.lethal_horizon_s >= 0,
            "standing_speed": self.standing_speed > 0, "max_speed": self.max_speed >= self.standing_speed,
            "sigma_speed_gain": self.sigma_speed_gain >= 0,
        }
        for name, ok in checks.items():
            if not ok:
                raise ConfigError(f"social parameter {name}={getattr(self, name)!r} is out of range")


@numba.njit(cache=True)
def _row_span(dy: float, c: float, s: float, lo: float, hi: float, lateral: bool) -> tuple[float, float]:
    """The dx interval where ``c*dx + s*dy`` (or, if ``lateral``, ``-s*dx + c*dy``) lies in [lo, hi]."""
    a, b = (c, s * dy) if not lateral else (-s, c * dy)
    if abs(a) < 1e-12:
        return (-np.inf, np.inf) if lo <= b <= hi else (np.inf, -np.inf)
    x0, x1 = (lo - b) / a, (hi - b) / a
    return (x0, x1) if x0 <= x1 else (x1, x0)


@numba.njit(cache=True)
def _stamp_person(
    social: np.ndarray,
    origin: tuple[float, float],
    res: float,
    person: tuple[float, float, float, float],
    sigmas: tuple[float, float, float, float],
    amps: tuple[float, float, float, float, float],
    timing: tuple[float, float, float, float, float, float, float],
    box: tuple[float, float, float, float],
) -> None:
    """Max-combine one person's personal-space and passing cost into ``social`` (rows y, cols x).

    ``person`` = (px, py, cos_h, sin_h), ``sigmas`` = (front, rear, side, passing), ``amps`` = (personal, passing,
    cutoff, passing reach, passing side: 1 the person's right, -1 their left),
    ``timing`` = (segment length, horizon, min weight, time window, robot x, robot y,
    1/robot speed or 0),
    ``box`` = (u_lo, u_hi, w_lo, w_hi) the person-frame rectangle outside which the cost is below the cutoff.
    The Gaussian slides along the predicted segment ``[0, length]``; with ``1/robot speed > 0`` only the part the
    person walks within ``time_window`` of the robot's straight-line arrival time at the cell counts.
    """
    ox, oy = origin
    px, py, cos_h, sin_h = person
    s_front, s_rear, s_side, s_pass = sigmas
    amp, pass_amp, cutoff, reach, side = amps
    length, horizon, min_weight, time_window, rx, ry, inv_robot_speed = timing
    u_lo, u_hi, w_lo, w_hi = box
    inv_f, inv_r = 0.5 / (s_front * s_front), 0.5 / (s_rear * s_rear)
    inv_s, inv_p = 0.5 / (s_side * s_side), 0.5 / (s_pass * s_pass)
    e_cut = math.log((amp + pass_amp) / cutoff)  # exponents above this give costs below the cutoff
    speed = length / horizon if horizon > 0.0 else 0.0
    rows, cols = social.shape
    i0 = max(int(math.floor((py + min(u_lo * sin_h + w_lo * cos_h, u_lo * sin_h + w_hi * cos_h,
                                       u_hi * sin_h + w_lo * cos_h, u_hi * sin_h + w_hi * cos_h) - oy) / res)), 0)
    i1 = min(int(math.ceil((py + max(u_lo * sin_h + w_lo * cos_h, u_lo * sin_h + w_hi * cos_h,
                                      u_hi * sin_h + w_lo * cos_h, u_hi * sin_h + w_hi * cos_h) - oy) / res)), rows)
    for i in range(i0, i1):
        cy = oy + (i + 0.5) * res
        dy = cy - py
        a0, a1 = _row_span(dy, cos_h, sin_h, u_lo, u_hi, False)
        b0, b1 = _row_span(dy, cos_h, sin_h, w_lo, w_hi, True)
        x0, x1 = max(a0, b0), min(a1, b1)
        if x0 > x1:
            continue
        j0 = max(int(math.floor((px + x0 - ox) / res)), 0)
        j1 = min(int(math.ceil((px + x1 - ox) / res)) + 1, cols)
        for j in range(j0, j1):
            cx = ox + (j + 0.5) * res
            dx = cx - px
            u = cos_h * dx + sin_h * dy
            w = -sin_h * dx + cos_h * dy
            lo, hi = 0.0, length
            if inv_robot_speed > 0.0 and length > 0.0:
                arrival = math.sqrt((cx - rx) ** 2 + (cy - ry) ** 2) * inv_robot_speed
                lo = min(speed * max(arrival - time_window, 0.0), length)
                hi = min(speed * (arrival + time_window), length)
            s = min(max(u, lo), hi)
            du = u - s
            du2, w2 = du * du, w * w
            e_u = du2 * (inv_f if du > 0.0 else inv_r)
            e_personal = e_u + w2 * inv_s
            e_pass = e_u + w2 * inv_p if -reach < w * side < 0.0 and pass_amp > 0.0 else np.inf
            if e_personal > e_cut and e_pass > e_cut:
                continue
            c = amp * math.exp(-e_personal)
            if e_pass < e_cut:
                c += pass_amp * math.exp(-e_pass) * (1.0 - w2 / (reach * reach))
            if length > 0.0:
                c *= 1.0 - (1.0 - min_weight) * s / length
            if c > social[i, j]:
                social[i, j] = c


def add_person_cost(
    social: np.ndarray,
    origin: tuple[float, float],
    resolution: float,
    person: Person,
    params: SocialParams,
    robot_xy: tuple[float, float] | None = None,
    passing_left: bool = False,
    head_on: float = 0.0,
) -> None:
    """Write ``person``'s human-aware cost into ``social`` (float64, rows y, cols x), keeping the max per cell.

    With ``robot_xy`` (and ``params.robot_speed > 0``) the prediction is time-aware: a cell is charged for where
    the person will be when the robot, driving straight at ``robot_speed``, could get there. ``passing_left``
    puts the passing cost on the person's left instead of their right; ``head_on`` in [0, 1] (how straight the
    person meets the robot, :func:`head_on_weight`) moves its peak towards ``passing_amplitude_head_on``."""
    speed = min(person.speed, params.max_speed)
    if speed < params.standing_speed:
        cos_h, sin_h, length = 1.0, 0.0, 0.0
        s_front = s_rear = s_side = params.sigma_min
        pass_amp = 0.0
    else:
        cos_h, sin_h = person.vx / person.speed, person.vy / person.speed
        length = speed * params.horizon_s
        s_front = min(max(params.sigma_speed_gain * speed, params.sigma_min), params.sigma_max)
        s_rear, s_side = params.rear_ratio * s_front, params.side_ratio * s_front
        pass_amp = params.passing_amplitude + head_on * (params.passing_amplitude_head_on - params.passing_amplitude)
    peak = params.amplitude + pass_amp
    if peak <= params.cutoff:
        return
    k = math.sqrt(2.0 * math.log(peak / params.cutoff))  # Gaussian radius (in sigmas) where cost = cutoff
    passing = min(k * params.passing_sigma, params.passing_reach) if pass_amp > 0 else 0.0
    right, left = max(k * s_side, 0.0 if passing_left else passing), max(k * s_side, passing if passing_left else 0.0)
    rx, ry = robot_xy if robot_xy is not None else (0.0, 0.0)
    inv_speed = 1.0 / params.robot_speed if robot_xy is not None and params.robot_speed > 0 else 0.0
    _stamp_person(
        social,
        (float(origin[0]), float(origin[1])),
        float(resolution),
        (float(person.x), float(person.y), cos_h, sin_h),
        (s_front, s_rear, s_side, params.passing_sigma),
        (params.amplitude, pass_amp, params.cutoff, params.passing_reach, -1.0 if passing_left else 1.0),
        (length, params.horizon_s, params.horizon_min_weight, params.time_window_s, float(rx), float(ry), inv_speed),
        (-k * s_rear, length + k * s_front, -right, left),
    )


def head_on_weight(person: Person, way: tuple[float, float], params: SocialParams) -> float:
    """How straight ``person`` walks against the unit direction ``way``: 1 straight at it, falling linearly in the
    cosine of the angle to 0 at ``params.head_on_deg`` off it; 0 for a standing person."""
    speed = person.speed
    if speed < params.standing_speed:
        return 0.0
    c = -(person.vx * way[0] + person.vy * way[1]) / speed
    c0 = math.cos(math.radians(params.head_on_deg))
    return min(max((c - c0) / (1.0 - c0), 0.0), 1.0) if c0 < 1.0 else float(c >= 1.0)


def mark_disk(
    mask: np.ndarray, origin: tuple[float, float], resolution: float, x: float, y: float, radius: float
) -> None:
    """Set the cells of ``mask`` whose centres lie within ``radius`` of (x, y), e.g. a person's lethal core."""
    i0 = max(int(math.floor((y - radius - origin[1]) / resolution)), 0)
    i1 = min(int(math.ceil((y + radius - origin[1]) / resolution)), mask.shape[0])
    j0 = max(int(math.floor((x - radius - origin[0]) / resolution)), 0)
    j1 = min(int(math.ceil((x + radius - origin[0]) / resolution)), mask.shape[1])
    if i0 >= i1 or j0 >= j1:
        return
    cy = origin[1] + (np.arange(i0, i1) + 0.5) * resolution - y
    cx = origin[0] + (np.arange(j0, j1) + 0.5) * resolution - x
    mask[i0:i1, j0:j1] |= (cy[:, None] ** 2 + cx[None, :] ** 2) <= radius * radius
