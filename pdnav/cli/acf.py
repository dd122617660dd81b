"""``pdnav detect`` (ACF proposals of an image / folder / MOT sequence / video to a MOT det file) and
``pdnav bench acf`` (single-threaded ms per 640x480 frame)."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

BENCH_SEQUENCE = ("datasets", "mot15", "TUD-Stadtmitte")
BENCH_WARMUP = 3


def register(groups: dict) -> None:
    """Add ``pdnav detect`` and ``pdnav bench acf``."""
    p = groups["top"].add_parser("detect", help="detect pedestrians (ACF proposals) and write a MOTChallenge det file")
    p.add_argument("input", help="image file, folder of images (sorted by name), MOT sequence folder (img1/) or video")
    p.add_argument("--out", required=True, help="output det file: frame,-1,x,y,w,h,score,-1,-1,-1 per box")
    p.add_argument("--model", default="default",
                   help="ACF model: 'default' (shipped), a pdnav .npz or a toolbox .mat (default: default)")
    p.add_argument("--no-verifier", action="store_true", help="write the ACF proposals without CNN verification")
    p.add_argument("--verifier", default="default",
                   help="CNN verifier weights: 'default' (shipped) or a .pt from pdnav train verifier (default: default)")
    p.add_argument("--mode", choices=("paper", "fused"), default=None,
                   help="verifier decision: paper (ACF score >= T, then CNN yes/no) or fused (every proposal "
                        "rescored from ACF score and CNN) (default: the verifier's measured default mode)")
    p.add_argument("--threshold", type=float, default=None,
                   help="paper: ACF score threshold (default: 40); fused: lowest fused score kept (default: keep all)")
    p.add_argument("--exact", action="store_true", help="use the numpy reference path instead of the numba kernels")
    p.set_defaults(func=_detect_cmd)

    b = groups["bench"].add_parser("acf", help="ACF detect() ms per frame, single-threaded; ends with a JSON line")
    b.add_argument("frames", nargs="?", default=None,
                   help="frames (any pdnav detect INPUT); default: the 179 TUD-Stadtmitte frames of shared mot15")
    b.add_argument("--model", default="default", help="ACF model (default: default)")
    b.add_argument("--exact", action="store_true", help="benchmark the numpy reference path")
    b.add_argument("--limit", type=int, default=0, help="use only the first N frames (0 = all)")
    b.set_defaults(func=_bench_cmd)


def run_detect(source: str | Path, out: str | Path, model: str = "default", fast: bool = True,
               verifier: object | None = None) -> int:
    """Detect on every frame of ``source`` and write the MOT det file ``out``; returns the number of boxes.
    ``verifier`` (a :class:`pdnav_core.verifier.Verifier`) filters/rescores each frame's proposals if given."""
    import numpy as np

    from pdnav_core.acf import load_detector
    from pdnav_core.io.frames import iter_frames
    from pdnav_core.io.mot import det_rows, write_mot_det

    detector = load_detector(model, fast=fast)
    rows = []
    for frame, rgb in iter_frames(source):
        boxes = detector.detect(rgb)
        rows.append(det_rows(frame, verifier.verify(rgb, boxes) if verifier is not None else boxes))
    allrows = np.concatenate(rows) if rows else np.zeros((0, 6))
    write_mot_det(out, allrows)
    return int(allrows.shape[0])


def _detect_cmd(args: argparse.Namespace) -> int:
    verifier = None
    if not args.no_verifier:
        from pdnav_core.verifier import load_verifier

        verifier = load_verifier(args.verifier, mode=args.mode, threshold=args.threshold)
    n = run_detect(args.input, args.out, args.model, fast=not args.exact, verifier=verifier)
    print(f"wrote {n} boxes to {args.out}")
    return 0


def _single_thread() -> None:
    """Limit OpenCV and numba to one thread (the benchmark is single-threaded by definition)."""
    import cv2
    import numba

    cv2.setNumThreads(1)
    numba.set_num_threads(1)


def bench_frames(source: str | Path | None = None, limit: int = 0) -> list:
    """The benchmark's RGB frames: ``source`` (any detect INPUT) or the shared TUD-Stadtmitte frames, first ``limit``."""
    from pdnav_core.io.frames import iter_frames
    from pdnav_core.paths import shared_path

    frames = [rgb for _, rgb in iter_frames(source or shared_path(*BENCH_SEQUENCE))]
    return frames[:limit] if limit else frames


def _bench_cmd(args: argparse.Namespace) -> int:
    import numpy as np

    from pdnav_core.acf import load_detector

    _single_thread()
    frames = bench_frames(args.frames, args.limit)
    detector = load_detector(args.model, fast=not args.exact)
    warm = min(BENCH_WARMUP, max(len(frames) - 1, 0))
    wall, cpu, boxes = [], [], 0
    for i, rgb in enumerate(frames):
        t0, c0 = time.perf_counter(), time.process_time()
        boxes += detector.detect(rgb).shape[0]
        if i >= warm:
            wall.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
    ms = 1000 * float(np.median(wall))
    h, w = frames[0].shape[:2]
    print(f"ACF detect ({'exact numpy' if args.exact else 'fast numba'} path), {len(wall)} frames of {w}x{h} "
          f"after {warm} warm-up, one thread: median {ms:.2f} ms, mean {1000 * np.mean(wall):.2f} ms, "
          f"min {1000 * np.min(wall):.2f} ms; median CPU time {1000 * np.median(cpu):.2f} ms; {boxes} boxes")
    print(json.dumps({"model": str(args.model), "ms_per_frame": round(ms, 3), "fps": round(1000 / ms, 2),
                      "frames": len(wall),
                      "cpu_ms_per_frame": round(1000 * float(np.median(cpu)), 3),
                      "path": "exact" if args.exact else "fast", "size": [w, h]}))
    return 0
