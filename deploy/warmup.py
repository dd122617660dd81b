"""Run once while building deploy/Dockerfile: import what the services import (so their byte code is written
into the image, and only theirs) and compile the ACF detector's numba kernels into numba's cache, so that no
container spends its first seconds on either. Numba recompiles by itself on a CPU of another kind. Then, as a
check of the slimmed venv (deploy/slim_venv.py) and without writing byte code, the default verifier on both of
its back-ends (TorchScript, ONNX Runtime int8) and the foot-row refinement as the verifier service warms them up."""

from __future__ import annotations

import sys

import foxglove  # noqa: F401  (pdnav serve foxglove)
import numpy as np
import onnxruntime  # noqa: F401  (the verifier's int8 backend, imported when chosen)

import pdnav.cli.main  # noqa: F401  (the entry point, and through it every `pdnav serve` service module)
import services.ingest  # noqa: F401
import services.planner  # noqa: F401
import services.tracker  # noqa: F401
import services.verifier  # noqa: F401
import services.viewer  # noqa: F401
import pdnav_core.verifier.runtime  # noqa: F401  (torch)
from pdnav_core.acf import load_detector
from pdnav_core.tracking.foot_refine import foot_refiner_of
from pdnav_core.verifier import load_verifier
from services.proposal import WARMUP_IMAGE


def main() -> None:
    boxes = load_detector("default").detect(WARMUP_IMAGE)
    assert isinstance(boxes, np.ndarray) and boxes.shape[1:] == (5,), boxes.shape
    sys.dont_write_bytecode = True  # what only this check imports (the TorchScript compile's sympy: 18 MB)
    box = np.array([[10.0, 10.0, 60.0, 120.0, 100.0]])
    for backend in ("torch", "int8"):
        scored = load_verifier("default", backend=backend).verify(WARMUP_IMAGE, box)
        assert scored.shape[1:] == (5,) and np.isfinite(scored).all(), (backend, scored)
    refined = foot_refiner_of("default").refine(WARMUP_IMAGE, box)
    assert refined.shape == box.shape and np.isfinite(refined).all(), refined


if __name__ == "__main__":
    main()
