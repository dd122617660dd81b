"""Single-thread timing of ACF detectors on the same frames, alternating detector by detector on every frame, so
that the ratios between them are not skewed by the load of a shared machine (``pdnav bench acf``)."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from pdnav_core.errors import InputError


@dataclass
class DetectorTiming:
    """Per-frame wall and CPU seconds of one detector (frames after the warm-up) and the boxes it found."""

    wall: list[float]
    cpu: list[float]
    boxes: int = 0

    @property
    def ms(self) -> float:
        """Median wall-clock ms per frame."""
        return 1000 * float(np.median(self.wall))

    @property
    def cpu_ms(self) -> float:
        """Median CPU ms per frame."""
        return 1000 * float(np.median(self.cpu))


def time_detectors(detectors: Sequence, frames: Sequence[np.ndarray], warmup: int = 3) -> list[DetectorTiming]:
    """Time ``detect`` of every detector on every frame, all detectors on one frame before the next frame."""
    if len(frames) <= warmup:
        raise InputError(f"need more than {warmup} frames to time, got {len(frames)}")
    out = [DetectorTiming([], []) for _ in detectors]
    for i, rgb in enumerate(frames):
        for det, t in zip(detectors, out):
            t0, c0 = time.perf_counter(), time.process_time()
            n = det.detect(rgb).shape[0]
            if i >= warmup:
                t.wall.append(time.perf_counter() - t0)
                t.cpu.append(time.process_time() - c0)
                t.boxes += n
    return out
