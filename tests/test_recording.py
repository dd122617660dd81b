"""MCAP recording and replay (pdnav_core/recording.py, services/recorder.py, services/replayer.py).

The end-to-end test records about 10 s of a live pipeline (ingest of TUD-Stadtmitte, the ground-truth
stand-in detector of test_viewer, tracker, planner), then replays only the recorded detections and camera
info into a fresh tracker and planner, and requires the same tracks, frame by frame, as the live run.
"""

from __future__ import annotations

import base64
import contextlib
import dataclasses
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Iterator

import msgpack
import numpy as np
import pytest

from pdnav.cli.main import main
from pdnav_core.recording import (SCHEMA_ENCODING, RecordingError, RecordingReader, RecordingWriter, ReplayClock,
                                  remap_key)
from pdnav_core.schema import MESSAGE_TYPES, Goal, Plan, SchemaError, Track, Tracks, json_schema
from services.common import open_router
from pdnav.launch import Launcher
from pdnav.pipeline import _drain
from helpers import wait_until
from test_viewer import CALIBRATION, PLANNER_ARGS, GtDetector

ROOT = "pdnav/rec"


def _tracks(stamp: float, seq: int) -> bytes:
    return Tracks(stamp, "cam0", seq, [Track(3, 1.0 + seq, 2.0, 0.5, 0.0, np.eye(2) * 0.1)]).encode()


def _write_sample_recording(path: Path, n: int = 20) -> list[tuple[str, bytes, float]]:
    t0 = 1_700_000_000.0
    rows = []
    with RecordingWriter(path, ROOT) as writer:
        for i in range(n):
            for key, payload in ((f"{ROOT}/tracks", _tracks(t0 + i * 0.05, i)),
                                 (f"{ROOT}/robot/goal", Goal(t0 + i * 0.05, 4.0, float(i)).encode())):
                writer.write(key, payload, t0 + i * 0.05 + 0.01)
                rows.append((key, payload, t0 + i * 0.05 + 0.01))
    return rows


# ------------------------------------------------------------------------------------- file layout
def test_recording_round_trip_keeps_payloads_keys_and_times(tmp_path):
    path = tmp_path / "r.mcap"
    rows = _write_sample_recording(path)
    reader = RecordingReader(path)
    info = reader.check()
    assert info.root == ROOT and info.messages == len(rows)
    assert info.counts == {f"{ROOT}/tracks": 20, f"{ROOT}/robot/goal": 20}
    got = [(s.key, s.payload, s.time) for s in reader.samples()]
    assert [(k, p) for k, p, _ in got] == [(k, p) for k, p, _ in rows]
    np.testing.assert_allclose([t for *_, t in got], [t for *_, t in rows], atol=1e-6)
    assert [s.key for s in reader.samples([f"{ROOT}/tracks"])] == [f"{ROOT}/tracks"] * 20


def test_recording_channels_and_schemas_describe_every_message(tmp_path):
    from mcap.reader import make_reader

    path = tmp_path / "r.mcap"
    _write_sample_recording(path, 3)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        messages = list(reader.iter_messages())
    assert {c.topic for c in summary.channels.values()} == {f"{ROOT}/tracks", f"{ROOT}/robot/goal"}
    for channel in summary.channels.values():
        schema = summary.schemas[channel.schema_id]
        assert channel.message_encoding == "msgpack"
        assert schema.encoding == SCHEMA_ENCODING == "jsonschema"
        doc = json.loads(schema.data)
        assert schema.name == doc["title"] == "pdnav." + doc["properties"]["type"]["const"]
    # publish_time is the message's own stamp, log_time the receive time
    first = messages[0][2]
    assert first.publish_time == int(1_700_000_000.0 * 1e9) and first.log_time > first.publish_time
    # every wire message type has a schema that names all its fields, required ones included
    for name, cls in MESSAGE_TYPES.items():
        doc = json_schema(name)
        fields = {f.name for f in dataclasses.fields(cls)}
        assert fields | {"v", "type"} == set(doc["properties"]), name
        assert {"v", "type"} <= set(doc["required"]) <= fields | {"v", "type"}
        assert all(p.get("description") for p in doc["properties"].values()), name
    # a recorded message satisfies its schema's required fields and types (spot check on tracks)
    obj = msgpack.unpackb(messages[0][2].data)
    doc = json_schema(obj["type"])
    assert set(doc["required"]) <= set(obj)
    assert doc["properties"]["tracks"]["items"]["properties"]["cov"]["type"] == "array"


def test_json_encoding_is_foxglove_json_and_replays_the_same_wire_bytes(tmp_path):
    from mcap.reader import make_reader

    from pdnav_core.schema import Frame, Proposals

    rgb = np.zeros((24, 32, 3), np.uint8)
    frame = Frame.from_rgb("cam0", 5, 10.0, rgb)
    payloads = {f"{ROOT}/cam/cam0/frame": frame.encode(),
                f"{ROOT}/cam/cam0/proposals": Proposals("cam0", 5, 10.0, np.array([[1.0, 2, 3, 4, 5.5]]), {"acf": 0.01},
                                                        [3, 4], frame).encode(),
                f"{ROOT}/tracks": _tracks(10.0, 5)}
    path = tmp_path / "j.mcap"
    with RecordingWriter(path, ROOT, encoding="json") as writer:
        for key, payload in payloads.items():
            writer.write(key, payload, 11.0)
    with open(path, "rb") as f:
        records = list(make_reader(f).iter_messages())
    assert {c.message_encoding for _, c, _ in records} == {"json"}
    doc = {c.topic: json.loads(m.data) for _, c, m in records}
    assert doc[f"{ROOT}/cam/cam0/frame"]["data"] == base64.b64encode(frame.data).decode()
    assert doc[f"{ROOT}/cam/cam0/proposals"]["frame"]["data"] == base64.b64encode(frame.data).decode()
    assert {s.key: s.payload for s in RecordingReader(path).samples()} == payloads  # byte for byte
    with pytest.raises(ValueError):
        RecordingWriter(tmp_path / "x.mcap", ROOT, encoding="cbor")


def test_writer_refuses_payloads_that_are_not_pdnav_messages(tmp_path):
    path = tmp_path / "r.mcap"
    with RecordingWriter(path, ROOT) as writer:
        with pytest.raises(SchemaError):
            writer.write(f"{ROOT}/tracks", b"\x93\x01\x02")
        with pytest.raises(SchemaError):
            writer.write(f"{ROOT}/tracks", msgpack.packb({"v": 99, "type": "tracks"}))
        writer.write(f"{ROOT}/robot/goal", Goal(1.0, 2.0, 3.0).encode())
    assert RecordingReader(path).check().counts == {f"{ROOT}/robot/goal": 1}


@pytest.mark.parametrize("damage", ["truncated", "corrupt", "not_mcap", "zero_bytes"])
def test_damaged_recording_is_a_clear_error_naming_the_file(tmp_path, damage, capsys):
    good = tmp_path / "good.mcap"
    _write_sample_recording(good, 40)
    data = bytearray(good.read_bytes())
    bad = tmp_path / f"{damage}.mcap"
    if damage == "truncated":  # a recorder killed mid-file: no summary, no footer
        bad.write_bytes(data[: len(data) // 2])
    elif damage == "corrupt":  # bytes flipped inside the compressed chunk
        mid = len(data) // 3
        data[mid:mid + 16] = bytes(b ^ 0xFF for b in data[mid:mid + 16])
        bad.write_bytes(data)
    elif damage == "not_mcap":
        bad.write_text("frame,id,x,y\n1,2,3,4\n")
    else:
        bad.write_bytes(b"")
    with pytest.raises(RecordingError, match=str(bad)):
        RecordingReader(bad).check()
    # the CLI says so and exits with status 2, before opening any Zenoh session
    assert main(["replay", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("pdnav: error: ") and str(bad) in err and ("truncated" in err or "corrupt" in err)


@contextlib.contextmanager
def _unreadable(data: bytes) -> Iterator[Path]:
    """A file of ``data`` that this process may see but not read for the block: mode 000 in a directory anyone
    may enter, and as root (who reads anything) with the effective uid dropped to nobody's."""
    with tempfile.TemporaryDirectory() as folder:
        os.chmod(folder, 0o711)
        path = Path(folder) / "unreadable.mcap"
        path.write_bytes(data)
        path.chmod(0)
        root = os.geteuid() == 0
        if root:
            os.seteuid(65534)
        try:
            yield path
        finally:
            if root:
                os.seteuid(0)


@pytest.mark.parametrize("damage", ["magic_only", "truncated_header", "truncated_in_record", "garbage",
                                    "garbage_after_magic", "directory", "unreadable"])
def test_every_malformed_file_is_a_recording_error_naming_it(tmp_path, damage, capsys):
    """Issue 11 item 8: a file holding only the 8-byte MCAP magic was an uncaught OSError traceback."""
    good = tmp_path / "good.mcap"
    _write_sample_recording(good, 5)
    data = good.read_bytes()
    bad = tmp_path / f"{damage}.mcap"
    magic = data[:8]
    assert magic == b"\x89MCAP0\r\n"
    contents = {"magic_only": magic, "truncated_header": data[:20], "truncated_in_record": data[:len(data) - 40],
                "garbage": bytes(np.random.default_rng(0).integers(0, 256, 5000, dtype=np.uint8)),
                "garbage_after_magic": magic + b"\x01" * 200}
    if damage == "directory":
        bad.mkdir()
    elif damage != "unreadable":
        bad.write_bytes(contents[damage])
    with _unreadable(data) if damage == "unreadable" else contextlib.nullcontext(bad) as bad:
        with pytest.raises(RecordingError, match=re.escape(str(bad))):
            reader = RecordingReader(bad)
            reader.check()
        if damage != "directory":
            for read in (reader.root, reader.topics, lambda: list(reader.samples())):
                with pytest.raises(RecordingError, match=re.escape(str(bad))):
                    read()
        assert main(["replay", str(bad)]) == 2  # before any Zenoh session
    err = capsys.readouterr().err
    assert err.startswith("pdnav: error: ") and str(bad) in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def test_every_prefix_of_a_recording_is_refused(tmp_path):
    """A recorder killed at any byte leaves a file that check() refuses with a RecordingError (never OSError)."""
    good = tmp_path / "good.mcap"
    _write_sample_recording(good, 2)
    data = good.read_bytes()
    bad = tmp_path / "cut.mcap"
    for n in [*range(64), *range(64, len(data), 29)]:
        bad.write_bytes(data[:n])
        with pytest.raises(RecordingError, match="truncated|corrupt"):
            RecordingReader(bad).check()
    bad.write_bytes(data)
    assert RecordingReader(bad).check().messages == 4  # the whole file still reads


def test_missing_recording_is_a_clear_error(tmp_path, capsys):
    assert main(["replay", str(tmp_path / "nope.mcap")]) == 2
    assert "recording not found" in capsys.readouterr().err


def test_replay_of_an_empty_recording_ends_cleanly(tmp_path, capsys):
    from services.common import free_port

    path = tmp_path / "empty.mcap"
    RecordingWriter(path, ROOT).close()
    assert RecordingReader(path).check().messages == 0
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = open_router(endpoint)
    try:
        t0 = time.time()
        assert main(["replay", str(path), "--zenoh-mode", "client", "--connect", endpoint, "--site", "rec"]) == 0
        assert time.time() - t0 < 10
    finally:
        router.close()
    assert "replayed 0 of 0 messages" in capsys.readouterr().out


def test_replay_clock_and_key_remapping():
    clock = ReplayClock(rate=2.0, now=100.0)
    assert clock.due(50.0) == 100.0 and clock.due(51.0) == 100.5 and clock.due(54.0) == 102.0
    assert ReplayClock(rate=0, now=7.0).due(123.0) == 7.0
    with pytest.raises(ValueError):
        ReplayClock(rate=-1)
    assert remap_key("pdnav/a/cam/c0/frame", "pdnav/a", "pdnav/b") == "pdnav/b/cam/c0/frame"
    assert remap_key("pdnav/ab/tracks", "pdnav/a", "pdnav/b") == "pdnav/ab/tracks"


# -------------------------------------------------------------------------------------- end to end
class TrackLog:
    """Tracks and plans seen on the router, by (camera, seq)."""

    def __init__(self, session, keys) -> None:
        self.lock = threading.Lock()
        self.tracks: dict[tuple[str, int], Tracks] = {}
        self.plans: list[Plan] = []
        self._subs = [session.declare_subscriber(keys.tracks, self._on_tracks),
                      session.declare_subscriber(keys.plan, self._on_plan)]

    def _on_tracks(self, sample) -> None:
        msg = Tracks.decode(sample.payload.to_bytes())
        with self.lock:
            self.tracks[(msg.camera, msg.seq)] = msg

    def _on_plan(self, sample) -> None:
        with self.lock:
            self.plans.append(Plan.decode(sample.payload.to_bytes()))

    def tracked(self) -> int:
        with self.lock:
            return len(self.tracks)

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()


def _cli(launcher: Launcher, *args: str) -> list[str]:
    return [sys.executable, "-m", "pdnav.cli.main", *args, "--zenoh-mode", "client", "--connect", launcher.endpoint,
            "--site", launcher.keys.site]


@pytest.mark.timeout(150)
def test_record_live_pipeline_then_replay_into_tracker_and_planner_gives_the_same_tracks(tmp_path, shared):
    sequence = shared / "datasets" / "mot15" / "TUD-Stadtmitte"
    out = tmp_path / "live.mcap"
    with Launcher(tmp_path / "logs", site="rec") as launcher:
        launcher.start("tracker", ["--calibration", str(CALIBRATION)])
        launcher.start("planner", PLANNER_ARGS)
        recorder_log = open(tmp_path / "recorder.log", "wb")
        recorder = subprocess.Popen(_cli(launcher, "record", str(out), "--instance", "recorder"),
                                    stdout=recorder_log, stderr=subprocess.STDOUT)
        launcher.services["recorder"] = "recorder"
        launcher.procs["recorder"] = recorder  # so wait_alive watches it and close() stops it
        launcher.wait_alive(["tracker", "planner", "recorder"], timeout=90)
        live = TrackLog(launcher.session, launcher.keys)
        detector = GtDetector(launcher.session, launcher.keys, sequence, cameras=("cam0",))
        # 150 frames at 15 fps: 10 s of pipeline
        launcher.start("ingest", [str(sequence), "--camera", "cam0", "--calibration", str(CALIBRATION),
                                  "--pace", "realtime", "--fps", "15", "--max-frames", "150"])
        assert wait_until(lambda: launcher.procs["ingest"].poll() is not None, 60), \
            "timed out: ingest did not play 150 frames"
        _drain(live, idle=1.5)
        detector.close()
        assert launcher.stop("recorder", signal.SIGINT, timeout=20) == 0
        for name in ("tracker", "planner"):
            launcher.stop(name)
        live.close()
        live_plans = list(live.plans)

        info = RecordingReader(out).check()
        root = launcher.keys.root
        assert info.root == root
        assert info.counts[f"{root}/cam/cam0/frame"] == 150
        assert info.counts[f"{root}/cam/cam0/detections"] == 150
        assert info.counts[f"{root}/tracks"] == len(live.tracks) == 150
        assert info.end - info.start > 9.0
        assert any(k.startswith(f"{root}/stats/") for k in info.counts)

        # replay only the detections and the camera info into a fresh tracker and planner
        sent = RecordingReader(out).check([f"{root}/cam/cam0/detections", f"{root}/cam/cam0/info"])
        launcher.start("tracker", ["--calibration", str(CALIBRATION)], name="tracker2")
        launcher.start("planner", PLANNER_ARGS, name="planner2")
        launcher.wait_alive(["tracker2", "planner2"], timeout=90)
        replayed = TrackLog(launcher.session, launcher.keys)
        t0 = time.time()
        result = subprocess.run(_cli(launcher, "replay", str(out), "--keys", "cam/*/detections", "cam/*/info",
                                     "--wait-for", "tracker,planner", "--instance", "replayer"),
                                capture_output=True, text=True, timeout=90)
        took = time.time() - t0
        assert result.returncode == 0, result.stdout + result.stderr
        assert f"replayed {sent.messages} of {sent.messages} messages" in result.stdout
        _drain(replayed, idle=1.5)
        replayed.close()

    assert took > 0.8 * (sent.end - sent.start) > 7.0  # original timing, not as fast as possible
    assert set(replayed.tracks) == set(live.tracks)
    n_tracks = 0
    for key, live_msg in live.tracks.items():
        again = replayed.tracks[key]
        assert again.stamp == live_msg.stamp
        assert [t.id for t in again.tracks] == [t.id for t in live_msg.tracks], key
        for a, b in zip(again.tracks, live_msg.tracks):
            np.testing.assert_allclose([a.x, a.y, a.vx, a.vy], [b.x, b.y, b.vx, b.vy], atol=1e-3)
        n_tracks += len(live_msg.tracks)
    assert n_tracks > 300  # people were tracked, not an empty comparison
    assert any(p.status == "ok" for p in live_plans) and any(p.status == "ok" for p in replayed.plans)


def test_record_with_duration_stops_by_itself_and_finishes_the_file(tmp_path, capsys):
    from services.common import free_port

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = open_router(endpoint)
    out = tmp_path / "short.mcap"
    try:
        t0 = time.time()
        assert main(["record", str(out), "--duration", "2.5", "--keys", "stats/**", "--zenoh-mode", "client",
                     "--connect", endpoint, "--site", "rec", "--instance", "r0"]) == 0
        took = time.time() - t0
    finally:
        router.close()
    assert 2.5 <= took < 10
    info = RecordingReader(out).check()  # complete, indexed file
    assert info.root == "pdnav/rec" and info.counts.get("pdnav/rec/stats/recorder/r0", 0) >= 1  # its own stats
    assert "recorded" in capsys.readouterr().out
