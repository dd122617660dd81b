"""``pdnav eval detect`` (LAMR and recall of a detection file against ground truth, Caltech protocol) and
``pdnav bench acf-small-people`` (ACF ms per frame without and with one upsampled octave)."""

from __future__ import annotations

import argparse
import json

from pdnav.cli.acf import add_bench_input
from pdnav.cli.options import add_acf_model


def register(groups: dict[str, argparse._SubParsersAction]) -> None:
    """Add ``pdnav eval detect`` and ``pdnav bench acf-small-people``."""
    p = groups["eval"].add_parser(
        "detect",
        help="log-average miss rate of MOT-format detections (Caltech protocol)",
        description=(
            "Evaluate detections with the Caltech/Dollar protocol: greedy matching at IoU >= 0.5, ground truth "
            "outside the height range (or MOT conf == 0) is ignore, log-average miss rate over FPPI 1e-2..1e0. "
            "GT is a MOT gt.txt, a MOT sequence folder, or an INRIA folder (images/ + annotations/); for a "
            "folder, DET frame k is the k-th image by name, as `pdnav detect` writes it."
        ),
    )
    p.add_argument("--gt", required=True, help="MOT gt.txt, MOT sequence folder, or INRIA annotation folder")
    p.add_argument("--det", required=True, help="MOT det file: frame,-1,x,y,w,h,score,...")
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
