"""Bounds on the state a message can make a service keep (issue 11): list and map fields have a maximum
length, a worker keeps the state of at most MAX_CAMERAS cameras (the one heard of longest ago is forgotten),
skip numbers far from the stream are not remembered, and the tracker refuses calibrations past MAX_CAMERAS."""

from __future__ import annotations

import time
from pathlib import Path
from types import SimpleNamespace

import msgpack
import numpy as np
import pytest

from helpers import wait_until
from pdnav_core.schema import (MAX_CAMERAS, MAX_LIST_ITEMS, MAX_MAP_ENTRIES, MAX_TRACKS, CameraInfo, Detections,
                               LimitError, Plan, ServiceStats, Tracks)
from services.common import Stats
from pdnav.launch import Launcher
from pdnav.pipeline import DEMO_CALIBRATION
from services.workers import Share, WorkerOptions


def _raw(msg: object, **override: object) -> bytes:
    """``msg`` encoded, with fields replaced by ``override`` (bypassing the sender-side checks)."""
    body = msgpack.unpackb(msg.encode(), raw=False)  # type: ignore[attr-defined]
    body.update(override)
    return msgpack.packb(body, use_bin_type=True)


def _detections(**kw: object) -> Detections:
    return Detections("cam0", 1, 100.0, 640, 480, np.array([[10.0, 20.0, 30.0, 60.0, 5.0]]), **kw)


@pytest.mark.parametrize("n", [MAX_LIST_ITEMS, MAX_LIST_ITEMS + 1])
def test_skipped_list_is_bounded(n: int) -> None:
    payload = _raw(_detections(), skipped=list(range(n)))
    if n <= MAX_LIST_ITEMS:
        assert len(Detections.decode(payload).skipped) == n
    else:
        with pytest.raises(LimitError, match="more than the limit") as err:
            Detections.decode(payload)
        assert err.value.reason == "too_many_items"


def test_timing_and_counter_maps_are_bounded() -> None:
    big = {f"k{i}": 1 for i in range(MAX_MAP_ENTRIES + 1)}
    with pytest.raises(LimitError) as err:
        Detections.decode(_raw(_detections(), timing=big))
    assert err.value.reason == "too_many_items"
    stats = ServiceStats("tracker", "t", 1.0, 1.0, {"received": 1}, {}, {}, {})
    with pytest.raises(LimitError):
        ServiceStats.decode(_raw(stats, errors=big))
    assert ServiceStats.decode(_raw(stats, errors={"schema": 2})).errors == {"schema": 2}


def test_tracks_and_waypoints_are_bounded() -> None:
    track = {"id": 1, "x": 0.0, "y": 0.0, "vx": 0.0, "vy": 0.0, "cov": [[1.0, 0.0], [0.0, 1.0]]}
    base = Tracks(1.0, "cam0", 1, [], {})
    assert len(Tracks.decode(_raw(base, tracks=[track] * 3)).tracks) == 3
    with pytest.raises(LimitError):
        Tracks.decode(_raw(base, tracks=[track] * (MAX_TRACKS + 1)))
    plan = Plan(1.0, 1.0, "ok", np.zeros((2, 2)), 1.0, "goal changed", np.array([[1.0, 1.0]]))
    with pytest.raises(LimitError):
        Plan.decode(_raw(plan, waypoints=[[0.0, 0.0]] * (MAX_LIST_ITEMS + 1)))


def _share() -> tuple[Share, SimpleNamespace]:
    share = Share(WorkerOptions())
    return share, SimpleNamespace(stats=Stats())


def test_a_flood_of_camera_names_keeps_a_worker_bounded_and_the_real_camera_counted() -> None:
    share, rt = _share()
    for seq in range(300):
        if seq != 150:  # frame 150 of the real camera is lost
            share.account(rt, "real", seq, 0.0)  # type: ignore[arg-type]
        share.account(rt, f"fake{seq}", 7, 0.0)  # type: ignore[arg-type]
    assert len(share.ledger.reported) <= MAX_CAMERAS
    assert len(share.ledger.gaps.high) <= MAX_CAMERAS and len(share.ledger.gaps.pending) <= MAX_CAMERAS
    assert rt.stats.counters["cameras_evicted"] == 300 + 1 - MAX_CAMERAS
    assert "real" in share.ledger.reported  # heard of constantly: never the one forgotten
    assert rt.stats.counters["dropped"] == 1  # the real camera's loss was still found


def test_skip_numbers_far_from_the_stream_are_not_remembered() -> None:
    share, rt = _share()
    share.account(rt, "c", 0, 0.0)  # type: ignore[arg-type]
    share.account(rt, "c", 1, 0.0, known=[2**63, *range(10**6, 10**6 + 5000)])  # type: ignore[arg-type]
    assert share.ledger.reported["c"] == set()


def test_tracker_refuses_calibrations_past_the_camera_cap_and_keeps_tracking(tmp_path: Path) -> None:
    """64 fake cameras' infos fill the cap; more are refused and counted; the real camera still gets tracks."""
    import zenoh

    from pdnav_core.geometry.calibration import load_calibrations

    real = load_calibrations(DEMO_CALIBRATION)["cam0"]
    with Launcher(tmp_path / "logs", site="bounds") as launcher:
        keys = launcher.keys
        launcher.start("tracker", ["--calibration", str(DEMO_CALIBRATION)])
        launcher.wait_alive(["tracker"])
        got: list[Tracks] = []
        errors: dict[str, int] = {}
        sub = launcher.session.declare_subscriber(keys.tracks, lambda s: got.append(Tracks.decode(
            s.payload.to_bytes())))
        stats_sub = launcher.session.declare_subscriber(keys.stats("tracker", "*"), lambda s: errors.update(
            ServiceStats.decode(s.payload.to_bytes()).errors))
        block = zenoh.CongestionControl.BLOCK
        for i in range(MAX_CAMERAS + 10):
            fake = CameraInfo.from_calibration(f"fake{i}", time.time(), real)
            launcher.session.put(keys.cam(f"fake{i}", "info"), fake.encode(), congestion_control=block)
        t0 = time.time()
        pub = launcher.session.declare_publisher(keys.cam("cam0", "detections"), congestion_control=block)
        for seq in range(40):
            u = 200.0 + 6.0 * seq
            boxes = np.array([[u - 20.0, 215.0, 40.0, 85.0, 90.0]])
            pub.put(Detections("cam0", seq, t0 + 0.05 * seq, 768, 576, boxes).encode())
            time.sleep(0.05)
        assert wait_until(lambda: errors.get("too_many_cameras", 0) >= 10, timeout=10), errors
        assert wait_until(lambda: any(m.tracks for m in got[-5:]), timeout=10), "no tracks of the real person"
        sub.undeclare()
        stats_sub.undeclare()
