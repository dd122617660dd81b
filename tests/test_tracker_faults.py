"""Tracker faults of issue 11 (items 1 and 5): a worker takes a wild sequence number for a restarted source, not
for 2^64 drops (the reorder buffer's and gap counter's own cases: test_stream_order.py); stats counters saturate
so stats always encode; and, through a real tracker process, a future-stamped message, a camera clock step and
seq = 2^64-1 leave the stats flowing, the real person tracked and SIGTERM exiting 0."""

from __future__ import annotations

import os
import re
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import zenoh

from pdnav_core.geometry.calibration import load_calibrations
from pdnav_core.geometry.floor import project_boxes
from helpers import wait_until
from pdnav_core.schema import Detections, ServiceStats, Tracks
from pdnav_core.tracking import WorldTrackerParams
from services.common import COUNTER_MAX, Stats
from pdnav.launch import Launcher
from pdnav.pipeline import DEMO_CALIBRATION

WILD = 2**64 - 1  # the largest number msgpack encodes


def test_a_worker_counts_a_wild_number_as_a_restart_not_as_drops():
    from services.workers import Share, WorkerOptions

    share = Share(WorkerOptions())
    rt = SimpleNamespace(stats=Stats())
    skipped = [share.account(rt, "c", seq, 0.0) for seq in (0, 1, WILD, 2, 4)]  # type: ignore[arg-type]
    assert skipped == [[], [], [], [], [3]]
    assert rt.stats.counters["restarted"] == 2 and rt.stats.counters["dropped"] == 1


def test_stats_saturate_and_always_encode():
    stats = Stats()
    stats.count("dropped", WILD)
    stats.count("dropped", WILD)
    stats.set_totals({"late": 2**70, "rejected_stamp_future": 3})
    stats.latency("age", -1e308)
    stats.latency("age", float("nan"))
    stats.latency("track", float("inf"))
    back = ServiceStats.decode(stats.snapshot("tracker", "t0").encode())
    assert back.counters["dropped"] == COUNTER_MAX and back.counters["late"] == COUNTER_MAX
    assert back.counters["rejected_stamp_future"] == 3
    assert back.latency["age"]["n"] == 1 and np.isfinite(back.latency["track"]["p99"])
    stats.set_totals({"rejected_stamp_future": 1})  # a total never goes down
    assert stats.counters["rejected_stamp_future"] == 3


def _box(seq: int) -> np.ndarray:
    """A person walking right across the demo camera's view, 5 px per frame (1-based [x, y, w, h, score])."""
    return np.array([[180.0 + 5.0 * seq, 212.0, 40.0, 88.0, 0.9]])


def _tracker_counters(stats: dict[str, ServiceStats]) -> dict[str, int]:
    return stats["tracker"].counters if "tracker" in stats else {}


def test_tracker_process_survives_future_stamps_a_clock_step_and_a_wild_seq(tmp_path: Path) -> None:
    site = f"flt{os.getpid()}"
    stats: dict[str, ServiceStats] = {}
    tracks: list[Tracks] = []
    with Launcher(tmp_path / "logs", site=site) as launcher:
        keys = launcher.keys
        launcher.start("tracker", ["--calibration", str(DEMO_CALIBRATION)])
        session = launcher.session
        session.declare_subscriber(keys.tracks, lambda s: tracks.append(Tracks.decode(s.payload.to_bytes())))
        session.declare_subscriber(keys.stats("tracker", "*"),
                                   lambda s: stats.update(tracker=ServiceStats.decode(s.payload.to_bytes())))
        launcher.wait_alive(["tracker"])
        pub = session.declare_publisher(keys.cam("cam0", "detections"), congestion_control=zenoh.CongestionControl.BLOCK)
        for seq in range(80):
            now = time.time()
            stamp = now + (3600.0 if seq == 40 or seq >= 50 else 0.0)  # one bad message, then a lasting step
            pub.put(Detections("cam0", seq, stamp, 768, 576, _box(seq)).encode())
            if seq == 20:
                pub.put(Detections("cam0", WILD, now, 768, 576, _box(seq)).encode())
            time.sleep(0.05)
        bad_sent = time.time()
        log = (tmp_path / "logs" / "tracker.log").read_text
        assert wait_until(lambda: _tracker_counters(stats).get("clock_step") == 1 and stats["tracker"].stamp
                          > bad_sent + 1.0, 10), (stats, log())
        counters = _tracker_counters(stats)
        resync = WorldTrackerParams().resync_messages
        assert counters["rejected_stamp_future"] == 1 + resync - 1, counters
        assert counters["seq_jump"] == 1 and counters["dropped"] == 0 and counters["errors"] == 0, counters
        assert launcher.stop("tracker") == 0, log()
    published = {t.seq for t in tracks}
    refused = {40, *range(50, 50 + resync - 1)}
    assert published == set(range(80)) - refused, sorted(set(range(80)) - published)
    last = max(tracks, key=lambda t: t.seq)
    assert abs(last.stamp - bad_sent) < 1.0, "tracks are not on the tracker's clock after the step"
    assert {t.id for m in tracks if m.seq >= 10 for t in m.tracks} == {last.tracks[0].id} and len(last.tracks) == 1
    cal = load_calibrations(DEMO_CALIBRATION)["cam0"]
    foot = project_boxes(cal.camera, cal.pose, _box(79)[:, :4]).xy[0]
    np.testing.assert_allclose([last.tracks[0].x, last.tracks[0].y], foot, atol=0.3)
    step = re.search(r"clock step of ([+-][\d.]+) s", log())
    assert step and abs(float(step.group(1)) - 3600.0) < 0.5, "the clock step was not logged with its size"
