"""Proposal stage: ACF candidate boxes for each frame of the share this worker owns (see services.workers).

Subscribes ``cam/<camera>/frame`` (latest-wins), publishes Proposals on ``cam/<camera>/proposals``, each
carrying its source frame so that a verifier worker needs no join. A frame over ``--max-pixels`` (declared
or in its JPEG header) is refused before decoding; a frame with more than ``--max-boxes`` proposals keeps
the best-scoring ones, so that its message is not refused downstream.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from pdnav_core.errors import InputError
from pdnav_core.schema import Frame, Proposals
from services.common import ServiceRuntime, ZenohOptions
from services.config import group, option
from services.workers import LimitOptions, Share, StageOutput, WorkerOptions

WARMUP_IMAGE = np.random.default_rng(0).integers(0, 255, (480, 640, 3), dtype=np.uint8)


@dataclass
class ProposalConfig:
    """What ``pdnav serve proposal`` runs with."""

    acf_model: str = option("default", "ACF detector: 'default' (the shipped 100-px + 50-px pair, people from 50 px), "
                                       "'large' (the 100-px model alone), 'upsampled' (it with one upsampled octave), "
                                       "LARGE.npz+SMALL.npz or a model file (.npz, or a toolbox .mat)")
    acf_threads: int = option(2, "threads of one frame's ACF detection: its pyramid groups and cascades run in "
                                 "parallel (the same boxes as on one thread); 1 = all on the receiving thread")
    limits: LimitOptions = group(LimitOptions, "input bounds")
    workers: WorkerOptions = group(WorkerOptions, "worker share")
    zenoh: ZenohOptions = group(ZenohOptions, "zenoh and keys")


def serve(config: ProposalConfig) -> int:
    import cv2

    from pdnav_core.acf import load_detector

    cv2.setNumThreads(1)  # one core per worker (scaling is by workers); OpenCV would split each decode over all
    share = Share(config.workers)
    limits = config.limits.limits()
    detector = load_detector(config.acf_model, threads=config.acf_threads)
    detector.detect(WARMUP_IMAGE)  # compiles the jitted kernels before the first real frame
    rt = ServiceRuntime("proposal", config.zenoh)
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
        boxes, cut = limits.best_boxes(detector.detect(rgb))
        t2 = time.perf_counter()
        if cut:
            rt.report("boxes_truncated", InputError(f"frame {frame.camera}#{frame.seq}: {cut} proposals beyond "
                                                    f"--max-boxes {limits.max_boxes} dropped (lowest scores)"))
        timing = {"decode": t1 - t0, "acf": t2 - t1}
        output.publish(Proposals(frame.camera, frame.seq, frame.stamp, boxes, timing, skipped, frame), timing)

    rt.consume(rt.keys.cam(config.workers.camera, "frame"), on_frame, latest=share.ring)
    return rt.run()
