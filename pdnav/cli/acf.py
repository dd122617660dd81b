"""``pdnav detect`` (ACF proposals of an image / folder / MOT sequence / video to a MOT det file) and
``pdnav bench acf`` (single-threaded ms per 640x480 frame)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from pdnav.cli.options import add_acf_model, add_input, add_verifier_options, load_verifier_of, shared_default

BENCH_SEQUENCE = ("datasets", "mot15", "TUD-Stadtmitte")
BENCH_WARMUP = 3


def add_bench_input(parser: argparse.ArgumentParser) -> None:
    """The ACF benchmarks' optional ``INPUT``: their frames, TUD-Stadtmitte unless given."""
    add_input(parser, "frames (any pdnav detect INPUT); the default is TUD-Stadtmitte under $PDNAV_SHARED",
              default=shared_default(*BENCH_SEQUENCE))


def register(groups: dict) -> None:
    """Add ``pdnav detect`` and ``pdnav bench acf``."""
    p = groups["top"].add_parser(
        "detect", help="detect pedestrians (ACF proposals) and write a MOTChallenge det file",
        description="Run the ACF detector on every frame of INPUT, verify its proposals with the CNN verifier "
                    "(unless --no-verifier) and write the boxes as a MOTChallenge det file.")
    add_input(p)
    p.add_argument("--out", required=True, help="output det file: frame,-1,x,y,w,h,score,-1,-1,-1 per box")
    add_acf_model(p)
    add_verifier_options(p, "write the ACF proposals without CNN verification")
    p.add_argument("--threshold", type=float, default=None,
                   help="paper: ACF score threshold, None = the paper's 40; fused: lowest fused score kept, "
                        "None = keep all")
    p.add_argument("--exact", action="store_true", help="use the numpy reference path instead of the numba kernels")
    p.set_defaults(func=_detect_cmd)

    b = groups["bench"].add_parser(
        "acf", help="ACF detect() ms per frame, single-threaded (or on N threads too); ends with a JSON line",
        description="Time the ACF detector single-threaded on every frame of INPUT after a few warm-up frames; "
                    "prints median, mean and min ms per frame and ends with one JSON line.")
    add_bench_input(b)
    add_acf_model(b)
    b.add_argument("--compare", action="append", default=[], metavar="ACF_MODEL",
                   help="also time this detector (any --acf-model value; repeatable) in the same call, alternating "
                        "with --acf-model on every frame; ratios are against --acf-model")
    b.add_argument("--compare-threads", type=int, default=0, metavar="N",
                   help="also time --acf-model with N threads per image (its pyramid groups and cascades in "
                        "parallel, as the proposal service's --acf-threads) in the same call; 0 = not")
    b.add_argument("--exact", action="store_true", help="benchmark the numpy reference path")
    b.add_argument("--limit", type=int, default=0, help="use only the first N frames (0 = all)")
    b.set_defaults(func=_bench_cmd)


def run_detect(source: str | Path, out: str | Path, acf_model: str = "default", fast: bool = True,
               verifier: object | None = None) -> int:
    """Detect on every frame of ``source`` and write the MOT det file ``out``; returns the number of boxes.
    ``verifier`` (a :class:`pdnav_core.verifier.Verifier`) filters/rescores each frame's proposals if given."""
    import numpy as np

    from pdnav_core.acf import load_detector
    from pdnav_core.io.frames import iter_frames
    from pdnav_core.io.mot import det_rows, write_mot_det

    detector = load_detector(acf_model, fast=fast)
    rows = []
    for frame, rgb in iter_frames(source):
        boxes = detector.detect(rgb)
        rows.append(det_rows(frame, verifier.verify(rgb, boxes) if verifier is not None else boxes))
    allrows = np.concatenate(rows) if rows else np.zeros((0, 6))
    write_mot_det(out, allrows)
    return int(allrows.shape[0])


def _detect_cmd(args: argparse.Namespace) -> int:
    verifier = load_verifier_of(args, threshold=args.threshold)
    n = run_detect(args.input, args.out, args.acf_model, fast=not args.exact, verifier=verifier)
    print(f"wrote {n} boxes to {args.out}")
    return 0


def _single_thread() -> None:
    """Limit OpenCV and numba to one thread (the benchmark is single-threaded by definition)."""
    import cv2
    import numba

    cv2.setNumThreads(1)
    numba.set_num_threads(1)


def bench_frames(source: str | Path, limit: int = 0) -> list:
    """The benchmark's RGB frames: the first ``limit`` (0 = all) of ``source`` (any detect INPUT)."""
    from pdnav_core.io.frames import iter_frames

    frames = [rgb for _, rgb in iter_frames(source)]
    return frames[:limit] if limit else frames


def _bench_cmd(args: argparse.Namespace) -> int:
    import numpy as np

    from pdnav_core.acf import load_detector
    from pdnav_core.bench.acf import time_detectors

    _single_thread()
    frames = bench_frames(args.input, args.limit)
    runs = [(args.acf_model, 1), *[(spec, 1) for spec in args.compare]]
    if args.compare_threads:
        runs.append((args.acf_model, args.compare_threads))
    detectors = [load_detector(spec, fast=not args.exact, threads=n) for spec, n in runs]
    specs = [spec if n == 1 else f"{spec} on {n} threads" for spec, n in runs]
    warm = min(BENCH_WARMUP, max(len(frames) - 1, 0))
    timings = time_detectors(detectors, frames, warm)
    h, w = frames[0].shape[:2]
    base = timings[0]
    print(f"ACF detect ({'exact numpy' if args.exact else 'fast numba'} path), {len(base.wall)} frames of {w}x{h} "
          f"after {warm} warm-up, one thread unless said, detectors alternating on every frame:")
    for spec, t in zip(specs, timings):
        print(f"  {spec}: median {t.ms:.2f} ms ({1000 / t.ms:.1f} FPS), mean {1000 * np.mean(t.wall):.2f} ms, "
              f"min {1000 * np.min(t.wall):.2f} ms; median CPU time {t.cpu_ms:.2f} ms; {t.boxes} boxes; "
              f"x{t.ms / base.ms:.3f} the time of {args.acf_model}")
    print(json.dumps({"model": str(args.acf_model), "ms_per_frame": round(base.ms, 3), "fps": round(1000 / base.ms, 2),
                      "frames": len(base.wall), "cpu_ms_per_frame": round(base.cpu_ms, 3),
                      "path": "exact" if args.exact else "fast", "size": [w, h],
                      "compare": [{"model": str(spec), "ms_per_frame": round(t.ms, 3), "fps": round(1000 / t.ms, 2),
                                   "cpu_ms_per_frame": round(t.cpu_ms, 3), "ratio": round(t.ms / base.ms, 3)}
                                  for spec, t in zip(specs[1:], timings[1:])]}))
    return 0
