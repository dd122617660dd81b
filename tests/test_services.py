"""Services on a local router (no detector models needed): the tracker and planner turn detections into
tracks and a plan, the outside client (zenoh + msgpack only) gets them and sets the goal, every kind of bad
input is logged and counted while the services keep running, a service is alive only once it receives; plus
the worker share's counting and Zenoh configuration precedence as plain units."""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import msgpack
import numpy as np
import pytest
import zenoh

from helpers import wait_until
from pdnav_core.errors import ConfigError
from pdnav_core.schema import SCHEMA_VERSION, Detections, Frame, Goal
from services.common import zenoh_config_dict
from pdnav.launch import Launcher
from pdnav.pipeline import DEMO_CALIBRATION, DEMO_MAP
from pdnav.probe import Probe

REPO = Path(__file__).resolve().parents[1]


def _walker(seq: int) -> np.ndarray:
    """One person walking right across the demo camera's view (1-based [x, y, w, h, score])."""
    u = 200.0 + 6.0 * seq
    return np.array([[u - 20.0, 215.0, 40.0, 85.0, 0.9]])


def _stat(probe: Probe, service: str, name: str, group: str = "counters") -> int:
    with probe.lock:
        for (svc, _inst), s in probe.stats.items():
            if svc == service:
                return int(getattr(s, group).get(name, 0))
    return 0


def test_tracker_planner_outside_client_and_bad_input(tmp_path: Path) -> None:
    site = f"svc{os.getpid()}"
    with Launcher(tmp_path / "logs", site=site) as launcher:
        keys = launcher.keys
        launcher.start("tracker", ["--calibration", str(DEMO_CALIBRATION)])
        launcher.start("planner", ["--map", str(DEMO_MAP), "--start=-2.5,-5,0"])
        probe = Probe(launcher.endpoint, site)
        try:
            launcher.wait_alive(["tracker", "planner"])
            client = subprocess.Popen(
                [sys.executable, str(REPO / "examples" / "outside_client.py"), "--connect", launcher.endpoint,
                 "--site", site, "--goal", "8,12", "--timeout", "60"],
                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            )
            block = zenoh.CongestionControl.BLOCK  # DROP may drop a 50 MB message's fragments
            det_pub = launcher.session.declare_publisher(keys.cam("cam0", "detections"), congestion_control=block)
            goal_pub = launcher.session.declare_publisher(keys.goal)
            order = list(range(60))
            order[10], order[11] = order[11], order[10]  # out of order: the tracker must restore it
            order.remove(20)  # lost upstream and reported so: no waiting
            t0 = time.time()
            for seq in order:
                stamp = t0 + 0.05 * seq
                skipped = [20] if seq == 21 else []
                det_pub.put(Detections("cam0", seq, stamp, 768, 576, _walker(seq), {"acf": 0.01}, skipped).encode())
                time.sleep(max(0.0, stamp + 0.05 - time.time()))
            bad = [
                msgpack.packb({"v": SCHEMA_VERSION, "type": "detections", "camera": "cam0"})[:-3],  # truncated
                msgpack.packb({"v": SCHEMA_VERSION + 7, "type": "detections"}),  # wrong version
                b"\x00" * 50_000_000,  # 50 MB
                Frame.from_rgb("cam0", 1, time.time(), np.zeros((8, 8, 3), np.uint8)).encode(),  # wrong type here
                Detections("cam1", 99, time.time(), 768, 576, _walker(0)).encode(),  # camera != key's camera
            ]
            for payload in bad:
                det_pub.put(payload)
            goal_pub.put(b"\x92\x01")  # not a map
            for seq in range(60, 80):  # the tracker still works after the bad input
                det_pub.put(Detections("cam0", seq, time.time(), 768, 576, _walker(seq)).encode())
                time.sleep(0.05)
            out, err = client.communicate(timeout=60)
            logs = tmp_path / "logs"
            tracker_log = (logs / "tracker.log").read_text
            assert wait_until(lambda: _stat(probe, "tracker", "schema", "errors") >= 5, 5), tracker_log()
            assert wait_until(lambda: _stat(probe, "planner", "schema", "errors") >= 1, 5), probe.summary()
        finally:
            probe.close()
        for name in ("tracker", "planner"):
            assert launcher.procs[name].poll() is None, f"{name} died"
            assert launcher.stop(name) == 0, f"{name} did not stop cleanly on SIGTERM"
    assert client.returncode == 0, f"outside client failed: {out} {err}"
    result = json.loads(out.strip().splitlines()[-1])
    assert result["plan_for_goal"]["status"] == "ok" and result["plan_for_goal"]["waypoints"] >= 2
    assert result["tracks_messages"] > 0 and result["bad_messages"] == 0
    with probe.lock:
        arrivals = list(probe.arrivals)
    seqs = [seq for _, _, _, seq in arrivals]
    assert seqs == sorted(seqs) and 10 in seqs and 11 in seqs, "the tracker did not restore the frame order"
    assert 20 not in seqs and len(seqs) == 79
    assert _stat(probe, "tracker", "dropped") == 1 and _stat(probe, "tracker", "late") == 0
    log = (tmp_path / "logs" / "tracker.log").read_text()
    assert "exceeds the limit" in log and "unsupported schema version" in log and "for camera 'cam1'" in log


def test_tracks_follow_the_walker(tmp_path: Path) -> None:
    """Positions and velocity of the published track match the synthetic walker (moving +x, about 2 m/s)."""
    site = f"trk{os.getpid()}"
    with Launcher(tmp_path / "logs", site=site) as launcher:
        launcher.start("tracker", ["--calibration", str(DEMO_CALIBRATION)])
        probe = Probe(launcher.endpoint, site)
        got = []
        launcher.session.declare_subscriber(launcher.keys.tracks, lambda s: got.append(s.payload.to_bytes()))
        try:
            launcher.wait_alive(["tracker"])
            pub = launcher.session.declare_publisher(launcher.keys.cam("cam0", "detections"))
            t0 = time.time() - 4.0  # sent 5x faster than stamped: start in the past, never ahead of the clock
            for seq in range(40):
                pub.put(Detections("cam0", seq, t0 + 0.1 * seq, 768, 576, _walker(seq)).encode())
                time.sleep(0.02)
            assert wait_until(lambda: len(got) >= 40, 10)
        finally:
            probe.close()
    from pdnav_core.schema import Tracks

    last = Tracks.decode(got[-1])
    assert len(last.tracks) == 1
    track = last.tracks[0]
    assert 0.5 < track.vx < 4.0 and abs(track.vy) < 1.0, track
    assert track.cov.shape == (2, 2) and np.all(np.linalg.eigvalsh(track.cov) > 0)


def test_a_service_is_alive_only_once_it_receives() -> None:
    """A service's liveliness token is declared by ``run``, after its consumers: not before, and a message
    published the moment the token appears is processed (no waiting for the subscription)."""
    import threading

    from services.common import ServiceRuntime, ZenohOptions, free_port, open_router, token_exists

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = open_router(endpoint)
    try:
        for attempt in range(3):
            name = f"r{attempt}"
            zenoh = ZenohOptions(instance=name, site=f"ready{os.getpid()}", prefix="pdnav", zenoh_mode="client",
                                 connect=(endpoint,))
            rt = ServiceRuntime("ready", zenoh)
            got: list[bytes] = []
            rt.consume(rt.keys.goal, lambda _key, payload: got.append(payload))
            alive = threading.Event()
            watch = router.liveliness().declare_subscriber(rt.keys.alive("ready", name), lambda _s: alive.set())
            assert not token_exists(router, rt.keys.alive("ready", name), 0.3), "alive before it runs"
            thread = threading.Thread(target=rt.run, daemon=True)
            thread.start()
            try:
                assert alive.wait(10), "no liveliness token once running"
                router.put(rt.keys.goal, b"first")
                assert wait_until(lambda: got == [b"first"], 5), f"attempt {attempt}: the first message was lost"
            finally:
                rt.stop.set()
                thread.join(10)
                watch.undeclare()
    finally:
        router.close()


def test_zenoh_config_precedence(tmp_path: Path) -> None:
    cfg_file = tmp_path / "z.json5"
    cfg_file.write_text("{ mode: 'client', connect: { endpoints: ['tcp/10.0.0.1:7447'] }, // comment\n }")
    env = {"ZENOH_CONFIG": str(cfg_file), "PDNAV_ZENOH_CONNECT": "tcp/10.0.0.2:7447, tcp/10.0.0.3:7447"}
    cfg = zenoh_config_dict(env=env)
    assert cfg["mode"] == "client" and cfg["connect"]["endpoints"] == ["tcp/10.0.0.2:7447", "tcp/10.0.0.3:7447"]
    assert cfg["scouting"]["multicast"]["enabled"] is False
    cfg = zenoh_config_dict(mode="peer", listen=["tcp/127.0.0.1:0"], env={**env, "PDNAV_ZENOH_MODE": "router"})
    assert cfg["mode"] == "peer" and cfg["listen"]["endpoints"] == ["tcp/127.0.0.1:0"]
    assert zenoh_config_dict(env={"PDNAV_ZENOH_MULTICAST": "1"})["scouting"]["multicast"]["enabled"] is True
    with pytest.raises(ConfigError, match="mode"):
        zenoh_config_dict(mode="satellite", env={})
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: ")
    with pytest.raises(ConfigError, match="JSON5"):
        zenoh_config_dict(path=bad, env={})


def test_service_command_lines_give_their_configs(monkeypatch, capsys) -> None:
    """``pdnav serve <service>`` is generated from the service's config: with no option given it is the config's
    own defaults (the verifier's worker share included), each option sets its field, a repeated option replaces
    the default from the environment, and a value the config refuses exits 2 before any session opens."""
    from pdnav.cli.config_args import config_from_args
    from pdnav.cli.main import build_parser, main
    from pdnav.cli.serve import SERVICES

    monkeypatch.setenv("PDNAV_ZENOH_CONNECT", "tcp/10.0.0.9:7447")
    parser = build_parser()
    required = {"ingest": {"input": "in.mp4"}, "planner": {"map": "map.yaml"}}
    argv = {"ingest": ["in.mp4"], "planner": ["--map", "map.yaml"]}
    for name, (config, _serve, _help) in SERVICES.items():
        got = config_from_args(config, parser.parse_args(["serve", name, *argv.get(name, [])]))
        assert got == config(**required.get(name, {})), name
    verifier = config_from_args(SERVICES["verifier"][0], parser.parse_args(
        ["serve", "verifier", "--verifier-model", "w.pt", "--verifier-mode", "fused", "--workers", "auto",
         "--zenoh-mode", "client", "--connect", "tcp/10.0.0.1:7447", "--connect", "tcp/10.0.0.2:7447"]))
    assert (verifier.verifier_model, verifier.verifier_mode, verifier.workers.workers) == ("w.pt", "fused", "auto")
    assert verifier.workers.gap_patience == 8 and verifier.zenoh.zenoh_mode == "client"
    assert verifier.zenoh.connect == ("tcp/10.0.0.1:7447", "tcp/10.0.0.2:7447")
    assert config_from_args(SERVICES["tracker"][0], parser.parse_args(["serve", "tracker"])).zenoh.connect == (
        "tcp/10.0.0.9:7447",)
    planner = config_from_args(SERVICES["planner"][0], parser.parse_args(
        ["serve", "planner", "--map", "m.yaml", "--start=1,2", "--goal=3,4.5"]))
    assert (planner.start, planner.goal) == ((1.0, 2.0), (3.0, 4.5))
    for bad, message in ((["proposal", "--workers", "2", "--worker-index", "2"], "--worker-index must be in"),
                         (["proposal", "--workers", "many"], "expected a number of workers or 'auto'"),
                         (["planner", "--map", "m.yaml", "--start=1,2,3,4"], "--start: expected 2 or 3"),
                         (["ingest", "in.mp4", "--jpeg-quality", "0"], "--jpeg-quality must be 1-100")):
        assert main(["serve", *bad]) == 2, bad
        assert message in capsys.readouterr().err, bad


def test_goal_message_is_plain_msgpack() -> None:
    """What the outside client sends is exactly what the planner decodes."""
    raw = msgpack.packb({"v": 1, "type": "goal", "stamp": 1.0, "x": 8.0, "y": 12})
    goal = Goal.decode(raw)
    assert (goal.x, goal.y) == (8.0, 12.0)


def test_ingest_folder_and_video_with_a_corrupt_image(tmp_path: Path) -> None:
    import cv2

    from pdnav_core.schema import CameraInfo

    folder = tmp_path / "frames"
    folder.mkdir()
    for i in range(7):
        img = np.full((48, 64, 3), 20 * i, np.uint8)
        if i == 3:
            (folder / f"{i:06d}.png").write_bytes(b"\x89PNG broken")
        else:
            cv2.imwrite(str(folder / f"{i:06d}.png"), img)
    video = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (64, 48))
    for i in range(5):
        writer.write(np.full((48, 64, 3), 40 * i, np.uint8))
    writer.release()
    site = f"ing{os.getpid()}"
    with Launcher(tmp_path / "logs", site=site) as launcher:
        frames: list[bytes] = []
        infos: list[bytes] = []
        for kind, sink in (("frame", frames), ("info", infos)):
            launcher.session.declare_subscriber(launcher.keys.cam("*", kind),
                                                lambda s, sink=sink: sink.append(s.payload.to_bytes()))
        common = ["--pace", "max", "--calibration", str(DEMO_CALIBRATION), "--calibration-camera", "cam0"]
        launcher.start("ingest", [str(folder), "--camera", "folder", *common], "ingest_folder")
        launcher.start("ingest", [str(video), "--camera", "video", "--encoding", "bgr8", *common],
                       "ingest_video")
        for name in ("ingest_folder", "ingest_video"):
            assert launcher.procs[name].wait(60) == 0, (tmp_path / "logs" / f"{name}.log").read_text()
        time.sleep(0.3)
    got = [Frame.decode(b) for b in frames]
    by_cam = {cam: [f.seq for f in got if f.camera == cam] for cam in ("folder", "video")}
    assert by_cam == {"folder": [0, 1, 2, 4, 5, 6], "video": [0, 1, 2, 3, 4]}  # the corrupt image leaves a gap
    assert all(f.rgb().shape == (48, 64, 3) for f in got)
    assert {CameraInfo.decode(b).camera for b in infos} == {"folder", "video"}
    assert "cannot decode image" in (tmp_path / "logs" / "ingest_folder.log").read_text()


def test_worker_share_counts_only_its_own_losses() -> None:
    """A verifier (patience 8) whose input skips numbers the proposal stage already reported lost does not
    count them again, but does count the ones it lost itself; K=2 workers split the stream by parity."""
    from types import SimpleNamespace

    from services.common import Stats
    from services.workers import Share, WorkerOptions

    rt = SimpleNamespace(stats=Stats())
    share = Share(WorkerOptions(gap_patience=8))
    assert share.account(rt, "c", 0, time.time()) == []
    assert share.account(rt, "c", 3, time.time(), known=[1]) == [1]  # 1 reported upstream, 2 lost here
    for seq in range(4, 12):
        share.account(rt, "c", seq, time.time())
    assert rt.stats.counters["dropped"] == 1  # only 2, declared once 8 later frames arrived
    pair = [Share(WorkerOptions(workers=2, worker_index=i)) for i in (0, 1)]
    assert [[s for s in range(6) if w.owns(s)] for w in pair] == [[0, 2, 4], [1, 3, 5]]


def test_two_proposal_workers_share_a_stream(tmp_path: Path) -> None:
    """K=2 proposal workers: every frame is processed exactly once while they keep up."""
    import cv2

    from pdnav_core.paths import MODELS_DIR
    from pdnav_core.schema import Proposals
    from tests.conftest import require_path

    require_path(MODELS_DIR / "acf_default.npz")
    folder = tmp_path / "frames"
    folder.mkdir()
    rng = np.random.default_rng(1)
    for i in range(24):
        cv2.imwrite(str(folder / f"{i:04d}.jpg"), rng.integers(0, 255, (240, 320, 3), dtype=np.uint8))
    site = f"k2{os.getpid()}"
    with Launcher(tmp_path / "logs", site=site) as launcher:
        got: list[bytes] = []
        launcher.session.declare_subscriber(launcher.keys.cam("*", "proposals"),
                                            lambda s: got.append(s.payload.to_bytes()))
        for i in (0, 1):
            launcher.start("proposal", ["--workers", "2", "--worker-index", str(i)], f"proposal{i}")
        launcher.wait_alive(["proposal0", "proposal1"], timeout=120)
        launcher.start("ingest", [str(folder), "--fps", "6"])
        assert launcher.procs["ingest"].wait(60) == 0
        assert wait_until(lambda: len(got) >= 24, 20), f"only {len(got)} of 24 frames came out"
    seqs = sorted(Proposals.decode(b).seq for b in got)
    assert seqs == list(range(24)), seqs  # none twice, none lost


def test_a_stuck_thread_does_not_hold_the_shutdown(caplog: pytest.LogCaptureFixture) -> None:
    """close() gives all threads CLOSE_JOIN_S together (a launcher kills after 10 s), then names the stuck one."""
    from services.common import CLOSE_JOIN_S, ServiceRuntime, ZenohOptions

    zenoh = ZenohOptions(instance="stuck", site=f"stuck{os.getpid()}", prefix="pdnav", zenoh_mode="peer",
                         listen=("tcp/127.0.0.1:0",))
    rt = ServiceRuntime("tracker", zenoh)
    release = threading.Event()
    for name in ("a", "b", "c"):  # three stuck timers would have cost 3 x 5 s before
        rt.every(0.01, lambda: release.wait(30), name)
    time.sleep(0.1)
    t0 = time.monotonic()
    with caplog.at_level(logging.WARNING):
        rt.close()
    took = time.monotonic() - t0
    release.set()
    assert took < CLOSE_JOIN_S + 2.0
    assert "tracker:a still busy at shutdown" in caplog.text
