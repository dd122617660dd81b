"""The probe's per-stage waits (``Probe(hops=True)``, what ``pdnav bench pipeline`` prints as ``wait <stage>``)."""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from pdnav.launch import Launcher
from pdnav.probe import Probe
from pdnav_core.schema import Detections, Frame, Proposals, Tracks


def test_waits_are_the_time_between_messages_less_the_stage_times(tmp_path: Path) -> None:
    site = f"probe{os.getpid()}"
    with Launcher(tmp_path / "logs", site=site) as launcher:
        keys, put = launcher.keys, launcher.session.put
        probe = Probe(launcher.endpoint, site, hops=True)
        try:
            time.sleep(1.0)  # the probe's subscriptions reach the router
            frame = Frame.from_rgb("cam0", 7, time.time(), np.zeros((48, 64, 3), np.uint8))
            boxes = np.array([[1.0, 2.0, 10.0, 20.0, 50.0]])
            timing = {"decode": 0.05, "acf": 0.10, "verify_decode": 0.02, "verify": 0.03, "track": 0.01}
            put(keys.cam("cam0", "frame"), frame.encode())
            time.sleep(0.4)
            put(keys.cam("cam0", "proposals"), Proposals("cam0", 7, frame.stamp, boxes, timing, [], frame).encode())
            time.sleep(0.2)
            put(keys.cam("cam0", "detections"), Detections("cam0", 7, frame.stamp, 64, 48, boxes, timing, []).encode())
            time.sleep(0.1)
            put(keys.tracks, Tracks(frame.stamp, "cam0", 7, [], timing).encode())
            deadline = time.time() + 10
            while probe.tracked() < 1 and time.time() < deadline:
                time.sleep(0.05)
            waits = probe.summary()["waits"]
        finally:
            probe.close()
    assert {stage: w["n"] for stage, w in waits.items()} == {"proposal": 1, "verifier": 1, "tracker": 1}
    # 0.4 s between frame and proposals less decode + acf (0.15 s); 0.2 s less 0.05 s; 0.1 s less 0.01 s
    for stage, expected in (("proposal", 250.0), ("verifier", 150.0), ("tracker", 90.0)):
        assert abs(waits[stage]["p50_ms"] - expected) < 60.0, (stage, waits[stage])
