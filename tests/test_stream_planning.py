"""The planner's stream logic without Zenoh: a plan at once for a new goal, none while the plan holds, one again
when the policy says so, a refused request answered once with invalid_request, and bad tracks counted by reason."""

from __future__ import annotations

import numpy as np

from pdnav_core.planning.grid import OccupancyGrid
from pdnav_core.planning.planner import HumanAwarePlanner
from pdnav_core.schema import Goal, RobotPose, Track, Tracks
from pdnav_core.stream.planning import LivePlanner, people


def _planner() -> LivePlanner:
    grid = OccupancyGrid(np.zeros((100, 100), np.int8), 0.1)  # 10 m x 10 m, free
    return LivePlanner(HumanAwarePlanner(grid), (1.0, 1.0, 0.0))


def test_a_new_goal_is_planned_at_once_and_a_plan_that_holds_is_kept() -> None:
    live = _planner()
    assert live.tick(now=0.0) is None and live.plan is None  # no goal yet
    live.on_goal(Goal(0.0, 8.0, 8.0))
    out = live.tick(now=0.1)
    assert out is not None and out.error is None and out.seconds >= 0.0
    assert out.plan.status == "ok" and out.plan.reason == "goal changed" and live.plan is out.plan
    np.testing.assert_allclose(out.plan.waypoints[[0, -1]], [[1.0, 1.0], [8.0, 8.0]], atol=0.1)
    assert out.plan.tracks_stamp == 0.1  # no tracks yet: stamped now
    assert live.tick(now=0.2) is None  # nothing changed: the plan holds
    live.on_tracks(Tracks(0.25, "cam0", 1, []))
    assert live.tick(now=0.3) is None
    later = live.tick(now=0.1 + live.policy.params.max_age_s + 0.1)
    assert later is not None and later.plan.tracks_stamp == 0.25  # too old: planned again, with the tracks' time


def test_a_refused_request_is_answered_once_and_a_new_goal_plans_again() -> None:
    live = _planner()
    live.on_goal(Goal(0.0, 1e308, -1e308))
    out = live.tick(now=1.0)
    assert out is not None and out.error is not None and out.plan.status == "invalid_request"
    assert out.plan.waypoints.shape == (0, 2) and live.tick(now=2.0) is None  # not retried every tick
    live.on_pose(RobotPose(2.0, 2.0, 2.0, 0.0))
    live.on_goal(Goal(2.0, 5.0, 5.0))
    again = live.tick(now=3.0)
    assert again is not None and again.plan.status == "ok"
    np.testing.assert_allclose(again.plan.waypoints[0], [2.0, 2.0], atol=0.1)


def test_absurd_tracks_are_counted_by_reason() -> None:
    live = _planner()
    msg = Tracks(1.0, "cam0", 1, [Track(1, 1e308, -1e308, 0.0, 0.0, np.eye(2)),
                                  Track(2, 3.0, 3.0, 1e300, 0.0, np.eye(2)), Track(3, 4.0, 4.0, 0.5, 0.0, np.eye(2))])
    assert live.on_tracks(msg) == {"track_out_of_bounds": 1, "track_too_fast": 1}
    assert [p.id for p in people(msg)] == [1, 2, 3] and people(None) == []
