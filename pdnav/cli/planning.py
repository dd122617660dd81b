"""``pdnav sim``: closed-loop human-aware navigation scenarios."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

SCENARIO_NAMES = ("standing", "walking_into_path", "corridor_head_on", "crossing")


def _sim(args: argparse.Namespace) -> int:
    from pdnav_core.planning.scenarios import get_scenario
    from pdnav_core.planning.sim import plot, simulate

    names = SCENARIO_NAMES if args.scenario == "all" else (args.scenario,)
    for name in names:
        result = simulate(get_scenario(name))
        metrics = result.metrics()
        if args.plot:
            out = Path(args.plot)
            if len(names) > 1:
                out = out.with_name(f"{out.stem}_{name}{out.suffix or '.png'}")
            metrics["plot"] = str(plot(result, out))
        print(json.dumps(metrics))
    return 0


def register(groups: dict[str, argparse._SubParsersAction]) -> None:
    """Add ``pdnav sim``."""
    sim = groups["top"].add_parser(
        "sim", help="simulate the human-aware planner in a scenario; prints metrics",
        description="Drive the simulated robot with the human-aware planner through closed-loop scenarios with "
                    "standing or walking people; prints one JSON line of metrics per scenario (goal reached, "
                    "closest distance to a person, time, path length).")
    sim.add_argument("--scenario", default="all", choices=(*SCENARIO_NAMES, "all"), help="scenario to run")
    sim.add_argument("--plot", metavar="OUT.png", help="write a top-down plot (one file per scenario for 'all')")
    sim.set_defaults(func=_sim)
