"""Speed of the ACF detector's small-people mode (one upsampled octave, ``nOctUp = 1``) against the normal one.

Both variants of the same model run on the same frames, alternating frame by frame in one process, so the speed
ratio is not skewed by machine load. The variant comes from :func:`pdnav_core.eval.small_people.with_n_oct_up`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from pdnav_core.bench.acf import time_detectors
from pdnav_core.eval.small_people import with_n_oct_up


@dataclass
class SpeedComparison:
    """Median single-thread ms per frame of the normal and the small-people detector."""

    ms_normal: float
    ms_small: float
    frames: int

    @property
    def ratio(self) -> float:
        return self.ms_small / self.ms_normal


def compare_speed(model, frames: Sequence[np.ndarray], warmup: int = 3, fast: bool = True) -> SpeedComparison:
    """Time ``detect`` with ``nOctUp = 0`` and ``nOctUp = 1`` versions of ``model``, alternating frame by frame."""
    from pdnav_core.acf.detector import AcfDetector

    d0 = AcfDetector(with_n_oct_up(model, 0), fast=fast)
    d1 = AcfDetector(with_n_oct_up(model, 1), fast=fast)
    t0, t1 = time_detectors([d0, d1], frames, warmup)
    return SpeedComparison(ms_normal=t0.ms, ms_small=t1.ms, frames=len(t0.wall))
