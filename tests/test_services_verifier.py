"""The verifier service crops only the proposals whose fate the CNN decides (``Verifier.cnn_candidates``)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from conftest import require_path
from pdnav_core.acf import load_detector
from pdnav_core.io.frames import read_image
from pdnav_core.verifier import load_verifier


def test_only_proposals_above_the_veto_threshold_reach_the_cnn(shared: Path) -> None:
    img1 = require_path(shared / "datasets" / "mot15" / "TUD-Stadtmitte" / "img1")
    verifier = load_verifier("default", mode="fused", backend="torch")
    verifier.fusion = replace(verifier.fusion, veto=True)  # the CNN may only lower a score
    verifier.threshold = 30.0
    detector = load_detector("large")
    skipped = 0
    for path in sorted(img1.glob("*.jpg"))[::40]:
        rgb = read_image(path)
        boxes = detector.detect(rgb)
        cand = verifier.cnn_candidates(boxes)
        skipped += len(boxes) - len(cand)
        full, kept = verifier.verify(rgb, boxes), verifier.verify(rgb, cand)
        assert kept.shape == full.shape
        np.testing.assert_allclose(kept, full, rtol=0, atol=1e-4)
    assert skipped > 0  # these frames have proposals below the threshold
    assert len(verifier.cnn_candidates(np.empty((0, 5)))) == 0  # nothing to verify: the service skips the decode

    low = np.array([[10.0, 10.0, 40.0, 100.0, verifier.threshold - 1.0]])
    assert len(verifier.cnn_candidates(low)) == 0
    two_sided = replace(verifier.fusion, veto=False)
    verifier.fusion = two_sided  # the CNN may lift a proposal: every one goes to it
    assert len(verifier.cnn_candidates(low)) == 1
    verifier.fusion, verifier.threshold = replace(two_sided, veto=True), None
    assert len(verifier.cnn_candidates(low)) == 1
    verifier.mode = "paper"  # paper mode: the calibrated ACF threshold unless one is set
    assert len(verifier.cnn_candidates(np.array([[10.0, 10.0, 40.0, 100.0, verifier.paper_threshold - 1.0]]))) == 0
