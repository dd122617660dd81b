"""Closed-loop scenarios: the paper's two experiments, a head-on corridor encounter and a crossing; CLI smoke tests."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pdnav.cli.main import main
from pdnav.cli.planning import SCENARIO_NAMES
from pdnav_core.planning.scenarios import SCENARIOS, get_scenario
from pdnav_core.planning.sim import SimResult, simulate

#: body radius 0.3 m + robot radius 0.25 m + 0.45 m, the inner edge of Hall's personal zone
PERSONAL_CLEARANCE_M = 1.0


@pytest.fixture(scope="module")
def runs() -> dict[str, SimResult]:
    return {name: simulate(factory()) for name, factory in SCENARIOS.items()}


def _common(result: SimResult) -> None:
    assert result.reached, f"{result.scenario.name}: goal not reached"
    assert result.collisions == 0
    assert result.length_ratio < 1.3


def test_experiment1_standing_people_keep_personal_space(runs: dict[str, SimResult]) -> None:
    result = runs["standing"]
    _common(result)
    for p in result.passes:
        assert p.min_distance_m >= PERSONAL_CLEARANCE_M, f"person {p.person_id} at {p.min_distance_m:.2f} m"
        assert p.on_left is None  # standing people have no passing side
    # the straight line to the goal would have gone right through person 1 (0.1 m off it)
    straight_gap = abs(result.scenario.people[0].y - result.scenario.start[1])
    assert straight_gap < 0.2


def test_experiment2_walker_is_overtaken_on_their_left(runs: dict[str, SimResult]) -> None:
    result = runs["walking_into_path"]
    _common(result)
    reasons = [reason for _, _, reason in result.plans]
    assert any("person 1" in r for r in reasons), reasons  # the robot replanned because of the walker
    (p,) = result.passes
    # the robot's lateral offset in the walker's frame (x along their heading, y to their left) is positive
    assert p.on_left is True and p.lateral_offset_m > 0.5
    assert p.min_distance_m >= PERSONAL_CLEARANCE_M
    # it is an overtake: at the closest approach the walker is walking the robot's way (+x)
    walker = result.scenario.people[0].state(p.time_s)
    assert walker.vx > 0.3 and abs(walker.vy) < 1e-9


def test_corridor_head_on_meets_on_their_left(runs: dict[str, SimResult]) -> None:
    result = runs["corridor_head_on"]
    _common(result)
    (p,) = result.passes
    assert p.on_left is True and p.lateral_offset_m > 0.5
    # heading -x, the person's left is -y: the robot kept to its own right
    i = int(np.argmin(np.abs(result.times - p.time_s)))
    assert result.robot[i, 1] < result.people[0, i, 1]
    assert p.min_distance_m >= 0.8


def test_crossing_passes_behind(runs: dict[str, SimResult]) -> None:
    result = runs["crossing"]
    _common(result)
    (p,) = result.passes
    assert p.min_distance_m >= PERSONAL_CLEARANCE_M
    person_x = result.scenario.people[0].x
    i = int(np.argmax(result.robot[:, 0] >= person_x))  # when the robot crosses the person's walking line
    assert result.people[0, i, 1] > result.robot[i, 1] + 1.0  # the person had already gone by
    assert p.on_left is True


def test_scenario_names_match_the_cli() -> None:
    assert tuple(SCENARIOS) == SCENARIO_NAMES


def test_unknown_scenario_is_a_clear_error() -> None:
    with pytest.raises(Exception, match="unknown scenario"):
        get_scenario("nope")


def test_cli_sim_writes_plot_and_metrics(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "sim.png"
    assert main(["sim", "--scenario", "corridor_head_on", "--plot", str(out)]) == 0
    metrics = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert metrics["scenario"] == "corridor_head_on" and metrics["reached_goal"] is True
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_bench_planner_ends_with_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "planner", "--episodes", "2", "--replans", "2", "--results", str(tmp_path)]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["bench"] == "planner" and summary["replans"] == 4
    assert 0 < summary["median_ms"] <= summary["p95_ms"]
    record = json.loads((tmp_path / "planner.json").read_text())
    assert record["figures"] == summary and record["command"].startswith("pdnav bench planner --episodes 2")
