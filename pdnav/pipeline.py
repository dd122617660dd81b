"""The whole pipeline on this machine: router in-process, the five services as processes, a Probe.

``run_pipeline`` is what ``pdnav run`` (the demo) and ``pdnav bench pipeline`` share.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from pdnav_core.bench.foxglove_client import FoxgloveClient
from pdnav_core.bench.viewer_page import PagePoller
from pdnav_core.errors import PdnavError
from pdnav_core.paths import PACKAGE_DIR
from pdnav.launch import Launcher
from pdnav.probe import Probe

DEMO_DIR = PACKAGE_DIR / "data" / "demo"
DEMO_CALIBRATION = DEMO_DIR / "vtest_calibration.yaml"
DEMO_MAP = DEMO_DIR / "vtest_map.yaml"
DEMO_START = (-2.5, -5.0, 1.2)
DEMO_GOAL = (8.0, 12.0)


@dataclass
class PipelineSpec:
    """What to run; every field has the demo's default."""

    input: str
    out_dir: Path
    camera: str = "cam0"
    calibration: Path = DEMO_CALIBRATION
    map_yaml: Path = DEMO_MAP
    start: tuple[float, float, float] = DEMO_START
    goal: tuple[float, float] = DEMO_GOAL
    acf_model: str = "default"
    acf_threads: int | None = None
    """Threads of each proposal worker's per-frame detection (``pdnav serve proposal --acf-threads``); None = the
    service's default."""
    verifier_model: str = "default"
    foot_model: str = "default"
    """The verifier's foot-row refinement (``pdnav serve verifier --foot-model``; 'none': off)."""
    proposal_workers: int = 1
    verifier_workers: int = 1
    pace: str = "realtime"
    fps: float | None = None
    loop: bool = False
    max_frames: int = 0
    max_in_flight: int = 0
    duration: float = 0.0
    warmup: float = 0.0
    video: Path | None = None
    video_fps: float = 10.0
    site: str = "default"
    hops: bool = False
    """Also time each frame's waits between stages (``Probe`` ``hops``: it subscribes to frames, proposals and
    detections)."""
    extra_env: dict[str, str] = field(default_factory=dict)
    viewer: bool = False
    viewer_port: int = 8765
    viewer_page: bool = False
    """With ``viewer``: also load the page like one open browser tab does (``pdnav_core.bench.viewer_page``)."""
    foxglove: bool = False
    """Also run the live Foxglove server (``pdnav serve foxglove``) on 127.0.0.1:``foxglove_port``."""
    foxglove_port: int = 8766
    foxglove_client: bool = False
    """With ``foxglove``: also subscribe to every channel like one open Foxglove app does
    (``pdnav_core.bench.foxglove_client``)."""


def _services(spec: PipelineSpec) -> list[tuple[str, str, list[str]]]:
    """(service, instance name, arguments) of every service but ingest."""
    out = []
    for i in range(spec.proposal_workers):
        threads = [] if spec.acf_threads is None else ["--acf-threads", str(spec.acf_threads)]
        out.append(("proposal", f"proposal{i}", ["--acf-model", spec.acf_model, *threads, "--workers",
                                                 str(spec.proposal_workers), "--worker-index", str(i)]))
    for i in range(spec.verifier_workers):
        out.append(("verifier", f"verifier{i}", ["--verifier-model", spec.verifier_model, "--foot-model",
                                                 spec.foot_model, "--workers", str(spec.verifier_workers),
                                                 "--worker-index", str(i)]))
    out.append(("tracker", "tracker", ["--calibration", str(spec.calibration)]))
    out.append(("planner", "planner", ["--map", str(spec.map_yaml), "--start=" + ",".join(map(str, spec.start)),
                                       "--goal=" + ",".join(map(str, spec.goal))]))
    if spec.viewer:
        out.append(("viewer", "viewer", ["--port", str(spec.viewer_port), "--map", str(spec.map_yaml)]))
    if spec.foxglove:
        out.append(("foxglove", "foxglove", ["--port", str(spec.foxglove_port), "--map", str(spec.map_yaml),
                                             "--calibration", str(spec.calibration)]))
    return out


def ingest_args(spec: PipelineSpec) -> list[str]:
    """The arguments of ``pdnav serve ingest`` that play ``spec``'s input."""
    args = [spec.input, "--camera", spec.camera, "--calibration", str(spec.calibration),
            "--pace", spec.pace]
    if spec.fps:
        args += ["--fps", str(spec.fps)]
    if spec.loop:
        args.append("--loop")
    if spec.max_frames:
        args += ["--max-frames", str(spec.max_frames)]
    if spec.max_in_flight:
        args += ["--max-in-flight", str(spec.max_in_flight)]
    return args


def run_pipeline(spec: PipelineSpec, log: Any = print,
                 on_tick: Callable[[Launcher, Probe], None] | None = None) -> dict[str, Any]:
    """Start everything, play the input (until it ends, or for ``duration`` s), return the Probe summary.

    With ``duration`` the figures cover the frames tracked after the first ``warmup`` seconds. ``on_tick``
    is called with the launcher and the probe every 0.2 s while the input plays (the soak run samples there)."""
    spec.out_dir.mkdir(parents=True, exist_ok=True)
    with Launcher(spec.out_dir / "logs", site=spec.site) as launcher:
        probe = Probe(launcher.endpoint, spec.site, spec.video, spec.video_fps, str(spec.calibration),
                      str(spec.map_yaml), spec.start[:2], hops=spec.hops)
        page = client = None
        try:
            names = []
            for service, name, args in _services(spec):
                launcher.start(service, args, name, env=spec.extra_env)
                names.append(name)
            log(f"starting {', '.join(names)} (router {launcher.endpoint}, logs in {launcher.log_dir})")
            launcher.wait_alive(names, timeout=180)
            if spec.viewer:
                log(f"viewer: http://127.0.0.1:{spec.viewer_port}/")
                page = PagePoller(f"http://127.0.0.1:{spec.viewer_port}/") if spec.viewer_page else None
            if spec.foxglove:
                log(f"foxglove: ws://127.0.0.1:{spec.foxglove_port}")
                client = FoxgloveClient(f"ws://127.0.0.1:{spec.foxglove_port}") if spec.foxglove_client else None
            t0 = time.time()
            ingest = launcher.start("ingest", ingest_args(spec), "ingest", env=spec.extra_env)
            while ingest.poll() is None:
                if spec.duration and time.time() - t0 > spec.warmup + spec.duration:
                    break
                for name in names:
                    if launcher.procs[name].poll() is not None:
                        raise PdnavError(f"service {name} died (status {launcher.procs[name].returncode}); "
                                         f"see {launcher.log_dir / (name + '.log')}")
                if on_tick is not None:
                    on_tick(launcher, probe)
                time.sleep(0.2)
            launcher.stop("ingest")
            if ingest.returncode not in (0, -15):
                raise PdnavError(f"ingest failed (status {ingest.returncode}); see {launcher.log_dir / 'ingest.log'}")
            _drain(probe)
            time.sleep(1.2)  # one more stats period from every service
            summary = probe.summary(since=t0 + spec.warmup if spec.duration else 0.0)
            if page is not None:
                summary["viewer_page"] = {"rounds": page.rounds, "frames": page.frames, "failures": page.failures}
            if client is not None:
                summary["foxglove_client"] = {"messages": dict(client.counts), "failures": client.failures}
        finally:
            if page is not None:
                page.close()
            if client is not None:
                client.close()
            probe.close()
    summary["video"] = str(spec.video) if spec.video else None
    summary["video_frames"] = probe.written
    return summary


def _drain(probe: Probe, idle: float = 2.0, limit: float = 30.0) -> None:
    """Wait until no new tracks arrived for ``idle`` seconds (the pipeline has emptied)."""
    start, last, count = time.time(), time.time(), probe.tracked()
    while time.time() - last < idle and time.time() - start < limit:
        time.sleep(0.1)
        if probe.tracked() != count:
            count, last = probe.tracked(), time.time()
