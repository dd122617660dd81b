"""Planner: A* optimality, social-cost shape, statuses and bad input (never a hang or a crash)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pdnav_core.errors import ConfigError, InputError
from pdnav_core.planning import HumanAwarePlanner, OccupancyGrid, Person, PlannerParams, SocialParams
from pdnav_core.planning.astar import astar, cost_to_go, workspace
from pdnav_core.planning.scenarios import walled_room
from pdnav_core.planning.social import add_person_cost, head_on_weight


@pytest.fixture(scope="module")
def room() -> OccupancyGrid:
    return walled_room(10.0, 6.0)


def test_empty_room_path_is_straight_and_optimal(room: OccupancyGrid) -> None:
    planner = HumanAwarePlanner(room, PlannerParams(wall_cost=0.0))
    result = planner.plan((1.0, 1.0, 0.0), (9.0, 5.0))
    assert result.ok and result.reason == ""
    assert result.waypoints[0].tolist() == [1.0, 1.0] and result.waypoints[-1].tolist() == [9.0, 5.0]
    # 160 x 80 cells: the octile path costs 80 straight + 80 diagonal steps; the simplified path is the line
    assert result.cost == pytest.approx(0.05 * (80 + 80 * math.sqrt(2)), rel=1e-9)
    assert result.length == pytest.approx(math.hypot(8.0, 4.0), abs=0.05)


def test_astar_matches_dijkstra_cost(room: OccupancyGrid) -> None:
    """A* with either heuristic finds the same optimal cost as a full Dijkstra on a random cost field."""
    rng = np.random.default_rng(0)
    cost = rng.uniform(0.0, 3.0, room.shape)
    lethal = room.inflated(0.25).copy()
    lethal[40:80, 60] = True
    start, goal = (20, 20), (100, 180)
    exact = cost_to_go(cost, lethal, goal, room.resolution)[start]
    for heuristic in (np.zeros((0, 0)), cost_to_go(np.zeros(room.shape), lethal, goal, room.resolution)):
        path, total, _ = astar(cost, lethal, start, goal, room.resolution, heuristic, *workspace(room.shape))
        assert total == pytest.approx(exact, rel=1e-9)
        assert tuple(path[0]) == start and tuple(path[-1]) == goal
        assert np.abs(np.diff(path, axis=0)).max() == 1


def _cost_at(params: SocialParams, person: Person, points: list[tuple[float, float]]) -> list[float]:
    social = np.zeros((200, 200))
    add_person_cost(social, (0.0, 0.0), 0.05, person, params)
    return [float(social[round(y / 0.05 - 0.5), round(x / 0.05 - 0.5)]) for x, y in points]


def test_personal_space_is_asymmetric_and_grows_with_speed() -> None:
    params = SocialParams(horizon_s=0.0, passing_amplitude=0.0)
    walker = Person(5.0, 5.0, 1.0, 0.0)  # walking +x
    front, rear, side = _cost_at(params, walker, [(6.0, 5.0), (4.0, 5.0), (5.0, 6.0)])
    assert front > side > rear > 0.0
    slow_front, fast_front = (_cost_at(params, Person(5.0, 5.0, v, 0.0), [(6.5, 5.0)])[0] for v in (0.3, 1.2))
    assert fast_front > slow_front
    # a standing person has no heading: the same cost in every direction
    c = 5.025  # a cell centre
    standing = _cost_at(params, Person(c, c), [(c + 0.5, c), (c - 0.5, c), (c, c + 0.5), (c, c - 0.5)])
    assert max(standing) - min(standing) < 1e-6 * max(standing)


def test_passing_cost_is_on_the_right() -> None:
    walker = Person(5.0, 5.0, 0.0, 1.0)  # walking +y: the right is +x
    right, left = _cost_at(SocialParams(), walker, [(6.0, 5.5), (4.0, 5.5)])
    assert right > left > 0.0


def test_passing_cost_on_the_left_when_asked() -> None:
    walker = Person(5.0, 5.0, 0.0, 1.0)  # walking +y: the left is -x
    social = np.zeros((200, 200))
    add_person_cost(social, (0.0, 0.0), 0.05, walker, SocialParams(), passing_left=True)
    right, left = (float(social[round(5.525 / 0.05 - 0.5), round(x / 0.05 - 0.5)]) for x in (6.025, 3.975))
    assert left > right > 0.0
    assert left == pytest.approx(_cost_at(SocialParams(), walker, [(6.025, 5.525)])[0], rel=1e-6)  # mirror image


def test_head_on_weight_falls_with_the_angle_off_straight_against() -> None:
    params = SocialParams(head_on_deg=60.0)
    way = (1.0, 0.0)

    def weight(deg: float, speed: float = 1.0) -> float:
        return head_on_weight(Person(0.0, 0.0, speed * math.cos(math.radians(deg)),
                                     speed * math.sin(math.radians(deg))), way, params)

    assert weight(180.0) == pytest.approx(1.0) and weight(180.0, speed=0.05) == 0.0  # standing: no heading
    assert weight(150.0) == pytest.approx((math.cos(math.radians(30.0)) - 0.5) / 0.5)
    assert weight(120.0) == pytest.approx(0.0, abs=1e-12) and weight(90.0) == 0.0 and weight(0.0) == 0.0


def test_head_on_walkers_get_the_stronger_passing_cost(room: OccupancyGrid) -> None:
    """A person walking straight against the robot's way carries the passing cost with the peak
    ``passing_amplitude_head_on``, blending to the usual peak at ``head_on_deg`` off it; one crossing it the
    usual peak; and the no-social planner none."""
    params = SocialParams(amplitude=0.0, horizon_s=0.0)
    walker = Person(5.0, 5.0, 0.0, 1.0)  # walking +y: the right is +x
    usual = _cost_at(params, walker, [(6.025, 5.025)])[0]
    social = np.zeros((200, 200))
    add_person_cost(social, (0.0, 0.0), 0.05, walker, params, head_on=1.0)
    strong = float(social[round(5.025 / 0.05 - 0.5), round(6.025 / 0.05 - 0.5)])
    assert usual > 0.0
    assert strong == pytest.approx(usual * params.passing_amplitude_head_on / params.passing_amplitude, rel=1e-6)
    planner = HumanAwarePlanner(room, PlannerParams(wall_cost=0.0, social=params))

    def right_cost(heading_deg: float) -> float:
        """Cost 0.8 m to the right of a person at (5, 3) heading ``heading_deg`` (0 = +x, the robot's way)."""
        h = np.radians(heading_deg)
        hx, hy = math.cos(h), math.sin(h)
        px, py = 5.0 + 0.8 * hy, 3.0 - 0.8 * hx  # the right of heading (hx, hy) is (hy, -hx)
        cost, _ = planner.cost_layers([Person(5.0, 3.0, hx, hy)], (1.0, 3.0), (9.0, 3.0))
        return float(cost[room.world_to_cell(px, py)])

    against, off_30, off_60, crossing = (right_cost(d) for d in (180.0, 150.0, 120.0, 90.0))
    assert against == pytest.approx(3.0 * crossing, rel=0.1) and crossing < off_30 < against
    assert off_60 == pytest.approx(crossing, rel=0.05)
    no_social = SocialParams(amplitude=0.0, passing_amplitude=0.0, passing_amplitude_head_on=0.0)
    cost, _ = HumanAwarePlanner(room, PlannerParams(wall_cost=0.0, social=no_social)).cost_layers(
        [Person(5.0, 3.0, -1.0, 0.0)], (1.0, 3.0), (9.0, 3.0))
    assert float(cost.max()) == 0.0


def test_same_way_walker_is_overtaken_on_the_right_only_into_oncoming_traffic(room: OccupancyGrid) -> None:
    """A slower walker ahead, walking the robot's way (+x) on the centre line: alone, the robot overtakes on
    their left (+y); with someone coming the other way, on their right (-y), its own lane."""
    ahead = Person(4.0, 3.0, 0.5, 0.0, id=1)
    on_right = PlannerParams()

    def y_at_walker(people: list[Person], params: PlannerParams) -> float:
        result = HumanAwarePlanner(room, params).plan((1.0, 3.0, 0.0), (9.0, 3.0), people)
        assert result.ok
        return float(np.interp(5.5, result.waypoints[:, 0], result.waypoints[:, 1]))

    assert y_at_walker([ahead], on_right) > 3.3
    oncoming = Person(9.8, 5.6, -0.2, 0.0, id=2)  # in the far corner, not in the way
    assert y_at_walker([ahead, oncoming], on_right) < 2.7
    assert y_at_walker([ahead, oncoming], PlannerParams(social=SocialParams(overtake_on_right=False))) > 3.3


def test_passing_cost_tapers_to_nothing_at_its_reach() -> None:
    """To the right of a walker the passing cost falls with the taper and is gone at ``passing_reach``."""
    params = SocialParams(amplitude=0.0, horizon_s=0.0, passing_reach=3.0)
    walker = Person(2.0, 5.0, 0.0, 1.0)  # walking +y: the right is +x
    near, mid, beyond = _cost_at(params, walker, [(3.025, 5.025), (4.525, 5.025), (5.225, 5.025)])  # centres
    assert near > mid > 0.0 and beyond == 0.0
    g = math.exp(-(2.525**2) / (2 * params.passing_sigma**2))
    assert mid == pytest.approx(params.passing_amplitude * g * (1 - (2.525 / 3.0) ** 2), rel=1e-3)


def test_prediction_extends_cost_along_the_velocity() -> None:
    params = SocialParams(passing_amplitude=0.0)
    still = _cost_at(params, Person(3.0, 5.0, 0.0, 0.0), [(6.0, 5.0)])[0]
    walker = _cost_at(params, Person(3.0, 5.0, 0.8, 0.0), [(6.0, 5.0)])[0]  # will be there in ~4 s
    assert walker > 1.0 and still < 0.01


def test_path_passes_a_walker_on_their_left(room: OccupancyGrid) -> None:
    """Meeting a person head-on in the open: the path goes round their left side (+y for a walker going -x)."""
    planner = HumanAwarePlanner(room)
    result = planner.plan((1.0, 3.0, 0.0), (9.0, 3.0), [Person(6.0, 3.0, -0.8, 0.0, id=7)])
    assert result.ok
    y_at_person = np.interp(6.0, result.waypoints[:, 0], result.waypoints[:, 1])
    assert y_at_person < 3.0 - 0.6  # the person's left, heading -x, is -y


def test_start_and_goal_errors(room: OccupancyGrid) -> None:
    planner = HumanAwarePlanner(room)
    with pytest.raises(InputError, match="outside the map"):
        planner.plan((-1.0, 1.0, 0.0), (5.0, 3.0))
    with pytest.raises(InputError, match="outside the map"):
        planner.plan((1.0, 1.0, 0.0), (50.0, 3.0))
    with pytest.raises(InputError, match="start .* inside an obstacle"):
        planner.plan((0.02, 1.0, 0.0), (5.0, 3.0))
    with pytest.raises(InputError, match="goal .* inside an obstacle"):
        planner.plan((1.0, 1.0, 0.0), (9.9, 3.0))
    with pytest.raises(InputError, match="finite"):
        planner.plan((float("nan"), 1.0, 0.0), (5.0, 3.0))


def test_start_near_a_wall_can_back_out(room: OccupancyGrid) -> None:
    result = HumanAwarePlanner(room).plan((0.15, 3.0, 0.0), (5.0, 3.0))  # within the robot radius of the wall
    assert result.ok


def test_unreachable_goal_is_no_path_not_a_hang(room: OccupancyGrid) -> None:
    occ = room.obstacle.copy()
    occ[:, 100] = True  # a wall across the room
    planner = HumanAwarePlanner(OccupancyGrid.from_array(occ, room.resolution))
    result = planner.plan((1.0, 3.0, 0.0), (9.0, 3.0))
    assert result.status == "no_path" and "walls it off" in result.reason
    assert len(result.waypoints) == 0 and math.isinf(result.cost)


def test_people_blocking_a_door_give_no_path(room: OccupancyGrid) -> None:
    occ = room.obstacle.copy()
    occ[:, 100] = True
    occ[55:65, 100] = False  # a 0.5 m gap
    planner = HumanAwarePlanner(OccupancyGrid.from_array(occ, room.resolution), PlannerParams(robot_radius=0.1))
    assert planner.plan((1.0, 3.0, 0.0), (9.0, 3.0)).ok
    blocked = planner.plan((1.0, 3.0, 0.0), (9.0, 3.0), [Person(5.0, 3.0)])
    assert blocked.status == "no_path" and "people" in blocked.reason
    walker = [Person(5.0, 3.0, 0.0, 1.0)]
    assert planner.plan((1.0, 3.0, 0.0), (9.0, 3.0), walker).status == "no_path"  # lethal_horizon_s 0: always


def test_lethal_horizon_opens_a_door_a_far_walker_is_crossing(room: OccupancyGrid) -> None:
    """With ``lethal_horizon_s`` a walker in the door 4 m ahead does not close it (they will have gone on when
    the robot gets there); a standing person, or a walker within the robot's reach in 2 s at 0.8 m/s, does."""
    occ = room.obstacle.copy()
    occ[:, 100] = True
    occ[55:65, 100] = False  # a 0.5 m gap
    params = PlannerParams(robot_radius=0.1, social=SocialParams(lethal_horizon_s=2.0))
    planner = HumanAwarePlanner(OccupancyGrid.from_array(occ, room.resolution), params)
    assert planner.plan((1.0, 3.0, 0.0), (9.0, 3.0), [Person(5.0, 3.0, 0.0, 1.0)]).ok
    assert planner.plan((4.0, 3.0, 0.0), (9.0, 3.0), [Person(5.0, 3.0, 0.0, 1.0)]).status == "no_path"
    assert planner.plan((1.0, 3.0, 0.0), (9.0, 3.0), [Person(5.0, 3.0)]).status == "no_path"


def test_goal_on_a_person_is_goal_blocked(room: OccupancyGrid) -> None:
    result = HumanAwarePlanner(room).plan((1.0, 3.0, 0.0), (8.0, 3.0), [Person(8.1, 3.0)])
    assert result.status == "goal_blocked" and "person" in result.reason


def test_robot_inside_a_persons_core_still_plans(room: OccupancyGrid) -> None:
    result = HumanAwarePlanner(room).plan((2.0, 3.0, 0.0), (8.0, 3.0), [Person(2.2, 3.0)])
    assert result.ok


def test_nan_tracks_are_rejected_and_counted(room: OccupancyGrid) -> None:
    people = [
        Person(5.0, 3.0),
        Person(float("nan"), 3.0),
        Person(4.0, 2.0, float("inf"), 0.0),
        Person(4.0, 2.0, 0.0, float("nan")),
        "not a person",  # type: ignore[list-item]
    ]
    result = HumanAwarePlanner(room).plan((1.0, 3.0, 0.0), (9.0, 3.0), people)
    assert result.ok and result.rejected_people == 4 and len(result.people) == 1


def test_huge_speed_is_clipped(room: OccupancyGrid) -> None:
    result = HumanAwarePlanner(room).plan((1.0, 3.0, 0.0), (9.0, 3.0), [Person(5.0, 1.0, 1e6, 1e6)])
    assert result.ok


def test_same_cell_start_and_goal(room: OccupancyGrid) -> None:
    result = HumanAwarePlanner(room).plan((5.0, 3.0, 0.0), (5.01, 3.01))
    assert result.ok and result.waypoints.shape == (2, 2)


@pytest.mark.parametrize(
    "params",
    [PlannerParams(wall_decay=0.0), PlannerParams(robot_radius=-0.1), PlannerParams(social_downsample=0),
     PlannerParams(social=SocialParams(sigma_min=0.0)), PlannerParams(social=SocialParams(cutoff=-1.0)),
     PlannerParams(social=SocialParams(passing_amplitude_head_on=-1.0)),
     PlannerParams(social=SocialParams(head_on_deg=200.0))],
)
def test_bad_parameters_are_config_errors(room: OccupancyGrid, params: PlannerParams) -> None:
    with pytest.raises(ConfigError):
        HumanAwarePlanner(room, params)


def test_smoothed_path_keeps_out_of_lethal_cells(room: OccupancyGrid) -> None:
    people = [Person(4.0, 3.0), Person(6.0, 2.2), Person(6.0, 4.2)]
    planner = HumanAwarePlanner(room)
    result = planner.plan((1.0, 3.0, 0.0), (9.0, 3.0), people)
    assert result.ok
    core = planner.params.social.body_radius + planner.params.robot_radius
    dense = np.concatenate([np.linspace(a, b, 50) for a, b in zip(result.waypoints[:-1], result.waypoints[1:])])
    for p in people:
        assert np.linalg.norm(dense - (p.x, p.y), axis=1).min() > core
    cells = [room.world_to_cell(x, y) for x, y in dense]
    assert not any(planner.static_lethal[c] for c in cells)
