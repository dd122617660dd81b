"""``pdnav bench verifier``, ``pdnav bench tracker`` and ``pdnav bench planner``: time one part, print the figures
(last line JSON) and write them to ``results/<bench>.json`` (:mod:`pdnav_core.bench.results`)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, Mapping

from pdnav.cli.options import add_verifier_model
from pdnav_core.bench.results import RESULTS_DIR

#: Namespace entries that are the parser's, not the benchmark's settings.
_NOT_SETTINGS = ("func", "command", "target", "verbose", "results")


def add_results_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--results", type=Path, default=RESULTS_DIR, metavar="DIR",
                        help="write figures, command and machine facts to DIR/<bench>.json")


def save_results(name: str, figures: Mapping[str, Any], args: argparse.Namespace) -> None:
    """Write the run's results file with the settings the command ran with."""
    from pdnav_core.bench.results import write_results

    options = {k: v for k, v in vars(args).items() if k not in _NOT_SETTINGS}
    write_results(name, figures, options, args.results)


def _bench_verifier(args: argparse.Namespace) -> int:
    import numpy as np
    import torch

    from pdnav_core.bench.verifier import COUNTS, bench_crops, bench_verifier
    from pdnav_core.errors import DataNotFoundError
    from pdnav_core.paths import shared_path
    from pdnav_core.verifier.dataset import read_rgb
    from pdnav_core.verifier.verifier import load_verifier

    torch.set_num_threads(args.threads)
    if args.frame:
        image = read_rgb(Path(args.frame))
    else:
        try:
            image = read_rgb(shared_path("datasets", "mot15", "TUD-Stadtmitte", "img1", "000001.jpg"))
        except DataNotFoundError:
            image = np.random.default_rng(0).integers(0, 256, (480, 640, 3), dtype=np.uint8)
    v = load_verifier(args.verifier_model, mode="paper", compile=not args.no_compile, backend=args.backend)
    res = bench_verifier(v, image, COUNTS, repeats=args.repeats)
    crops = bench_crops(image, COUNTS, repeats=args.repeats)
    cfg = v.net.config
    name = cfg.backbone + (f"[{cfg.num_blocks} blocks]" if cfg.backbone == "lite0" else "") + f" {v.backend}"
    for n, ms in res.items():
        print(f"{name}: {n:3d} proposals: {ms:8.2f} ms per frame (crops alone {crops[n][0]:.2f} ms, "
              f"one INTER_AREA resize per crop {crops[n][1]:.2f} ms)")
    figures = {"ms_per_frame": {str(n): round(ms, 3) for n, ms in res.items()}, "threads": args.threads,
               "crop_ms_per_frame": {str(n): round(c[0], 3) for n, c in crops.items()},
               "area_resize_crop_ms_per_frame": {str(n): round(c[1], 3) for n, c in crops.items()},
               "backbone": cfg.backbone, "num_blocks": cfg.num_blocks, "backend": v.backend,
               "compiled": not args.no_compile}
    save_results("verifier", figures, args)
    print(json.dumps(figures))
    return 0


def _bench_tracker(args: argparse.Namespace) -> int:
    from pdnav_core.bench.tracker import time_world_update

    assocs = ("nn", "nnjpda") if args.association == "both" else (args.association,)
    result: dict[str, Any] = {"bench": "tracker", "unit": "ms_per_update_median"}
    measurements = ("foot", "foot_height") if args.measurement == "both" else (args.measurement,)
    for meas in measurements:
        for assoc in assocs:
            for n in (5, 20, 50):
                r = time_world_update(n, assoc, frames=args.frames, measurement=meas)
                print(f"{meas:11s} {assoc:7s} {n:3d} walkers ({r['tracks']:.0f} confirmed tracks): "
                      f"median {r['median_ms']:.3f} ms, p90 {r['p90_ms']:.3f} ms per update")
                result[f"{assoc}_{n}" + ("" if meas == "foot" else f"_{meas}")] = round(r["median_ms"], 4)
    save_results("tracker", result, args)
    print(json.dumps(result))
    return 0


def _bench_planner(args: argparse.Namespace) -> int:
    from pdnav_core.bench.planner import bench_planner

    result = bench_planner(args.episodes, args.replans, args.people, args.seed)
    s = result.summary()
    print(f"{s['replans']} replans, 400x400 cells (20 m x 20 m at 5 cm), {args.people} people")
    print(f"  wall ms: median {s['median_ms']}  p95 {s['p95_ms']}  max {s['max_ms']}")
    print(f"  cpu ms:  median {s['cpu_median_ms']}  p95 {s['cpu_p95_ms']}")
    print(f"  without people (baseline, same load): median {s['no_people_median_ms']} ms; "
          f"ratio {s['ratio_to_no_people']}")
    print(f"  cost grid median {s['costmap_median_ms']} ms; first plan to a new goal median "
          f"{s['first_plan_median_ms']} ms; A* expansions median {s['expanded_median']:.0f}")
    save_results("planner", s, args)
    print(json.dumps(s))
    return 0


def _bench_social(args: argparse.Namespace) -> int:
    from pdnav_core.bench.social import PLANNERS, TrackerNoise, bench_social, plot

    noise = TrackerNoise(pos_sigma=args.pos_noise, vel_sigma=args.vel_noise, dropout_rate=args.dropout_rate,
                         latency_s=args.latency)
    def progress(done: int, seconds: float) -> None:
        if done % 10 == 0 or done == args.episodes:
            print(f"  {done}/{args.episodes} episodes, {seconds:.0f} s", file=sys.stderr, flush=True)

    result = bench_social(args.episodes, args.seed, PLANNERS, noise, args.non_yielding, progress)
    s = result.summary()
    print(f"{s['episodes']} episodes in {s['seconds']} s")
    for name in PLANNERS:
        f = s[name]
        print(f"  {name:14s} success {f['success_rate']:.3f}  collisions {f['collisions']}  "
              f"within 0.5 m {f['intrusion_0_5m']}  within 1.2 m {f['intrusion_1_2m']}  "
              f"min clearance {f['min_distance']} m  time x{f['time_ratio']}  path x{f['path_ratio']}  "
              f"left passes {f['left_pass_rate']} of {f['head_on_encounters']}  "
              f"crowd contacts {f['pedestrian_contacts_per_pedestrian']} per pedestrian")
    if args.plot:
        print(f"plot: {plot(result, args.plot)}")
    save_results("social", s, args)
    print(json.dumps(s))
    return 0


def register(groups: dict[str, argparse._SubParsersAction]) -> None:
    """Add ``pdnav bench verifier``, ``pdnav bench tracker``, ``pdnav bench planner`` and ``pdnav bench social``."""
    b = groups["bench"].add_parser(
        "verifier", help="ms per frame at 1, 5, 20, 50 proposals; ends with a JSON line",
        description="Time the CNN verifier (crops included) on 1, 5, 20 and 50 random proposals of one image, "
                    "and the crops alone; prints ms per frame, writes results/verifier.json and ends with one "
                    "JSON line.")
    add_verifier_model(b)
    b.add_argument("--frame", default=None,
                   help="image the proposals are cut from; None = TUD-Stadtmitte frame 1 under $PDNAV_SHARED, "
                        "else a random image")
    b.add_argument("--repeats", type=int, default=30, help="timed frames per count")
    b.add_argument("--threads", type=int, default=2, help="torch threads")
    b.add_argument("--no-compile", action="store_true", help="eager PyTorch instead of the frozen TorchScript graph")
    b.add_argument("--backend", choices=("auto", "int8", "torch"), default="auto",
                   help="auto: int8 ONNX when exported, else torch")
    add_results_option(b)
    b.set_defaults(func=_bench_verifier)

    b = groups["bench"].add_parser(
        "tracker", help="ms per tracker update at 5, 20, 50 tracks",
        description="Time the world tracker's update with 5, 20 and 50 simulated walkers in a ceiling camera's "
                    "view; prints median and p90 ms per update, writes results/tracker.json and ends with one "
                    "JSON line.")
    b.add_argument("--frames", type=int, default=300, help="frames timed per size")
    b.add_argument("--association", choices=("nn", "nnjpda", "both"), default="both",
                   help="data association timed: nn, nnjpda or both in turn")
    b.add_argument("--measurement", choices=("foot", "foot_height", "both"), default="both",
                   help="floor measurement timed (keys <assoc>_<n> for foot, <assoc>_<n>_foot_height)")
    add_results_option(b)
    b.set_defaults(func=_bench_tracker)

    b = groups["bench"].add_parser(
        "planner", help="replan time on a 400x400 map with walking people",
        description="Time the human-aware planner's replans on a 400x400-cell map with walking people, and the "
                    "same replans without people; prints wall and CPU ms, writes results/planner.json and ends "
                    "with one JSON line.")
    b.add_argument("--episodes", type=int, default=20, help="start/goal pairs")
    b.add_argument("--replans", type=int, default=10, help="replans per episode")
    b.add_argument("--people", type=int, default=10, help="people on the map")
    b.add_argument("--seed", type=int, default=1, help="random seed")
    add_results_option(b)
    b.set_defaults(func=_bench_planner)

    b = groups["bench"].add_parser(
        "social", help="navigation among reactive pedestrians: pdnav vs perfect perception vs no social costs",
        description="Drive the robot through random crowd scenes (hall, corridor, doorway, plaza; 5-25 "
                    "social-force pedestrians that react to it) with pdnav's planner under tracker-like noise, "
                    "with perfect perception and without social costs, on the same episodes; prints success, "
                    "collisions, personal-space intrusion, time and path ratios and passing sides, writes "
                    "results/social.json and ends with one JSON line.")
    b.add_argument("--episodes", type=int, default=200, help="episodes (scene types in turn)")
    b.add_argument("--seed", type=int, default=0, help="random seed of scenes, crowds and noise")
    b.add_argument("--non-yielding", type=float, default=0.2, metavar="SHARE",
                   help="share of pedestrians who ignore the robot")
    b.add_argument("--pos-noise", type=float, default=0.10, metavar="M", help="tracker position error sigma")
    b.add_argument("--vel-noise", type=float, default=0.15, metavar="MPS", help="tracker velocity error sigma")
    b.add_argument("--dropout-rate", type=float, default=0.1, metavar="PER_S",
                   help="track losses per second per person")
    b.add_argument("--latency", type=float, default=0.2, metavar="S", help="age of the tracks the planner gets")
    b.add_argument("--plot", type=Path, default=None, metavar="PNG",
                   help="write a top-down image of the first four episodes (pdnav planner) to PNG")
    add_results_option(b)
    b.set_defaults(func=_bench_social)
