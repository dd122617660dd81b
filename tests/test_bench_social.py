"""``pdnav bench social``: scenes, the social-force crowd with the robot in it, tracker noise and the metrics."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from pdnav_core.bench.social import (
    BODY_A, BODY_B, DOOR_X_M, PARKED, SCENES, SPAWN_CLEAR_M, Crowd, Perception, Scene, TrackerNoise, aggregate,
    bench_social, body_force, head_on_passes, make_scene, run_episode, wall_force, wilson,
)
from pdnav_core.errors import ConfigError


def _scene(size, start, goal, peds, routes, non_yielding, walls=()) -> Scene:
    return Scene("test", size, list(walls), start, goal, np.array(peds, dtype=float).reshape(-1, 4), routes, [],
                 np.array(non_yielding, dtype=bool), max_time_s=20.0)


def _narrow(non_yielding: bool) -> Scene:
    """A 1 m corridor: the robot's centre keeps 0.25-0.75 m and a person's 0.3-0.7 m from a wall, less than the
    0.55 m of contact apart, and backing out (0.3 m/s) is slower than the walker (1.2 m/s): no way to pass."""
    return _scene((10.0, 1.0), (1.0, 0.5, 0.0), (9.0, 0.5), [[6.0, 0.5, -1.2, 0.0]], [[(0.3, 0.5)]],
                  [non_yielding])


def test_known_collision_non_yielding_person_in_a_narrow_corridor():
    e = run_episode(_narrow(True), "pdnav_perfect", 0)
    assert e.collisions == 1
    assert e.min_distance < 0
    assert e.intrusion_0_5m > 0
    assert aggregate([e])["collisions"] == 1


def _closest_to_standing_robot(non_yielding: bool) -> float:
    """Closest centre distance of a walker heading straight at a robot standing in a 4 m wide room."""
    sc = _scene((10.0, 4.0), (3.0, 2.0, 0.0), (9.0, 2.0), [[6.0, 2.0, -1.2, 0.0]], [[(0.3, 2.0)]], [non_yielding])
    crowd, closest = Crowd(sc, 0.1), math.inf
    for _ in range(60):
        crowd.step(np.array(sc.start), np.zeros(2))
        closest = min(closest, float(np.hypot(*(crowd.positions()[0, :2] - sc.start[:2]))))
    return closest


def test_yielding_person_reacts_to_the_robot():
    """A yielding walker steps round a standing robot clear of its body (contact: 0.55 m between centres; without
    the body force pysocialforce's walker passed at 0.41 m), a non-yielding one walks through it."""
    hard, soft = _closest_to_standing_robot(True), _closest_to_standing_robot(False)
    assert hard < 0.1 and 0.6 < soft < 0.8


def test_body_force_pushes_bodies_apart_and_respects_who_feels_whom():
    pos = np.array([[0.0, 0.0], [0.6, 0.0], [0.0, 5.0]])
    radii = np.array([0.3, 0.3, 0.25])
    feels = ~np.eye(3, dtype=bool)
    f = body_force(pos, radii, feels)
    assert f[0] == pytest.approx([-BODY_A, 0.0]) and f[1] == pytest.approx([BODY_A, 0.0])  # at contact: A, apart
    assert np.abs(f[2]).max() < 1e-9  # 4.45 m from anyone's body edge: nothing
    gap = body_force(np.array([[0.0, 0.0], [0.76, 0.0]]), radii[:2], feels[:2, :2])
    assert gap[0, 0] == pytest.approx(-BODY_A * math.exp(-0.16 / BODY_B))  # decays with range B
    feels[0, 1] = False  # 0 ignores 1 (a non-yielding person and the robot), 1 still feels 0
    f = body_force(pos, radii, feels)
    assert f[0] == pytest.approx([0.0, 0.0]) and f[1] == pytest.approx([BODY_A, 0.0])
    same = body_force(np.zeros((2, 2)), radii[:2], feels[:2, :2])
    assert np.isfinite(same).all() and not same.any()  # coincident centres: no direction, no force


def test_wall_force_is_bit_identical_to_pysocialforces():
    """The batched wall force equals pysocialforce's ObstacleForce exactly (not approximately: the bench's
    trajectories must not change) for agents anywhere in every scene type: against walls, on a wall sample point,
    around the 3.35 m cut-off and far away (the parked position of walkers who left)."""
    rng = np.random.default_rng(11)
    checked = 0
    for kind in SCENES:
        crowd = Crowd(make_scene(kind, rng), 0.1)
        lib = crowd.sim.forces[crowd.wall_index]
        st = crowd.sim.peds.state
        n, pts = len(st), crowd.wall_points
        cut = crowd.wall_params[0] + crowd.wall_params[1]  # agent radius + threshold
        for trial in range(40):
            w = pts[rng.integers(len(pts), size=n)]
            offset = rng.normal(size=(n, 2))
            offset /= np.linalg.norm(offset, axis=1, keepdims=True)
            if trial % 4 == 0:
                st[:, :2] = rng.uniform((0, 0), crowd.scene.size, size=(n, 2))
            elif trial % 4 == 1:
                st[:, :2] = w + offset * rng.uniform(0.0, 1.0, size=(n, 1))
            elif trial % 4 == 2:
                st[:, :2] = w + offset * (cut + rng.uniform(-1e-6, 1e-6, size=(n, 1)))
            else:
                st[:, :2] = w
                st[-1, :2] = 1e4
            fast = wall_force(crowd.sim.peds.pos(), pts, *crowd.wall_params)
            np.testing.assert_array_equal(fast, lib.get_force())
            checked += int((fast != 0).any(axis=1).sum())
    assert checked > 1000  # most agents were in some wall's range


def test_walkers_keep_their_bodies_apart():
    """Two walkers head-on in a 2 m corridor at 1.2 m/s with 0.2 m of lateral offset pass each other with their
    bodies (0.3 m each) at most touching; pysocialforce alone let their centres come within 0.10 m."""
    sc = _scene((12.0, 2.0), (0.5, 0.4, 0.0), (1.0, 0.4), [[3.0, 1.1, 1.2, 0.0], [9.0, 0.9, -1.2, 0.0]],
                [[(11.7, 1.1)], [(0.3, 0.9)]], [False, False])
    crowd, closest = Crowd(sc, 0.1), math.inf
    for _ in range(60):
        crowd.step(np.array([-50.0, -50.0, 0.0]), np.zeros(2))
        p = crowd.positions()
        if (p[:, 0] < 1000).all():
            closest = min(closest, float(np.hypot(*(p[0, :2] - p[1, :2]))))
    assert 0.55 < closest < 1.2


def test_known_clean_pass_person_far_from_the_path():
    sc = _scene((14.0, 10.0), (1.0, 5.0, 0.0), (13.0, 5.0), [[3.0, 9.0, 1.0, 0.0]], [[(11.0, 9.0)]], [False])
    e = run_episode(sc, "pdnav", 0)
    empty = run_episode(sc, "pdnav", 0, people=False)
    assert e.reached and e.collisions == 0
    assert e.intrusion_0_5m == 0 and e.intrusion_1_2m == 0
    assert e.min_distance > 3.0
    assert e.time_s == pytest.approx(empty.time_s, abs=1.0)
    assert e.replans_per_s > 0 and e.plan_ms


def test_head_on_side_sign():
    """A robot walking +x passes a person walking -x; above them (y > 0) is the person's RIGHT."""
    t = np.arange(0, 6, 0.1)
    for offset, left in ((-1.0, 1), (1.0, 0)):
        robot = np.stack([-3 + 1.0 * t, np.full_like(t, offset), np.zeros_like(t)], axis=1)
        person = np.stack([3 - 1.0 * t, np.zeros_like(t), np.full_like(t, -1.0), np.zeros_like(t)], axis=1)
        assert head_on_passes(robot, person[:, None, :], 0.1) == (1, left)
    # a person walking the same way is no head-on encounter
    same = np.stack([-3 + 1.0 * t, np.zeros_like(t), np.ones_like(t), np.zeros_like(t)], axis=1)
    robot = np.stack([-3 + 1.0 * t, np.full_like(t, 1.0), np.zeros_like(t)], axis=1)
    assert head_on_passes(robot, same[:, None, :], 0.1) == (0, 0)


def test_perception_noise_statistics_and_dropouts():
    noise = TrackerNoise(pos_sigma=0.2, vel_sigma=0.1, dropout_rate=1.0, dropout_mean_s=0.5, latency_s=0.3)
    p = Perception(50, noise, 0.1, np.random.default_rng(0))
    truth = [np.zeros((50, 4)) + k for k in range(400)]
    errors, seen = [], []
    for k in range(4, 400):
        tracks = p.observe(truth[: k + 1])
        seen.append(len(tracks) / 50)
        errors += [(tr.x - (k - 3), tr.vx - (k - 3)) for tr in tracks]  # 3 ticks = 0.3 s old
    e = np.array(errors)
    assert abs(e[:, 0].std() - 0.2) < 0.03 and abs(e[:, 1].std() - 0.1) < 0.015
    assert abs(e[:, 0].mean()) < 0.05
    # stationary visible share of the two-state chain: 1 / (1 + rate * mean_duration)
    assert np.mean(seen) == pytest.approx(1 / (1 + 1.0 * 0.5), abs=0.06)
    perfect = Perception(2, TrackerNoise(perfect=True), 0.1, np.random.default_rng(0))
    assert [(q.x, q.vx) for q in perfect.observe([t[:2] for t in truth[:5]])] == [(4.0, 4.0), (4.0, 4.0)]
    with pytest.raises(ConfigError):
        TrackerNoise(tau_s=0).validate()


def test_scenes_are_valid_and_walkers_move():
    rng = np.random.default_rng(3)
    for kind in SCENES:
        sc = make_scene(kind, rng)
        assert 5 <= len(sc.peds) <= 25
        assert np.linalg.norm(sc.peds[:, :2] - np.array(sc.start[:2]), axis=1).min() >= SPAWN_CLEAR_M
        grid = sc.grid()
        assert not grid.obstacle[grid.world_to_cell(*sc.start[:2])]
        assert not grid.obstacle[grid.world_to_cell(*sc.goal)]
        crowd = Crowd(sc, 0.1)
        before = crowd.positions()
        for _ in range(20):
            crowd.step(np.array(sc.start), np.zeros(2))
        moved = np.linalg.norm(crowd.positions()[:, :2] - before[:, :2], axis=1)
        walking = np.array([bool(r) for r in sc.routes])
        assert (moved[walking] > 0.5).mean() > 0.8
        if (~walking).any():  # standing groups stay
            assert moved[~walking].max() < 0.05
    with pytest.raises(ConfigError):
        make_scene("mall", rng)


def test_wilson_interval_and_aggregate():
    lo, hi = wilson(10, 10)
    assert hi == pytest.approx(1.0) and 0.6 < lo < 0.75
    assert wilson(0, 0) is None
    t = np.arange(0, 6, 0.1)
    robot = np.stack([-3 + t, np.full_like(t, -1.0), np.zeros_like(t)], axis=1)
    person = np.stack([3 - t, np.zeros_like(t), -np.ones_like(t), np.zeros_like(t)], axis=1)[:, None, :]
    from pdnav_core.bench.social import _figures

    e = _figures("hall", "pdnav", robot, person, True, 5.9, [1.0, 2.0], 0.1, 0.55)
    assert e.collisions == 0 and e.min_distance == pytest.approx(1.0 - 0.55, abs=1e-6)
    assert e.head_on == 1 and e.left_passes == 1 and e.jerk == pytest.approx(0.0, abs=1e-6)
    agg = aggregate([e, e])
    assert agg["episodes"] == 2 and agg["success_rate"] == 1.0 and agg["left_pass_rate"] == 1.0
    assert agg["intrusion_0_5m"] == pytest.approx(e.intrusion_0_5m, abs=1e-4) and 0 < e.intrusion_0_5m < 1


def test_bench_rejects_bad_input():
    with pytest.raises(ConfigError):
        bench_social(0)
    with pytest.raises(ConfigError):
        bench_social(1, planners=("dwa",))


def test_cli_smoke_json_line(tmp_path):
    """One episode of each scene type, three planners, one JSON line with the agreed keys, results and plot."""
    png = tmp_path / "social.png"
    out = subprocess.run([sys.executable, "-m", "pdnav.cli.main", "bench", "social", "--episodes", "4",
                          "--results", str(tmp_path), "--plot", str(png)],
                         capture_output=True, text=True, timeout=400, check=True)
    s = json.loads(out.stdout.strip().splitlines()[-1])
    assert s["episodes"] == 4
    for name in ("pdnav", "pdnav_perfect", "no_social"):
        f = s[name]
        assert f["episodes"] == 4
        for key in ("success_rate", "collisions", "intrusion_0_5m", "intrusion_1_2m", "min_distance",
                    "time_ratio", "path_ratio", "left_pass_rate"):
            assert key in f
        assert 0 <= f["success_rate"] <= 1 and 0 <= f["intrusion_0_5m"] <= f["intrusion_1_2m"] <= 1
        assert f["time_ratio"] is None or f["time_ratio"] >= 0.9
        assert math.isfinite(f["min_distance"])
    assert png.stat().st_size > 10_000
    assert json.loads((tmp_path / "social.json").read_text())
    assert not (tmp_path / "file.log").exists()


def test_robot_in_a_wall_fails_the_episode():
    sc = _scene((10.0, 4.0), (5.0, 2.0, 0.0), (9.0, 2.0), [[2.0, 1.0, 1.0, 0.0]], [[(8.0, 1.0)]], [False],
                walls=[(4.5, 1.5, 5.5, 2.5)])
    e = run_episode(sc, "pdnav", 0)
    assert e.wall_hit and not e.reached
    assert aggregate([e])["wall_hits"] == 1 and aggregate([e])["success_rate"] == 0.0


def test_walkers_leave_the_scene_at_their_destination():
    sc = _scene((10.0, 4.0), (1.0, 2.0, 0.0), (9.0, 2.0), [[5.0, 1.0, 1.2, 0.0]], [[(8.0, 1.0)]], [False])
    crowd = Crowd(sc, 0.1)
    p = Perception(1, TrackerNoise(perfect=True), 0.1, np.random.default_rng(0))
    history = []
    for _ in range(60):
        crowd.step(np.array(sc.start), np.zeros(2))
        history.append(crowd.positions())
    assert history[-1][0, 0] > 1000 and p.observe(history) == []
    assert len(p.observe(history[:5])) == 1


def test_doorway_walkers_get_through_the_door():
    """Every walker of small doorway crowds (no robot) is through the door within 30 s (with the door as the one
    waypoint, walkers stood pinned against the wall beside it or nose to nose in it)."""
    rng = np.random.default_rng(3)
    for _ in range(4):
        sc = make_scene("doorway", rng, n_people=8)
        crowd = Crowd(sc, 0.1)
        side = np.sign(sc.peds[:, 0] - DOOR_X_M)
        for _ in range(300):
            crowd.step(np.array([-100.0, -100.0, 0.0]), np.zeros(2))  # the robot far outside the scene
        pos = crowd.positions()
        left_behind = (pos[:, 0] < PARKED / 2) & (np.sign(pos[:, 0] - DOOR_X_M) == side)
        assert not left_behind.any(), pos[left_behind]


def test_collisions_with_a_standing_robot_are_counted_apart():
    """A person walking into a robot that stands is a collision, counted once, and also as 'standing'."""
    from pdnav_core.bench.social import _figures

    t = np.arange(0, 6, 0.1)
    person = np.stack([3 - t, np.zeros_like(t), -np.ones_like(t), np.zeros_like(t)], axis=1)[:, None, :]
    standing = np.zeros((len(t), 3))
    driving = np.stack([-3 + t, np.zeros_like(t), np.zeros_like(t)], axis=1)
    e = _figures("hall", "pdnav", standing, person, False, 5.9, [], 0.1, 0.55)
    assert (e.collisions, e.collisions_standing) == (1, 1)
    e = _figures("hall", "pdnav", driving, person, False, 5.9, [], 0.1, 0.55)
    assert (e.collisions, e.collisions_standing) == (1, 0)
    assert aggregate([e, e])["collisions_standing"] == 0


def test_pedestrian_contacts_count_touching_pairs_once():
    """The crowd's own contacts: a pair coming within 0.5 m (centres; bodies 0.3 m) touches, counted once however
    long; a walker 0.7 m away, a pair drawn overlapping that never separates and the parked ones (left the
    scene) do not count; an overlapping pair that separates and touches again does."""
    from pdnav_core.bench.social import _figures, pedestrian_contacts

    t = np.arange(0, 4, 0.1)
    a = np.stack([t, np.zeros_like(t), np.ones_like(t), np.zeros_like(t)], axis=1)
    b = a + np.stack([np.zeros_like(t), np.where(t < 1, 1.0, 0.5), 0 * t, 0 * t], axis=1)  # comes to 0.5 m at 1 s
    c = a + [0.0, -0.7, 0.0, 0.0]
    parked = np.tile([[PARKED, PARKED, 0.0, 0.0], [PARKED + 10, PARKED, 0.0, 0.0]], (len(t), 1, 1))
    people = np.concatenate([np.stack([a, b, c], axis=1), parked], axis=1)
    assert pedestrian_contacts(people) == 1
    assert pedestrian_contacts(people[:, [0, 2, 3, 4]]) == 0
    spawned = np.stack([a, a + [0.0, 0.4, 0.0, 0.0]], axis=1)  # overlapping from the first step on
    assert pedestrian_contacts(spawned) == 0
    apart = np.where((t > 1) & (t < 2), 1.0, 0.4)
    again = np.stack([a, a + np.stack([0 * t, apart, 0 * t, 0 * t], axis=1)], axis=1)
    assert pedestrian_contacts(again) == 1
    e = _figures("hall", "pdnav", np.tile([[0.0, 5.0, 0.0]], (len(t), 1)), people, False, 3.9, [], 0.1, 0.55)
    assert e.pedestrian_contacts == 1 and e.collisions == 0
    assert aggregate([e, e])["pedestrian_contacts_per_pedestrian"] == pytest.approx(2 * 2 / 10)
