"""``pdnav run`` (the embedded demo), ``pdnav bench pipeline`` and ``pdnav bench soak``: the whole pipeline on this
machine (pdnav.pipeline), a router in this process and every service as a process of its own.
"""

from __future__ import annotations

import argparse

from pdnav.cli.bench import add_results_option, save_results
from pdnav.cli.config_args import comma_numbers
from pdnav.cli.options import add_acf_model, add_input, add_verifier_model, shared_default

VTEST = "/usr/share/doc/opencv-doc/examples/data/vtest.avi"
"""The demo video: Debian's opencv-doc ships it (``make demo`` installs the package when missing)."""
BENCH_SEQUENCE = ("datasets", "mot15", "TUD-Stadtmitte")
"""The benchmarks' input, under the shared data folder."""
OBSERVED = {"none": "", "viewer": " + viewer and one open page",
            "foxglove": " + Foxglove server and one client subscribed to every channel",
            "nofoot": " without the verifier's foot-row refinement (--foot-model none)"}
"""What each ``pdnav bench pipeline`` run adds to (or, ``nofoot``, takes from) the pipeline, as its header says."""
BENCH_INPUT_HELP = "MOT sequence or video (the default is mot15/TUD-Stadtmitte in the shared folder, $PDNAV_SHARED)"


def _existing(path: str) -> str:
    """``path``, when it exists (DataNotFoundError naming it otherwise: the default is under $PDNAV_SHARED)."""
    from pathlib import Path

    from pdnav_core.errors import DataNotFoundError
    from pdnav_core.paths import SHARED_ENV

    if not Path(path).exists():
        raise DataNotFoundError(f"input not found: {path} (the default is under ${SHARED_ENV})")
    return path


def _print_summary(summary: dict) -> None:
    lat = summary["latency_capture_to_tracks"]
    print(f"frames tracked: {summary['frames_tracked']}  fps: {summary.get('fps', 0.0):.1f}  "
          f"plans: {summary['plans']}  track ids: {summary['track_ids']}")
    if lat.get("n"):
        print(f"latency capture -> tracks: p50 {lat['p50_ms']:.1f} ms  p99 {lat['p99_ms']:.1f} ms")
    print(f"{'stage':<14}{'n':>6}{'p50 ms':>10}{'p99 ms':>10}{'mean ms':>10}")
    for stage, s in summary["stages"].items():
        if s.get("n"):
            print(f"{stage:<14}{s['n']:>6}{s['p50_ms']:>10.2f}{s['p99_ms']:>10.2f}{s['mean_ms']:>10.2f}")
    for stage, s in summary.get("waits", {}).items():  # queueing before the stage plus its two transfers
        if s.get("n"):
            print(f"{'wait ' + stage:<14}{s['n']:>6}{s['p50_ms']:>10.2f}{s['p99_ms']:>10.2f}{s['mean_ms']:>10.2f}")
    for name, s in summary["services"].items():
        c = s["counters"]
        print(f"{name:<22} processed {c.get('processed', 0):>5}  published {c.get('published', 0):>5}  "
              f"dropped {c.get('dropped', 0):>4}  errors {c.get('errors', 0):>3} {s['errors'] or ''}")


def _run(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from pdnav_core.errors import DataNotFoundError
    from pdnav.pipeline import PipelineSpec, run_pipeline

    if not Path(args.input).exists():
        raise DataNotFoundError(f"demo video not found: {args.input} (install it: sudo apt-get install opencv-doc, "
                                "or `make demo`; or pass INPUT)")
    from pdnav_core.io.frames import open_source

    out = Path(args.out_dir)
    source_fps = open_source(args.input).fps or 10.0
    spec = PipelineSpec(
        input=args.input, out_dir=out, acf_model=args.acf_model, verifier_model=args.verifier_model,
        foot_model=args.foot_model, proposal_workers=args.proposal_workers, pace=args.pace, max_frames=args.max_frames,
        video=None if args.no_video else out / "annotated.mp4", video_fps=source_fps, start=args.start, goal=args.goal,
        calibration=Path(args.calibration), map_yaml=Path(args.map),
        viewer=args.viewer, viewer_port=args.viewer_port, foxglove=args.foxglove, foxglove_port=args.foxglove_port,
    )
    summary = run_pipeline(spec)
    (out / "timing.json").write_text(json.dumps(summary, indent=2))
    _print_summary(summary)
    print(f"annotated video: {summary['video']} ({summary['video_frames']} frames); timing: {out / 'timing.json'}")
    return 0 if summary["frames_tracked"] else 1


def _bench(args: argparse.Namespace) -> int:
    import json
    import tempfile
    import time
    from pathlib import Path

    import numpy as np

    from services.common import free_port
    from pdnav.pipeline import DEMO_DIR, PipelineSpec, run_pipeline

    source = _existing(args.input)
    results = {}
    observers = ["none"] + ["viewer"] * args.viewer + ["foxglove"] * args.foxglove + ["nofoot"] * args.no_foot_too
    rounds = [f"_r{r + 1}" if args.rounds > 1 else "" for r in range(args.rounds)]
    runs = [(k, observer, rnd) for rnd in rounds for k in args.proposal_workers for observer in observers]
    for k, observer, rnd in runs:
        name = (f"K{k}" if observer == "none" else f"K{k}_{observer}") + rnd
        with tempfile.TemporaryDirectory(prefix="pdnav-bench-") as tmp:
            spec = PipelineSpec(
                input=source, out_dir=Path(tmp), calibration=DEMO_DIR / "tud_stadtmitte_calibration.yaml",
                map_yaml=DEMO_DIR / "tud_stadtmitte_map.yaml", start=(2.0, 1.0, 0.0), goal=(18.0, 12.0),
                acf_model=args.acf_model, acf_threads=args.acf_threads, verifier_model=args.verifier_model,
                proposal_workers=k,
                foot_model="none" if observer == "nofoot" else "default",
                pace="max", loop=True, max_in_flight=args.max_in_flight or k + 1,
                duration=args.duration, warmup=args.warmup, site=f"bench{k}" + ("" if observer == "none" else observer),
                viewer=observer == "viewer", viewer_port=free_port(), viewer_page=True,
                foxglove=observer == "foxglove", foxglove_port=free_port(), foxglove_client=True, hops=True,
            )
            print(f"== K={k} proposal worker(s){OBSERVED[observer]}, "
                  f"{args.duration:.0f} s after {args.warmup:.0f} s warm-up, "
                  f"at most {spec.max_in_flight} frames in flight{' (round ' + rnd[2:] + ')' if rnd else ''}")
            started = time.time()
            summary = run_pipeline(spec)
            wall = time.time() - started
        _print_summary(summary)
        lat = summary["latency_capture_to_tracks"]
        results[name] = {"fps": round(summary.get("fps", 0.0), 2), "p50_ms": round(lat.get("p50_ms", 0.0), 1),
                         "p99_ms": round(lat.get("p99_ms", 0.0), 1), "frames": summary["frames_tracked"],
                         "stage_p50_ms": {k: round(v["p50_ms"], 2) for k, v in summary["stages"].items() if v.get("n")},
                         "wait_p50_ms": {k: round(v["p50_ms"], 2) for k, v in summary.get("waits", {}).items()}}
        if "foxglove_client" in summary:
            results[name]["foxglove_messages"] = sum(summary["foxglove_client"]["messages"].values())
        if observer in ("viewer", "foxglove"):  # the observer's own CPU time (its counter cpu_ms) over the wall time
            cpu_ms = summary["services"].get(f"{observer}/{observer}", {}).get("counters", {}).get("cpu_ms", 0)
            results[name][f"{observer}_cpu_pct"] = round(100 * cpu_ms / 1e3 / wall, 1)
    line = {"bench": "pipeline", "input": Path(source).name, "duration_s": args.duration, **results}
    if "K1" in results and "K2" in results and results["K1"]["fps"]:
        line["fps_ratio_K2_over_K1"] = round(results["K2"]["fps"] / results["K1"]["fps"], 3)
    for k in args.proposal_workers:
        for observer in observers[1:]:  # each round's pair ran back to back: the median of their ratios
            ratios = [results[f"K{k}_{observer}{rnd}"]["fps"] / results[f"K{k}{rnd}"]["fps"] for rnd in rounds
                      if results[f"K{k}{rnd}"]["fps"]]
            if ratios:
                line[f"fps_ratio_{observer}_over_none_K{k}"] = round(float(np.median(ratios)), 3)
            if len(ratios) > 1:
                line[f"fps_ratio_{observer}_over_none_K{k}_rounds"] = [round(r, 3) for r in ratios]
    print(json.dumps(line))
    save_results("pipeline", line, argparse.Namespace(**{**vars(args), "proposal_workers": ",".join(
        map(str, args.proposal_workers))}))
    return 0


def _soak(args: argparse.Namespace) -> int:
    import json
    import tempfile
    from pathlib import Path

    from services.common import free_port
    from pdnav.pipeline import DEMO_DIR, PipelineSpec, run_pipeline
    from pdnav.soak import SoakMonitor, soak_report

    source = _existing(args.input)
    monitor = SoakMonitor(period=args.sample_period)
    with tempfile.TemporaryDirectory(prefix="pdnav-soak-") as tmp:
        spec = PipelineSpec(
            input=source, out_dir=Path(tmp), calibration=DEMO_DIR / "tud_stadtmitte_calibration.yaml",
            map_yaml=DEMO_DIR / "tud_stadtmitte_map.yaml", start=(2.0, 1.0, 0.0), goal=(18.0, 12.0),
            pace="max", loop=True, max_in_flight=2, duration=args.minutes * 60.0, warmup=args.warmup,
            site="soak", viewer=True, viewer_port=free_port(), viewer_page=True,
        )
        print(f"== soak: {args.minutes:g} min after {args.warmup:.0f} s warm-up, full rate, viewer + one page")
        summary = run_pipeline(spec, on_tick=monitor)
    report = soak_report(monitor.samples, args.warmup, args.window)
    _print_summary(summary)
    print(f"{'process':<12}{'warm MiB':>10}{'end MiB':>10}{'peak MiB':>10}{'growth %':>10}")
    for name, m in report["memory"].items():
        print(f"{name:<12}{m['rss_warm_mib']:>10}{m['rss_end_mib']!s:>10}{m['rss_peak_mib']:>10}"
              f"{m['growth_pct']!s:>10}")
    counters = {name: s["counters"] for name, s in summary["services"].items()}
    line = {"bench": "soak", "input": Path(source).name, "minutes": args.minutes, "warmup_s": args.warmup,
            "fps": round(summary.get("fps", 0.0), 2), "frames_tracked": summary["frames_tracked"],
            "plans_received": summary["plans"], **report, "counters": counters}
    print(json.dumps(line))
    return 0


def _k_values(text: str) -> list[int]:
    try:
        return [int(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers of workers, got {text!r}") from None


def register(groups: dict[str, argparse._SubParsersAction]) -> None:
    from pdnav.pipeline import DEMO_CALIBRATION, DEMO_GOAL, DEMO_MAP, DEMO_START

    p = groups["top"].add_parser("run", help="the demo: router + five services on this machine, annotated video",
                                 description="Starts a Zenoh router in this process and the five services as "
                                             "processes, plays a video and writes an annotated video and a "
                                             "per-stage timing summary.")
    add_input(p, "video/folder/MOT sequence to play (Debian's opencv-doc ships the default)", default=VTEST)
    p.add_argument("--out-dir", default="pdnav-demo", help="output folder")
    p.add_argument("--max-frames", type=int, default=0, help="stop after this many frames; 0 = all")
    p.add_argument("--pace", choices=("realtime", "max"), default="realtime", help="ingest pacing")
    p.add_argument("--proposal-workers", type=int, default=1, help="K proposal workers")
    add_acf_model(p)
    add_verifier_model(p)
    p.add_argument("--foot-model", default="default",
                   help="the verifier's foot-row refinement of the kept boxes (pdnav serve verifier --foot-model): "
                        "'default' (shipped), a .pt from pdnav train foot, or 'none'")
    p.add_argument("--calibration", default=str(DEMO_CALIBRATION), help="calibration file")
    p.add_argument("--map", default=str(DEMO_MAP), help="floor map YAML")
    p.add_argument("--start", type=comma_numbers, default=",".join(map(str, DEMO_START)), metavar="X,Y,THETA",
                   help="robot pose x,y,theta (m, rad)")
    p.add_argument("--goal", type=comma_numbers, default=",".join(map(str, DEMO_GOAL)), metavar="X,Y",
                   help="goal x,y (m)")
    p.add_argument("--no-video", action="store_true", help="write no annotated video")
    p.add_argument("--viewer", action=argparse.BooleanOptionalAction, default=True,
                   help="also start the live web page, pdnav serve viewer")
    p.add_argument("--viewer-port", type=int, default=8765, help="the viewer's port on 127.0.0.1")
    p.add_argument("--foxglove", action=argparse.BooleanOptionalAction, default=False,
                   help="also start the live Foxglove server, pdnav serve foxglove")
    p.add_argument("--foxglove-port", type=int, default=8766, help="the Foxglove server's port on 127.0.0.1")
    p.set_defaults(func=_run)

    b = groups["bench"].add_parser("pipeline", help="full pipeline over Zenoh: FPS and capture->tracks latency",
                                   description="Runs the five services as processes on TUD-Stadtmitte as fast "
                                               "as they go (closed loop, a few frames in flight) and reports "
                                               "sustained FPS and capture->tracks latency p50/p99 for each K, "
                                               "each stage's time and each stage's wait (from its input's "
                                               "arrival to its output's, less the stage's time: queueing and "
                                               "transfers).")
    add_input(b, BENCH_INPUT_HELP, default=shared_default(*BENCH_SEQUENCE))
    b.add_argument("--viewer", action="store_true",
                   help="run each K without and with the viewer (plus one page polling it) and report the FPS ratio")
    b.add_argument("--foxglove", action="store_true",
                   help="run each K without and with the Foxglove server (plus one client subscribed to every "
                        "channel) and report the FPS ratio; the client needs the websockets library")
    b.add_argument("--no-foot-too", action="store_true",
                   help="run each K also without the verifier's foot-row refinement (--foot-model none), right "
                        "after the run with it, and report the FPS ratio")
    b.add_argument("--proposal-workers", type=_k_values, default="1,2", metavar="K,...",
                   help="comma-separated K values to compare")
    b.add_argument("--duration", type=float, default=20.0, help="measured seconds per K")
    b.add_argument("--rounds", type=int, default=1,
                   help="run every K and observer this many times, interleaved, so that a slow spell of a shared "
                        "machine hits both sides of a ratio alike; a ratio is the median over the rounds of each "
                        "back-to-back pair's")
    b.add_argument("--warmup", type=float, default=3.0, help="seconds ignored at the start")
    b.add_argument("--max-in-flight", type=int, default=0, metavar="N",
                   help="frames in flight: ingest publishes frame s once tracks of s-N arrived; 0 = K+1")
    add_acf_model(b)
    b.add_argument("--acf-threads", type=int, default=None, metavar="N",
                   help="threads of each proposal worker's per-frame detection (pdnav serve proposal --acf-threads); "
                        "None = the service's default")
    add_verifier_model(b)
    add_results_option(b)
    b.set_defaults(func=_bench)

    s = groups["bench"].add_parser("soak", help="whole pipeline for minutes at full rate: memory growth, errors, flow",
                                   description="Runs the five services and the viewer (one page polling it) on a "
                                               "looped sequence at full rate and reports, per service process, "
                                               "resident memory after the warm-up and at the end, every counter, "
                                               "and whether tracks and fresh plans flowed in every window.")
    add_input(s, BENCH_INPUT_HELP, default=shared_default(*BENCH_SEQUENCE))
    s.add_argument("--minutes", type=float, default=10.0, help="measured minutes after the warm-up")
    s.add_argument("--warmup", type=float, default=60.0, help="seconds before memory is taken as warm")
    s.add_argument("--window", type=float, default=30.0,
                   help="seconds per flow window: each must see tracks and a fresh plan")
    s.add_argument("--sample-period", type=float, default=5.0, help="seconds between samples")
    s.set_defaults(func=_soak)
