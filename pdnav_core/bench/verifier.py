"""Timing of the verifier per frame (crop + network on every proposal: the cost of ``fused`` mode, and the
worst case of ``paper`` mode, which skips proposals under its threshold)."""

from __future__ import annotations

import time

import numpy as np

from pdnav_core.verifier.crops import crop_proposals, proposal_windows
from pdnav_core.verifier.verifier import Verifier

COUNTS = (1, 5, 20, 50)


def random_proposals(n: int, width: int, height: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` pedestrian-shaped boxes (aspect 0.41, 50..300 px tall), some reaching past the image border."""
    h = rng.uniform(50, 300, n)
    w = 0.41 * h
    x = rng.uniform(-0.2 * w, width - 0.8 * w) + 1
    y = rng.uniform(-0.1 * h, np.maximum(height - 0.9 * h, 0)) + 1
    return np.stack([x, y, w, h, rng.uniform(-1, 150, n)], axis=1)


def bench_verifier(
    verifier: Verifier, image: np.ndarray, counts: tuple[int, ...] = COUNTS, repeats: int = 30, warmup: int = 5,
    seed: int = 0,
) -> dict[int, float]:
    """Median ms per frame of ``verifier.logits`` for each proposal count (fresh random boxes each repeat)."""
    rng = np.random.default_rng(seed)
    hgt, wid = image.shape[:2]
    out = {}
    for n in counts:
        times = []
        for r in range(warmup + repeats):
            boxes = random_proposals(n, wid, hgt, rng)
            t0 = time.perf_counter()
            verifier.logits(image, boxes)
            if r >= warmup:
                times.append(time.perf_counter() - t0)
        out[n] = float(np.median(times) * 1000.0)
    return out


def area_resize_crops(image: np.ndarray, boxes: np.ndarray, size: int = 64) -> np.ndarray:
    """Baseline for :func:`bench_crops`: each padded window rounded outward, border-replicated where it leaves the
    image, and resized with one ``cv2.resize(INTER_AREA)`` (the crop code before the halving pyramid)."""
    import cv2

    out = np.empty((len(boxes), size, size, 3), np.uint8)
    ih, iw = image.shape[:2]
    for i, (x0f, y0f, wf, hf) in enumerate(proposal_windows(boxes)):
        x0, y0 = int(np.floor(x0f)), int(np.floor(y0f))
        x1, y1 = max(int(np.ceil(x0f + wf)), x0 + 1), max(int(np.ceil(y0f + hf)), y0 + 1)
        cx0, cy0 = min(max(x0, 0), iw - 1), min(max(y0, 0), ih - 1)
        cx1, cy1 = max(min(x1, iw), cx0 + 1), max(min(y1, ih), cy0 + 1)
        patch = cv2.copyMakeBorder(image[cy0:cy1, cx0:cx1], max(cy0 - y0, 0), max(y1 - cy1, 0),
                                   max(cx0 - x0, 0), max(x1 - cx1, 0), cv2.BORDER_REPLICATE)
        out[i] = cv2.resize(patch, (size, size), interpolation=cv2.INTER_AREA)
    return out


def bench_crops(image: np.ndarray, counts: tuple[int, ...] = COUNTS, repeats: int = 30, seed: int = 0
                ) -> dict[int, tuple[float, float]]:
    """Median ms per frame of the verifier's crops and of the area-resize baseline, alternating on the same boxes."""
    rng = np.random.default_rng(seed)
    hgt, wid = image.shape[:2]
    out = {}
    for n in counts:
        ours, base = [], []
        for _ in range(repeats):
            boxes = random_proposals(n, wid, hgt, rng)
            t0 = time.perf_counter()
            crop_proposals(image, boxes)
            t1 = time.perf_counter()
            area_resize_crops(image, boxes)
            base.append(time.perf_counter() - t1)
            ours.append(t1 - t0)
        out[n] = (float(np.median(ours) * 1000.0), float(np.median(base) * 1000.0))
    return out
