"""Human-aware path planning: A* over an occupancy grid with social costs around tracked people.

Public API (all units metres, seconds, radians; world frame)::

    from pdnav_core.planning import (OccupancyGrid, Person, HumanAwarePlanner, PlannerParams, SocialParams,
                                     PlanResult, ReplanPolicy, ReplanParams)

    grid = OccupancyGrid.from_yaml("map.yaml")                   # ROS map_server YAML + PGM/PNG
    grid = OccupancyGrid.from_array(occ, 0.05, origin=(x0, y0))  # occ[iy, ix]: bool, or ROS -1/0..100; row 0 at y0
    planner = HumanAwarePlanner(grid, PlannerParams())           # inflates the map once per planner
    result = planner.plan(start=(x, y, theta), goal=(x, y), people=[Person(x, y, vx, vy, id=3)], stamp=t)
    result.status     # "ok" | "no_path" | "goal_blocked"; result.reason says why when not ok
    result.waypoints  # (n, 2) float array of world (x, y) from start to goal (empty unless ok)
    result.cost       # path length plus social/wall costs, in metres (inf unless ok)
    result.rejected_people  # tracks dropped for NaN/inf values (they never raise)

    policy = ReplanPolicy(ReplanParams())
    replan, why = policy.should_replan(pose=(x, y, theta), people=people, now=t)
    if replan:
        policy.accept(planner.plan(pose, goal, people, stamp=t), now=t)

``plan`` raises :class:`~pdnav_core.errors.InputError` for a start/goal that is not finite, is off the map or is
in a static obstacle (the goal also within the robot radius of one); everything else is a status. Replanning to
the same goal reuses the static cost-to-go computed for the first plan to it. Modules: ``grid`` (map), ``social``
(personal space, passing side, prediction), ``astar`` (numba search), ``planner``, ``replan``, ``safety`` (the
speed-and-separation layer between a path follower and the wheels), ``sim`` and
``scenarios`` (closed-loop simulator behind ``pdnav sim``); ``pdnav bench planner`` is :mod:`pdnav_core.bench.planner`.
"""

from pdnav_core.planning.grid import OccupancyGrid
from pdnav_core.planning.planner import HumanAwarePlanner, PlannerParams, PlanResult
from pdnav_core.planning.replan import ReplanParams, ReplanPolicy
from pdnav_core.planning.social import Person, SocialParams

__all__ = [
    "HumanAwarePlanner",
    "OccupancyGrid",
    "Person",
    "PlanResult",
    "PlannerParams",
    "ReplanParams",
    "ReplanPolicy",
    "SocialParams",
]
