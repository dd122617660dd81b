"""The verifier service refines the kept boxes' bottoms (as ``pdnav track --calibration`` does, by the same core
call), says so in ``Detections.foot_refined``, and does neither with ``--foot-model none``; the tracker takes
refined foot rows with their smaller noise."""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from conftest import require_path
from helpers import wait_until
from pdnav_core.io.frames import read_image
from pdnav_core.schema import Detections, Frame, Proposals
from pdnav_core.stream.tracking import LiveTracker
from pdnav_core.tracking.foot_refine import foot_refiner_of
from pdnav_core.tracking.presets import MOT_FOOT_CONVENTION
from pdnav.launch import Launcher
from pdnav.pipeline import DEMO_CALIBRATION


def _people(shared: Path) -> tuple[np.ndarray, np.ndarray]:
    """Frame 10 of TUD-Stadtmitte and its ground-truth people as detector-like boxes (bottoms 4% off)."""
    seq = require_path(shared / "datasets" / "mot15" / "TUD-Stadtmitte")
    gt = np.loadtxt(seq / "gt" / "gt.txt", delimiter=",", ndmin=2)
    g = gt[(gt[:, 0] == 10) & (gt[:, 6] >= 1)][:, 2:6]
    boxes = np.column_stack([g[:, :3], g[:, 3] * 1.04, np.full(len(g), 200.0)])
    return read_image(seq / "img1" / "000010.jpg"), boxes


def test_verifier_service_refines_bottoms_once_and_can_be_told_not_to(tmp_path: Path, shared: Path) -> None:
    rgb, boxes = _people(shared)
    frame = Frame.from_rgb("cam0", 1, time.time(), rgb)
    site = f"foot{os.getpid()}"
    got: dict[str, list[Detections]] = {"cam0": [], "cam1": []}
    with Launcher(tmp_path / "logs", site=site) as launcher:
        keys = launcher.keys
        launcher.start("verifier", ["--camera", "cam0"], "refining")
        launcher.start("verifier", ["--camera", "cam1", "--foot-model", "none"], "plain")
        def on_detections(sample) -> None:
            det = Detections.decode(sample.payload.to_bytes())
            got[det.camera].append(det)

        launcher.session.declare_subscriber(keys.cam("*", "detections"), on_detections)
        launcher.wait_alive(["refining", "plain"], timeout=180)
        for cam in got:
            frame.camera = cam
            launcher.session.put(keys.cam(cam, "proposals"), Proposals(cam, 1, frame.stamp, boxes, frame=frame).encode())
        assert wait_until(lambda: all(got.values()), 60), f"detections received: {got}"
        for name in ("refining", "plain"):
            assert launcher.procs[name].poll() is None, f"{name} died"
    refined, plain = got["cam0"][0], got["cam1"][0]
    assert refined.foot_refined and not plain.foot_refined
    assert len(plain.boxes) >= 3, "the verifier should keep these people"
    assert "foot_refine" in refined.timing and "foot_refine" not in plain.timing
    np.testing.assert_array_equal(refined.boxes[:, [0, 1, 2, 4]], plain.boxes[:, [0, 1, 2, 4]])  # top, columns kept
    # the service's bottoms are pdnav track's: the same core call on the same (decoded) frame
    want = foot_refiner_of("default").refine(frame.rgb(), plain.boxes, MOT_FOOT_CONVENTION)
    np.testing.assert_allclose(refined.boxes, want, rtol=0, atol=0.05)
    moved = plain.boxes[:, 1] + plain.boxes[:, 3] - (refined.boxes[:, 1] + refined.boxes[:, 3])
    assert np.median(moved) > 0.01 * np.median(plain.boxes[:, 3]), "the 4% too low bottoms should move up"


def test_tracker_takes_refined_foot_rows_with_their_own_noise() -> None:
    from pdnav_core.geometry import load_calibrations

    cals = load_calibrations(DEMO_CALIBRATION)
    box = np.array([[300.0, 215.0, 40.0, 85.0, 0.9]])
    spread = {}
    for refined in (False, True):
        live = LiveTracker(cals, confirmed_only=False)
        msg = live.fuse(Detections(next(iter(cals)), 1, 100.0, 768, 576, box, foot_refined=refined), None, 100.0)
        live.tracker.flush()
        spread[refined] = np.trace(live.tracker.tracks_at(100.0)[0].cov)
        assert msg is not None
    p = live.tracker.params
    assert p.refined_floor_noise.height_frac < p.floor_noise.height_frac
    assert spread[True] < 0.8 * spread[False]
