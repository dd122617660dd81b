"""Proposal stage: ACF candidate boxes for each frame of the share this worker owns (see services.workers).

Subscribes ``cam/<camera>/frame`` (latest-wins), publishes Proposals on ``cam/<camera>/proposals``, each
carrying its source frame so that a verifier worker needs no join. A frame over ``--max-pixels`` (declared
or in its JPEG header) is refused before decoding; a frame with more than ``--max-boxes`` proposals keeps
the best-scoring ones, so that its message is not refused downstream.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from pdnav_core.errors import InputError
from pdnav_core.schema import DEFAULT_MAX_BOXES, DEFAULT_MAX_PIXELS, Frame, Limits, Proposals
from services.common import ServiceRuntime, add_common_args
from services.workers import Share, StageOutput, add_worker_args

WARMUP_IMAGE = np.random.default_rng(0).integers(0, 255, (480, 640, 3), dtype=np.uint8)


def add_limit_args(p: argparse.ArgumentParser) -> None:
    """``--max-pixels`` and ``--max-boxes``: the bounds checked on every received message before any work."""
    p.add_argument("--max-pixels", type=int, default=DEFAULT_MAX_PIXELS,
                   help="refuse frames of more pixels (width x height, declared or in the JPEG header) before "
                        f"decoding them (default: {DEFAULT_MAX_PIXELS} = 4096x2160)")
    p.add_argument("--max-boxes", type=int, default=DEFAULT_MAX_BOXES,
                   help=f"refuse messages with more boxes; a stage's own output keeps its best-scoring boxes up "
                        f"to this (default: {DEFAULT_MAX_BOXES})")


def limits_from_args(args: argparse.Namespace) -> Limits:
    """The Limits of ``add_limit_args`` options (ConfigError for a value below 1)."""
    return Limits(max_pixels=args.max_pixels, max_boxes=args.max_boxes)


def best_boxes(boxes: np.ndarray, limits: Limits) -> tuple[np.ndarray, int]:
    """At most ``limits.max_boxes`` of ``boxes``, the highest-scoring ones in their order, and how many were cut."""
    cut = len(boxes) - limits.max_boxes
    if cut <= 0:
        return boxes, 0
    keep = np.sort(np.argsort(-boxes[:, 4], kind="stable")[: limits.max_boxes])
    return boxes[keep], cut


def add_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", default="default",
                   help="ACF detector: 'default' (the shipped model) or a model file, e.g. a toolbox .mat "
                        "(default: default)")
    add_limit_args(p)
    add_worker_args(p)
    add_common_args(p)


def serve(args: argparse.Namespace) -> int:
    from pdnav_core.acf import load_detector

    share = Share(args)
    limits = limits_from_args(args)
    detector = load_detector(args.model)
    detector.detect(WARMUP_IMAGE)  # compiles the jitted kernels before the first real frame
    rt = ServiceRuntime("proposal", args)
    share.follow(rt)
    output = StageOutput(rt, "proposals")

    def on_frame(key: str, payload: bytes) -> None:
        t0 = time.perf_counter()
        frame = Frame.decode(payload, limits)
        skipped = share.take(rt, key, frame)
        if skipped is None:
            return
        rgb = frame.rgb(limits.max_pixels)
        t1 = time.perf_counter()
        boxes, cut = best_boxes(detector.detect(rgb), limits)
        t2 = time.perf_counter()
        if cut:
            rt.report("boxes_truncated", InputError(f"frame {frame.camera}#{frame.seq}: {cut} proposals beyond "
                                                    f"--max-boxes {limits.max_boxes} dropped (lowest scores)"))
        timing = {"decode": t1 - t0, "acf": t2 - t1}
        output.publish(Proposals(frame.camera, frame.seq, frame.stamp, boxes, timing, skipped, frame), timing)

    rt.consume(rt.keys.cam(args.camera, "frame"), on_frame, latest=share.ring)
    return rt.run()
