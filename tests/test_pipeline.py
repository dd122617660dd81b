"""The five services as processes on a local router with the real ACF and CNN verifier, on TUD-Stadtmitte:
tracks and plans come out; a verifier killed with SIGKILL mid-stream and started again is recovered from
while the rest keeps running, and the frames lost meanwhile are counted; corrupt JPEG, truncated msgpack,
a wrong schema version, a 50 MB payload and a message on the wrong key are logged and counted by the
proposal stage, which keeps going; every service stops cleanly on SIGTERM.

The verifier is the shipped one (``PDNAV_TEST_VERIFIER`` names another checkpoint to test with); the ACF
model is the shipped one, or the toolbox's INRIA detector until that exists.
"""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import msgpack
import numpy as np
import zenoh

from helpers import wait_until
from pdnav_core.paths import MODELS_DIR, shared_root
from pdnav_core.schema import SCHEMA_VERSION, Frame
from pdnav.launch import Launcher
from pdnav.pipeline import DEMO_DIR
from pdnav.probe import Probe
from tests.conftest import require_path


def _models() -> tuple[str, str]:
    acf = MODELS_DIR / "acf_default.npz"
    acf_spec = "default" if acf.exists() else str(require_path(shared_root() / "models/toolbox/AcfInriaDetector.mat"))
    verifier = os.environ.get("PDNAV_TEST_VERIFIER") or str(require_path(MODELS_DIR / "verifier_default.pt"))
    return acf_spec, verifier


def _counter(probe: Probe, service: str, name: str, group: str = "counters") -> int:
    with probe.lock:
        return sum(int(getattr(s, group).get(name, 0)) for (svc, _), s in probe.stats.items() if svc == service)


def _tracks_after(probe: Probe, t: float) -> int:
    with probe.lock:
        return sum(1 for arrival, _, _, _ in probe.arrivals if arrival > t)


def test_pipeline_survives_verifier_kill_and_bad_frames(tmp_path: Path, shared: Path) -> None:
    acf, verifier = _models()
    tud = require_path(shared / "datasets" / "mot15" / "TUD-Stadtmitte")
    site = f"pipe{os.getpid()}"
    services = {
        "proposal0": ("proposal", ["--acf-model", acf]),
        "verifier0": ("verifier", ["--verifier-model", verifier]),
        "tracker": ("tracker", ["--calibration", str(DEMO_DIR / "tud_stadtmitte_calibration.yaml")]),
        "planner": ("planner", ["--map", str(DEMO_DIR / "tud_stadtmitte_map.yaml"), "--start=2,1,0", "--goal=18,12"]),
    }
    with Launcher(tmp_path / "logs", site=site) as launcher:
        keys = launcher.keys
        for name, (service, args) in services.items():
            launcher.start(service, args, name)
        probe = Probe(launcher.endpoint, site)
        try:
            launcher.wait_alive(list(services), timeout=120)
            launcher.start("ingest", [str(tud), "--calibration",
                                      str(DEMO_DIR / "tud_stadtmitte_calibration.yaml"), "--fps", "6", "--loop"])
            assert wait_until(lambda: probe.tracked() >= 10, 60), "no tracks from the running pipeline"

            # bad input on the frame keys: the proposal stage must count each and go on
            block = zenoh.CongestionControl.BLOCK
            corrupt = Frame.from_rgb("bad", 0, time.time(), np.zeros((64, 64, 3), np.uint8))
            corrupt.data = corrupt.data[:30] + bytes(200)
            wrong = Frame.from_rgb("cam9", 0, time.time(), np.zeros((64, 64, 3), np.uint8))
            bad = [
                (keys.cam("bad", "frame"), corrupt.encode()),  # corrupt JPEG
                (keys.cam("cam0", "frame"), corrupt.encode()[:-40]),  # truncated msgpack
                (keys.cam("cam0", "frame"), msgpack.packb({"v": SCHEMA_VERSION + 1, "type": "frame"})),  # version
                (keys.cam("cam0", "frame"), bytes(50_000_000)),  # 50 MB
                (keys.cam("cam0", "frame"), wrong.encode()),  # a camera's frame on another camera's key
            ]
            for key, payload in bad:  # spaced out: a latest-wins ring would keep only the newest of a burst
                launcher.session.put(key, payload, congestion_control=block)
                time.sleep(0.6)
            assert wait_until(lambda: _counter(probe, "proposal", "schema", "errors") >= 5, 20), probe.summary()

            # kill -9 the verifier mid-stream; everything else keeps running; a new one takes over
            launcher.stop("verifier0", signal.SIGKILL)
            killed = time.time()
            time.sleep(2.0)
            for name in ("ingest", "proposal0", "tracker", "planner"):
                assert launcher.procs[name].poll() is None, f"{name} died after the verifier was killed"
            launcher.start("verifier", ["--verifier-model", verifier], "verifier0")
            launcher.wait_alive(["verifier0"], timeout=120)
            restarted = time.time()
            assert wait_until(lambda: _tracks_after(probe, restarted) >= 5, 60), "no tracks after the restart"
            assert wait_until(lambda: _counter(probe, "tracker", "dropped") > 0, 10), \
                f"frames lost while the verifier was down ({restarted - killed:.1f} s) not counted"
            assert probe.plans > 0
            for name in ("ingest", "proposal0", "tracker", "planner"):
                assert launcher.procs[name].poll() is None, f"{name} died"
        finally:
            probe.close()
        for name in ("ingest", "proposal0", "verifier0", "tracker", "planner"):
            assert launcher.stop(name) == 0, f"{name} did not exit cleanly on SIGTERM"
    log = (tmp_path / "logs" / "proposal0.log").read_text()
    assert "corrupt JPEG" in log and "exceeds the limit" in log and "unsupported schema version" in log


def test_pdnav_run_writes_video_and_timing(tmp_path: Path, shared: Path) -> None:
    """The demo command end to end (on a TUD clip, since the demo video is a system package)."""
    import json
    import subprocess
    import sys

    import cv2

    acf, verifier = _models()
    tud = require_path(shared / "datasets" / "mot15" / "TUD-Stadtmitte")
    out = tmp_path / "demo"
    cmd = [sys.executable, "-m", "pdnav.cli.main", "run", str(tud), "--out-dir", str(out),
           "--max-frames", "40", "--acf-model", acf, "--verifier-model", verifier, "--no-viewer",
           "--calibration", str(DEMO_DIR / "tud_stadtmitte_calibration.yaml"),
           "--map", str(DEMO_DIR / "tud_stadtmitte_map.yaml"), "--start=2,1,0", "--goal=18,12"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    timing = json.loads((out / "timing.json").read_text())
    assert timing["frames_tracked"] > 0 and timing["plans"] > 0
    assert {"acf", "verify", "track"} <= set(timing["stages"])
    assert timing["latency_capture_to_tracks"]["n"] == timing["frames_tracked"]
    video = cv2.VideoCapture(str(out / "annotated.mp4"))
    ok, first = video.read()
    assert ok and first.shape == (480, 640, 3)
    assert "latency capture -> tracks" in proc.stdout


def test_proposal_workers_get_the_acf_threads_asked_for(tmp_path: Path) -> None:
    """PipelineSpec.acf_threads reaches every proposal worker's command line (and parses there); None leaves the
    service's own default."""
    import argparse

    from pdnav.cli.config_args import add_config_args, config_from_args
    from pdnav.pipeline import PipelineSpec, _services
    from services.proposal import ProposalConfig

    parser = argparse.ArgumentParser()
    add_config_args(parser, ProposalConfig)

    def proposal_args(**kw: object) -> list[list[str]]:
        return [args for service, _, args in _services(PipelineSpec("in", tmp_path, proposal_workers=2, **kw))
                if service == "proposal"]

    assert all("--acf-threads" not in args for args in proposal_args())
    for args in proposal_args(acf_threads=1):
        assert args[args.index("--acf-threads") + 1] == "1"
        assert config_from_args(ProposalConfig, parser.parse_args(args)).acf_threads == 1
