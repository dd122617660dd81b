"""The speed-and-separation safety layer: follows when clear, slows, stops, evades, coasts dropped tracks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pdnav_core.errors import ConfigError
from pdnav_core.planning.grid import OccupancyGrid
from pdnav_core.planning.safety import SafetyLayer, SafetyParams, rollout
from pdnav_core.planning.social import Person

DT = 0.1


def _open(size=(20.0, 10.0)) -> OccupancyGrid:
    occ = np.zeros((round(size[1] / 0.1), round(size[0] / 0.1)), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    return OccupancyGrid.from_array(occ, 0.1)


def _layer(grid: OccupancyGrid | None = None, **kw) -> SafetyLayer:
    return SafetyLayer(grid or _open(), 0.25, 1.0, 1.5, SafetyParams(**kw))


def _drive(layer: SafetyLayer, pose, command, person: Person, seconds: float):
    """Closed loop: the follower always asks for ``command``; the person walks on at constant velocity and
    ignores the robot. Returns the smallest clearance and the modes used."""
    pose = np.array(pose, dtype=float)
    q = np.array([person.x, person.y, person.vx, person.vy])
    clear, modes = math.inf, set()
    for k in range(int(seconds / DT)):
        tracks = [Person(*q, id=1)]
        v, w, mode = layer.command(pose, *command, tracks, k * DT)
        modes.add(mode)
        pose = pose + np.array([v * math.cos(pose[2]) * DT, v * math.sin(pose[2]) * DT, w * DT])
        q[:2] += q[2:] * DT
        clear = min(clear, float(np.hypot(*(pose[:2] - q[:2]))) - 0.55)
    return clear, modes, pose


def test_rollout_is_the_simulators_euler_step():
    pose = np.array([1.0, 2.0, 0.3])
    out = rollout(pose, np.array([[0.8, 0.5]]), 3, DT)[0]
    p = pose.copy()
    for k in range(3):
        p = p + np.array([0.8 * math.cos(p[2]) * DT, 0.8 * math.sin(p[2]) * DT, 0.5 * DT])
        assert out[k] == pytest.approx(p[:2])


def test_clear_scene_keeps_the_followers_command():
    layer = _layer()
    far = [Person(15.0, 8.0, -1.0, 0.0, id=1)]
    assert layer.command(np.array([2.0, 5.0, 0.0]), 0.9, 0.2, far, 0.0) == (0.9, 0.2, "follow")


def test_person_crossing_ahead_slows_or_stops_the_robot_and_it_never_touches():
    """Someone crosses 2 m ahead of a robot driving at 1 m/s: it gives way, then goes on."""
    layer = _layer()
    crossing = Person(4.0, 2.0, 0.0, 1.2, id=1)
    clear, modes, pose = _drive(layer, (2.0, 5.0, 0.0), (1.0, 0.0), crossing, 8.0)
    assert clear > 0.1
    assert modes & {"slow", "stop"}
    assert pose[0] > 8.0  # it went on once the person had passed


def test_non_yielding_walker_into_a_stopped_robot_is_evaded():
    """A person walks straight at a robot that wants to stand still: standing would be a collision."""
    layer = _layer()
    walker = Person(8.0, 5.0, -1.3, 0.0, id=1)
    clear, modes, _ = _drive(layer, (3.0, 5.0, 0.0), (0.0, 0.0), walker, 8.0)
    assert "evade" in modes
    assert clear > 0.0
    unsafe, _, _ = _drive(_layer(evade_horizon_s=0.1, stop_horizon_s=0.1, margin_m=0.0, margin_growth=0.0),
                          (3.0, 5.0, 0.0), (0.0, 0.0), walker, 8.0)
    assert unsafe < 0  # the same walk without the layer's look-ahead is a collision


def test_evasion_stays_out_of_walls():
    """In a 1.6 m corridor a walker on the centre line cannot be passed: the robot makes for the side, as far
    as the wall allows and never into it."""
    occ = np.zeros((16, 200), dtype=bool)
    occ[0, :] = occ[-1, :] = True
    grid = OccupancyGrid.from_array(occ, 0.1)
    layer = SafetyLayer(grid, 0.25, 1.0, 1.5)
    pose = np.array([5.0, 0.8, 0.0])
    for k in range(25):
        v, w, mode = layer.command(pose, 0.0, 0.0, [Person(9.0 - 1.3 * k * DT, 0.8, -1.3, 0.0, id=1)], k * DT)
        pose = pose + np.array([v * math.cos(pose[2]) * DT, v * math.sin(pose[2]) * DT, w * DT])
        assert not layer.blocked[grid.world_to_cell(pose[0], pose[1])]
    assert abs(pose[1] - 0.8) > 0.3  # it moved out of the centre line


def test_follower_may_not_drive_into_a_wall():
    """A follower steering into the wall from 0.2 m (inside the inflated band, as after an evasion at a door) is
    slowed and stopped short of it; along the wall its command is kept."""
    grid = _open()
    layer = SafetyLayer(grid, 0.25, 1.0, 1.5)
    pose = np.array([19.7, 5.0, 0.0])  # the border wall starts at x = 19.9
    for k in range(30):
        v, w, _ = layer.command(pose, 0.5, 0.3, [], k * DT)
        pose = pose + np.array([v * math.cos(pose[2]) * DT, v * math.sin(pose[2]) * DT, w * DT])
        assert not grid.obstacle[grid.world_to_cell(pose[0], pose[1])]
    assert layer.command(pose, 0.5, 0.3, [], 3.0)[0] < 0.1
    assert layer.command(np.array([19.7, 5.0, math.pi / 2]), 0.5, 0.0, [], 0.0) == (0.5, 0.0, "follow")


def test_dropped_track_is_coasted_then_forgotten():
    layer = _layer(memory_s=1.0)
    seen = layer.people_now([Person(5.0, 5.0, 1.0, 0.0, id=7)], 0.0, 0.2)
    assert seen[0, :2] == pytest.approx([5.2, 5.0])  # brought forward by its age
    coasted = layer.people_now([], 0.5, 0.2)
    assert coasted[0, :2] == pytest.approx([5.7, 5.0])
    assert len(layer.people_now([], 1.3, 0.2)) == 0


def test_bad_parameters_are_refused():
    with pytest.raises(ConfigError, match="margin_m"):
        SafetyParams(margin_m=-1).validate()
    with pytest.raises(ConfigError, match="max_speed"):
        SafetyLayer(_open(), 0.25, 0.0, 1.5)


def _boxed_in(brake_decel: float) -> tuple[float, float]:
    """A non-yielding walker heads at the robot, a person stands 0.17 m (clearance) ahead-right of it. Returns the
    largest excess of the robot's speed towards the standing person over the braking envelope (a = 0.5 m/s^2,
    standoff 0.1 m) and the smallest clearance to them."""
    layer = _layer(brake_decel=brake_decel)
    pose, walker, still = np.array([5.0, 5.0, 0.0]), np.array([9.0, 5.0, -1.3, 0.0]), np.array([5.6, 4.6])
    excess, clear = -math.inf, math.inf
    for k in range(40):
        v, w, _ = layer.command(pose, 0.0, 0.0, [Person(*walker, id=1), Person(*still, id=2)], k * DT)
        rel = still - pose[:2]
        dist = float(np.hypot(*rel))
        towards = v * (math.cos(pose[2] + w * DT) * rel[0] + math.sin(pose[2] + w * DT) * rel[1]) / dist
        excess = max(excess, towards - math.sqrt(2 * 0.5 * max(dist - 0.55 - 0.1, 0.0)))
        pose = pose + np.array([v * math.cos(pose[2]) * DT, v * math.sin(pose[2]) * DT, w * DT])
        walker[:2] += walker[2:] * DT
        clear = min(clear, float(np.hypot(*(pose[:2] - still))) - 0.55)
    return excess, clear


def test_braking_envelope_bounds_the_speed_towards_people():
    """Evading a walker, the robot may not drive at a person nearby faster than it could brake before them:
    with the envelope it keeps clear of the standing person, without it the evasion touches them."""
    excess, clear = _boxed_in(0.5)
    assert excess <= 1e-6 and clear > 0.05
    excess_off, clear_off = _boxed_in(0.0)
    assert excess_off > 0.3 and clear_off < 0.0
