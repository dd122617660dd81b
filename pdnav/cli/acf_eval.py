"""``pdnav eval detect`` (LAMR and recall of a detection file against ground truth, Caltech protocol) and
``pdnav bench acf-small-people`` (ACF ms per frame without and with one upsampled octave)."""

from __future__ import annotations

import argparse
import json

from pdnav.cli.acf import add_bench_input
from pdnav.cli.options import ACF_MODEL_HELP, add_acf_model, add_verifier_options, load_verifier_of
from pdnav_core.eval.suites import SUITES


def register(groups: dict[str, argparse._SubParsersAction]) -> None:
    """Add ``pdnav eval detect`` and ``pdnav bench acf-small-people``."""
    p = groups["eval"].add_parser(
        "detect",
        help="log-average miss rate of MOT-format detections (Caltech protocol)",
        description=(
            "Evaluate detections with the Caltech/Dollar protocol: greedy matching at IoU >= 0.5, ground truth "
            "outside the height range (or MOT conf == 0) is ignore, log-average miss rate over FPPI 1e-2..1e0. "
            "GT is a MOT gt.txt, a MOT sequence folder, an INRIA folder (images/ + annotations/) or images with VOC "
            ".xml files beside them; for a folder, DET frame k is the k-th image by name, as `pdnav detect` writes "
            "it. With --suite, runs the "
            "detector (--acf-model, verifier options) on a whole evaluation set built from $PDNAV_SHARED and prints "
            "each sequence's LAMR in its setting: small-people = TUD-Stadtmitte and TUD-Campus scaled by 0.5 plus "
            "ETH-Bahnhof-first11, reasonable; tud = the full-size TUD sequences, near; pennfudan = the Penn-Fudan "
            "scenes (neither training nor evaluation data: for choosing recipes), near; pennfudan-small = the same "
            "scenes resized by 0.27 (people 50-89 px), reasonable."
        ),
    )
    p.add_argument("--gt", default=None, help="MOT gt.txt, MOT sequence folder, INRIA annotation folder or VOC folder")
    p.add_argument("--det", default=None, help="MOT det file: frame,-1,x,y,w,h,score,...")
    p.add_argument("--suite", choices=sorted(SUITES), default=None,
                   help="detect and evaluate a whole evaluation set instead of --gt/--det")
    p.add_argument("--set-dir", default=None,
                   help="with --suite: where the set's sequences are built (kept for reuse); None = a temporary folder")
    add_acf_model(p, "with --suite: the detector: " + ACF_MODEL_HELP)
    add_verifier_options(p, "with --suite: score the ACF proposals without the CNN verifier")
    p.add_argument("--setting", choices=["near", "reasonable", "both"], default="both",
                   help="near: gt height >= 100 px; reasonable: >= 50 px")
    p.add_argument("--plot", default=None, help="write a miss-rate/FPPI plot to this PNG")
    p.add_argument("--ar", type=float, default=None,
                   help="aspect-ratio standardisation (Caltech dbEval's aspectRatio, e.g. 0.41): detections and "
                        "counted gt get width AR x height about their centre before matching; None = off")
    p.add_argument("--perfect-rerank", action="store_true",
                   help="also report the bound for any rescoring of these boxes: every box matching a counted "
                        "person at IoU >= 0.5 ranked first")
    p.set_defaults(func=_run)

    s = groups["eval"].add_parser(
        "build-set",
        help="write an evaluation set (e.g. the half-size TUD sequences) as MOT sequences",
        description="Build an evaluation set of `pdnav eval detect --suite` from $PDNAV_SHARED as MOTChallenge "
                    "sequences (PNG frames, scaled gt, seqinfo.ini) under OUT, for pdnav detect / track / eval.",
    )
    s.add_argument("suite", metavar="SUITE", choices=sorted(SUITES), help="evaluation set: " + ", ".join(sorted(SUITES)))
    s.add_argument("--out", required=True, help="output folder (one sequence folder per entry)")
    s.set_defaults(func=_build_set)

    b = groups["bench"].add_parser(
        "acf-small-people",
        help="ACF ms per frame without and with one upsampled octave (nOctUp=1), same process",
        description="Times detect() single-threaded with nOctUp=0 and nOctUp=1 on the same frames, alternating "
                    "frame by frame; ends with one JSON line.",
    )
    add_bench_input(b)
    add_acf_model(b)
    b.add_argument("--limit", type=int, default=0, help="use only the first N frames (0 = all)")
    b.set_defaults(func=_bench_small)


def _run(args: argparse.Namespace) -> int:
    from pdnav_core.errors import ConfigError

    if args.suite is not None:
        if args.gt or args.det or args.ar is not None or args.perfect_rerank:
            raise ConfigError("--suite runs the detector itself: --gt, --det, --ar and --perfect-rerank do not apply")
        return _run_suite(args)
    if not (args.gt and args.det):
        raise ConfigError("pdnav eval detect needs --gt and --det, or --suite")
    from pdnav_core.eval import (evaluate, frames_from_tables, load_ground_truth, perfect_rerank, plot_curves,
                                 read_mot_detections)
    from pdnav_core.eval.detection import standardize_aspect

    gt = load_ground_truth(args.gt)
    det = read_mot_detections(args.det)
    frames = frames_from_tables(gt.boxes, det, gt.frame_ids)
    names = ["near", "reasonable"] if args.setting == "both" else [args.setting]
    per_setting = {n: frames if args.ar is None else standardize_aspect(frames, n, args.ar) for n in names}
    curves = [evaluate(per_setting[n], n) for n in names]
    bounds = [evaluate(perfect_rerank(per_setting[n], n), n) for n in names] if args.perfect_rerank else []
    print(f"{'setting':<11} {'LAMR':>7} {'R@0.1':>7} {'R@1':>7} {'gt':>6} {'frames':>6}")
    for c, tag in [(c, "") for c in curves] + [(b, " (perfect rerank)") for b in bounds]:
        print(f"{c.setting:<11} {100 * c.lamr:6.2f}% {100 * c.recall_at[0.1]:6.2f}% "
              f"{100 * c.recall_at[1.0]:6.2f}% {c.n_gt:6d} {c.n_frames:6d}{tag}")
    if args.plot:
        plot_curves(curves, args.plot, title=str(args.gt))
    summary = {"gt": str(args.gt), "det": str(args.det), "ar": args.ar, "results": [c.summary() for c in curves]}
    if bounds:
        summary["perfect_rerank"] = [b.summary() for b in bounds]
    print(json.dumps(summary))
    return 0


def _run_suite(args: argparse.Namespace) -> int:
    import tempfile
    from pathlib import Path

    from pdnav_core.acf import load_detector
    from pdnav_core.eval.suites import build_suite, evaluate_sequence
    from pdnav_core.paths import shared_root

    detector = load_detector(args.acf_model)
    verifier = load_verifier_of(args)

    def detect(rgb):
        boxes = detector.detect(rgb)
        return verifier.verify(rgb, boxes) if verifier is not None else boxes

    with tempfile.TemporaryDirectory(prefix="pdnav-suite-") as tmp:
        entries = build_suite(args.suite, Path(args.set_dir or tmp), shared_root())
        rows = [(entry, evaluate_sequence(folder, entry.setting, detect, entry.read_scale))
                for entry, folder in entries]
    print(f"{'sequence':<22} {'setting':<11} {'LAMR':>7} {'R@0.1':>7} {'R@1':>7} {'gt':>6} {'frames':>6}")
    for entry, c in rows:
        print(f"{entry.name:<22} {c.setting:<11} {100 * c.lamr:6.2f}% {100 * c.recall_at[0.1]:6.2f}% "
              f"{100 * c.recall_at[1.0]:6.2f}% {c.n_gt:6d} {c.n_frames:6d}")
    print(json.dumps({"suite": args.suite, "acf_model": str(args.acf_model), "verifier": verifier is not None,
                      "results": [{"sequence": e.name, "scale": e.scale, **c.summary()} for e, c in rows]}))
    return 0


def _build_set(args: argparse.Namespace) -> int:
    from pathlib import Path

    from pdnav_core.eval.suites import build_suite
    from pdnav_core.paths import shared_root

    for entry, folder in build_suite(args.suite, Path(args.out), shared_root()):
        print(f"{folder} ({entry.source} x{entry.scale:g}, {entry.setting})")
    return 0


def _bench_small(args: argparse.Namespace) -> int:
    from pdnav.cli.acf import _single_thread, bench_frames
    from pdnav_core.acf.detector import load_model_any
    from pdnav_core.bench.acf_small_people import compare_speed

    _single_thread()
    frames = bench_frames(args.input, args.limit)
    r = compare_speed(load_model_any(args.acf_model), frames)
    h, w = frames[0].shape[:2]
    print(f"{r.frames} frames of {w}x{h}, one thread: nOctUp=0 {r.ms_normal:.2f} ms "
          f"({1000 / r.ms_normal:.1f} FPS), nOctUp=1 {r.ms_small:.2f} ms ({1000 / r.ms_small:.1f} FPS), "
          f"cost x{r.ratio:.2f}")
    print(json.dumps({"ms_per_frame": round(r.ms_normal, 3), "fps": round(1000 / r.ms_normal, 2),
                      "ms_per_frame_n_oct_up_1": round(r.ms_small, 3), "fps_n_oct_up_1": round(1000 / r.ms_small, 2),
                      "ratio": round(r.ratio, 3), "frames": r.frames, "size": [w, h]}))
    return 0
