"""Verifier stage: the CNN rescores (and, by its threshold, filters) each frame's proposals in one batch.

Subscribes ``cam/<camera>/proposals`` (latest-wins), publishes Detections on ``cam/<camera>/detections``.
A message with more than ``--max-boxes`` boxes, a box entirely outside its frame or a frame over
``--max-pixels`` is refused before any crop or decode (counted by reason).
The kept boxes' bottoms are then moved onto the feet by the foot-row refinement (``--foot-model``; the frame is
here, not at the tracker), as ``pdnav track --calibration`` does, and the message says so (``foot_refined``).
K verifier workers share a stream like proposal workers do (services.workers). Its ``dropped`` counter is
exact when its input arrives in order (one proposal worker); with several proposal workers feeding it,
the tracker's ``dropped`` is the exact end-to-end count.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from pdnav_core.schema import Detections, Proposals, SchemaError
from pdnav_core.tracking.presets import MOT_FOOT_CONVENTION
from services.common import ServiceRuntime, ZenohOptions
from services.config import group, option
from services.proposal import WARMUP_IMAGE
from services.workers import LimitOptions, Share, StageOutput, WorkerOptions

@dataclass
class VerifierConfig:
    """What ``pdnav serve verifier`` runs with."""

    verifier_model: str = option("default", "verifier weights: 'default' (the shipped model) or a file (.pt)")
    verifier_mode: str | None = option(None, "paper: ACF threshold then CNN decides; fused: CNN and ACF scores "
                                             "combined; unset: the checkpoint's measured best mode",
                                       choices=("paper", "fused"))
    threshold: float | None = option(None, "keep detections scoring at least this; unset: paper mode: the paper's "
                                           "ACF threshold 40 before the CNN; fused mode: the fusion rule's 50% "
                                           "point -c/a, in ACF units")
    foot_model: str = option("default", "foot-row refinement of the kept boxes' bottoms before they are published "
                                        "(pdnav_core.tracking.foot_refine): 'default' (shipped), a .pt from pdnav "
                                        "train foot, or 'none' (the verifier's boxes as they are)")
    foot_convention: float = option(MOT_FOOT_CONVENTION, "where the calibration's foot points lie relative to the "
                                                         "lowest foot, in box heights, added to each refined bottom "
                                                         "(the default: MOTChallenge's TUD annotators', as pdnav "
                                                         "track uses)")
    threads: int = option(1, "CPU threads of the network (torch or ONNX Runtime) and of OpenCV's crops (1: the "
                             "other stages need the remaining cores)")
    limits: LimitOptions = group(LimitOptions, "input bounds")
    workers: WorkerOptions = group(WorkerOptions, "worker share", gap_patience=8)
    """Fed by several proposal workers, its input may arrive out of order: a gap is a loss only 8 frames later."""
    zenoh: ZenohOptions = group(ZenohOptions, "zenoh and keys")


def serve(config: VerifierConfig) -> int:
    import cv2
    import torch

    from pdnav_core.tracking.foot_refine import foot_refiner_of
    from pdnav_core.verifier import load_verifier

    torch.set_num_threads(max(config.threads, 1))
    cv2.setNumThreads(max(config.threads, 1))  # the crops' resizes; OpenCV would take every core
    share = Share(config.workers)
    limits = config.limits.limits()
    verifier = load_verifier(config.verifier_model, mode=config.verifier_mode, threshold=config.threshold)
    if verifier.threshold is None and verifier.mode == "fused":  # the tracker gets decisions, not a ranking
        verifier.threshold = verifier.fusion.even_odds_score()
    refiner = foot_refiner_of(config.foot_model)
    warmup_box = np.array([[10.0, 10.0, 60.0, 120.0, 100.0]])
    verifier.verify(WARMUP_IMAGE, warmup_box)  # first call builds the graph
    if refiner is not None:
        refiner.refine(WARMUP_IMAGE, warmup_box)
    rt = ServiceRuntime("verifier", config.zenoh)
    rt.log.info("verifier mode %s, keeping scores >= %s", verifier.mode, verifier.threshold)
    share.follow(rt)
    output = StageOutput(rt, "detections")

    def on_proposals(key: str, payload: bytes) -> None:
        t0 = time.perf_counter()
        props = Proposals.decode(payload, limits)
        skipped = share.take(rt, key, props, known=props.skipped)
        if skipped is None:
            return
        if props.frame is None:
            raise SchemaError(f"proposals {props.camera}#{props.seq}: no frame attached, cannot verify")
        candidates = verifier.cnn_candidates(props.boxes)
        rgb = props.frame.rgb(limits.max_pixels) if len(candidates) else None
        t1 = time.perf_counter()
        boxes = verifier.verify(rgb, candidates) if rgb is not None else np.empty((0, 5))
        t2 = time.perf_counter()
        timing = {"verify_decode": t1 - t0, "verify": t2 - t1}
        if refiner is not None and len(boxes):
            boxes = refiner.refine(rgb, boxes, config.foot_convention)
            timing["foot_refine"] = time.perf_counter() - t2
        output.publish(Detections(props.camera, props.seq, props.stamp, props.frame.width, props.frame.height, boxes,
                                  {**props.timing, **timing}, skipped, foot_refined=refiner is not None), timing)

    rt.consume(rt.keys.cam(config.workers.camera, "proposals"), on_proposals, latest=share.ring)
    return rt.run()
