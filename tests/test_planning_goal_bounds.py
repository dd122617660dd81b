"""Huge but finite numbers in planner input (issue 11, item 4): a goal such as (1e308, -1e308) or a pose that
far away is answered with ``invalid_request`` like any goal off the map (not an overflow on every tick), the
stale plan stops going out, tracks with absurd positions or speeds are left out or kept as standing, and valid
goals still get correct plans afterwards, in the core and through a real planner process."""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest

from pdnav_core.errors import InputError
from pdnav_core.planning import HumanAwarePlanner, OccupancyGrid, Person
from pdnav_core.planning.planner import MAX_COORD_M, usable_person
from pdnav_core.planning.replan import ReplanPolicy
from pdnav_core.planning.scenarios import walled_room
from pdnav_core.schema import Goal, Plan, RobotPose, Track, Tracks

HUGE = [(1e308, -1e308), (-1e308, 1e308), (1.7976931348623157e308, 1.7976931348623157e308), (1e20, 3.0),
        (5.0, -1e300), (4e6, 3.0)]


@pytest.fixture(scope="module")
def room() -> OccupancyGrid:
    return walled_room(10.0, 6.0)


@pytest.fixture(scope="module")
def planner(room: OccupancyGrid) -> HumanAwarePlanner:
    return HumanAwarePlanner(room)


def test_grid_contains_is_false_for_huge_points_and_unchanged_at_the_edges(room: OccupancyGrid) -> None:
    for x, y in HUGE + [(float("nan"), 1.0), (1.0, float("inf"))]:
        assert not room.contains(x, y)
    w, h = room.size_m
    assert room.contains(0.0, 0.0) and room.contains(w - 1e-9, h - 1e-9)
    assert not room.contains(w, 1.0) and not room.contains(1.0, h) and not room.contains(-1e-9, 1.0)


@pytest.mark.parametrize("point", HUGE, ids=lambda p: f"{p[0]:g},{p[1]:g}")
def test_a_huge_goal_or_start_is_off_the_map(planner: HumanAwarePlanner, point: tuple[float, float]) -> None:
    with pytest.raises(InputError, match=r"goal \(.*\) is outside the map") as err:
        planner.plan((1.0, 1.0, 0.0), point)
    assert len(str(err.value)) < 150  # the number is printed short, not as 309 digits
    with pytest.raises(InputError, match=r"start \(.*\) is outside the map"):
        planner.plan((*point, 0.0), (9.0, 5.0))
    after = planner.plan((1.0, 1.0, 0.0), (9.0, 5.0))  # the planner is unharmed
    assert after.ok and after.waypoints[0].tolist() == [1.0, 1.0] and after.waypoints[-1].tolist() == [9.0, 5.0]


def test_tracks_with_absurd_positions_are_left_out(planner: HumanAwarePlanner) -> None:
    real = Person(5.0, 3.2, 0.0, 0.0, id=1)
    alone = planner.plan((1.0, 3.0, 0.0), (9.0, 3.0), [real])
    for far in (Person(1e308, -1e308, 0.0, 0.0, 2), Person(3.0, 1e20, 0.1, 0.0, 3),
                Person(MAX_COORD_M * 1.01, 0.0, 0.0, 0.0, 4)):
        got = planner.plan((1.0, 3.0, 0.0), (9.0, 3.0), [real, far])
        assert got.ok and got.rejected_people == 1 and got.people == (real,)
        assert np.array_equal(got.waypoints, alone.waypoints)


def test_a_track_with_an_absurd_speed_stays_an_obstacle_where_it_is(planner: HumanAwarePlanner) -> None:
    fast = Person(5.0, 3.0, 1e308, -1e308, id=5)
    assert usable_person(fast) == (Person(5.0, 3.0, 0.0, 0.0, 5), "track_too_fast")
    assert usable_person(Person(5.0, 3.0, 1.2, 0.0, 6)) == (Person(5.0, 3.0, 1.2, 0.0, 6), "")
    assert usable_person(Person(1e308, 3.0)) == (None, "track_out_of_bounds")
    got = planner.plan((1.0, 3.0, 0.0), (9.0, 3.0), [fast])
    standing = planner.plan((1.0, 3.0, 0.0), (9.0, 3.0), [Person(5.0, 3.0, 0.0, 0.0, 5)])
    assert got.ok and got.rejected_people == 0
    assert np.array_equal(got.waypoints, standing.waypoints)
    assert np.abs(got.waypoints[:, 1] - 3.0).max() > 0.5  # it goes round the person


def test_replan_policy_is_steady_with_a_fast_track_and_replans_for_a_huge_pose(planner: HumanAwarePlanner) -> None:
    fast = [Person(5.0, 4.5, 1e308, 0.0, id=5)]
    policy = ReplanPolicy()
    policy.accept(planner.plan((1.0, 1.0, 0.0), (9.0, 1.0), fast), now=0.0)
    for now in (0.1, 0.5, 1.0):  # the same tracks: no replan at every tick
        assert policy.should_replan((1.0, 1.0, 0.0), fast, now) == (False, "")
    assert policy.should_replan((1e308, 1e308, 0.0), fast, 0.2) == (True, "robot pose far off the map")


# ----------------------------------------------------------------------------------- the planner process
def test_planner_process_answers_a_huge_goal_and_pose_and_plans_again(tmp_path: Path) -> None:
    from helpers import wait_until
    from pdnav.launch import Launcher
    from pdnav.pipeline import DEMO_MAP
    from pdnav.probe import Probe

    site = f"gb{os.getpid()}"
    start, goal = (-2.5, -5.0), (8.0, 12.0)
    with Launcher(tmp_path / "logs", site=site) as launcher:
        keys = launcher.keys
        launcher.start("planner", ["--map", str(DEMO_MAP), f"--start={start[0]},{start[1]},0"])
        probe = Probe(launcher.endpoint, site)
        plans: list[tuple[float, Plan]] = []
        launcher.session.declare_subscriber(keys.plan, lambda s: plans.append((time.time(), Plan.decode(
            s.payload.to_bytes()))))
        pubs = {k: launcher.session.declare_publisher(k) for k in (keys.goal, keys.pose, keys.tracks)}

        def plan_for(target: tuple[float, float], status: str, since: float) -> Plan | None:
            return next((p for t, p in plans if t > since and p.status == status and
                         tuple(p.goal[0]) == target), None)

        def send_goal(target: tuple[float, float], status: str) -> Plan:
            t0 = time.time()
            pubs[keys.goal].put(Goal(t0, *target).encode())
            assert wait_until(lambda: plan_for(target, status, t0) is not None, 15), (target, plans[-3:])
            return plan_for(target, status, t0)

        def check_ok(plan: Plan) -> None:
            assert plan.status == "ok" and len(plan.waypoints) >= 2
            assert np.allclose(plan.waypoints[0], start) and np.allclose(plan.waypoints[-1], goal)

        try:
            launcher.wait_alive(["planner"])
            check_ok(send_goal(goal, "ok"))
            bad = send_goal((1e308, -1e308), "invalid_request")
            assert "outside the map" in bad.reason and len(bad.reason) < 150
            answered = time.time()
            time.sleep(2.5)  # the plan is re-sent every second: the stale ok plan must not come back
            later = [p for t, p in plans if t > answered]
            assert later and all(p.status == "invalid_request" for p in later), [p.status for p in later]

            tracks = Tracks(time.time(), "cam0", 1, [Track(1, 1e308, -1e308, 0.0, 0.0, np.eye(2)),
                                                      Track(2, 30.0, 30.0, 1e300, 0.0, np.eye(2))])
            pubs[keys.tracks].put(tracks.encode())
            check_ok(send_goal(goal, "ok"))  # a valid goal after the huge one: a correct plan

            t0 = time.time()
            pubs[keys.pose].put(RobotPose(t0, 1e308, 1e308, 0.0).encode())
            assert wait_until(lambda: any(t > t0 and p.status == "invalid_request" and "start" in p.reason
                                          for t, p in plans), 15), plans[-3:]
            pubs[keys.pose].put(RobotPose(time.time(), *start, 0.0).encode())
            check_ok(send_goal(goal, "ok"))

            def errors() -> dict:
                with probe.lock:
                    return next((dict(s.errors) for (svc, _), s in probe.stats.items() if svc == "planner"), {})

            assert wait_until(lambda: errors().get("plan_request", 0) >= 2, 5), errors()
            assert errors().get("track_out_of_bounds") == 1 and errors().get("track_too_fast") == 1, errors()
            assert "internal" not in errors(), errors()
        finally:
            probe.close()
        assert launcher.procs["planner"].poll() is None, "the planner died"
        assert launcher.stop("planner") == 0
