"""Stream logic without Zenoh: each camera's sequence order restored before the tracker (late, dropped and
restarted counted; a wild number costs only itself), lost numbers found per worker share, and the LiveTracker
that puts the sequence order, the tracker's stamp order and its fusion behind one parameter set."""

from __future__ import annotations

import numpy as np
import pytest

from pdnav_core.geometry.calibration import load_calibrations
from pdnav_core.paths import PACKAGE_DIR
from pdnav_core.schema import MAX_CAMERAS, Detections, LimitError, RobotPose
from pdnav_core.stream.gaps import SeqGaps
from pdnav_core.stream.reorder import SeqReorder
from pdnav_core.stream.tracking import LiveTracker
from pdnav_core.tracking import WorldTrackerParams

DEMO_CALIBRATION = PACKAGE_DIR / "data" / "demo" / "vtest_calibration.yaml"

WILD = 2**64 - 1  # the largest number msgpack encodes
RESYNC_MESSAGES = WorldTrackerParams().resync_messages


def _reorder(window_s: float) -> SeqReorder:
    return SeqReorder(WorldTrackerParams(seq_window_s=window_s))


def test_reorder_restores_order_and_counts_drops() -> None:
    r = _reorder(0.1)
    assert r.push("c", 0, 0.0, "m0", [], now=0.0) == ["m0"]
    assert r.push("c", 2, 0.2, "m2", [], now=0.01) == []  # 1 is missing: hold 2
    assert r.push("c", 1, 0.1, "m1", [], now=0.02) == ["m1", "m2"]
    assert r.push("c", 5, 0.5, "m5", [3], now=0.03) == []  # 3 reported lost, 4 missing
    assert r.expire(now=0.05) == []
    assert r.expire(now=0.2) == [("c", "m5")]  # gave up on 4
    assert r.dropped == 2  # 3 (reported) and 4 (timed out)
    assert r.push("c", 4, 0.4, "m4", [], now=0.3) == [] and r.late == 1
    assert r.push("c", 0, 9.0, "n0", [], now=0.4) == ["n0"]  # restarted source: newer stamp, lower number
    assert r.push("d", 7, 0.0, "d7", [], now=0.4) == ["d7"]  # cameras are independent


def test_seq_gaps_with_stride_and_patience() -> None:
    gaps = SeqGaps(stride=2)
    assert gaps.update("c", 1) == []
    assert gaps.update("c", 3) == []
    assert gaps.update("c", 9) == [5, 7]
    assert gaps.update("c", 3001) == [] and gaps.restarts == 1  # far ahead: renumbered, not 1495 losses
    assert gaps.update("c", 1) == [] and gaps.restarts == 2  # far below: a restarted source, counting starts again
    assert gaps.update("c", 3) == []
    late = SeqGaps(stride=1, patience=2)  # out-of-order input: wait before calling a number lost
    assert [late.update("c", s) for s in (0, 2, 1, 4, 5, 6)] == [[], [], [], [], [3], []]

def _feed(r: SeqReorder, seqs, stamp0: float = 0.0, now: float = 0.0) -> list:
    """Push messages ``seqs`` (message = its number, stamp = stamp0 + seq / 10); everything released, in order."""
    out = []
    for seq in seqs:
        out += r.push("c", seq, stamp0 + seq / 10, seq, [], now)
    return out


def test_a_wild_sequence_number_costs_only_itself():
    r = _reorder(0.1)
    assert _feed(r, range(10)) == list(range(10))
    assert r.push("c", WILD, 1.0, "wild", [], now=0.0) == []
    assert _feed(r, range(10, 20)) == list(range(10, 20))
    assert r.expire(now=5.0) == []
    assert (r.jumps, r.dropped, r.late, r.restarts) == (1, 0, 0, 0)


def test_a_renumbered_source_is_followed_after_a_few_agreeing_messages():
    r = _reorder(0.1)
    _feed(r, range(10))
    base = 10**9
    released = _feed(r, range(base, base + 20))
    assert released == list(range(base + RESYNC_MESSAGES - 1, base + 20))  # the first N-1 were held suspect
    assert r.restarts == 1 and r.jumps == RESYNC_MESSAGES - 1 and r.dropped == 0


def test_a_bogus_message_cannot_stall_the_camera():
    """A number just inside the range with a far-future stamp moves the expected number and the stamp a restart
    is judged by; the real stream, now 'behind', is taken up again after a few messages, not ignored for ever."""
    r = _reorder(0.1)
    _feed(r, range(10))
    assert r.push("c", 10 + r.max_gap, 1e12, "bogus", [], now=0.0) == []
    assert r.expire(now=1.0) == [("c", "bogus")]
    assert r.dropped == r.max_gap  # bounded by the gap, never by the number's size
    released = _feed(r, range(10, 30), now=1.0)
    assert released == list(range(10 + RESYNC_MESSAGES - 1, 30)) and r.restarts == 1


def test_reported_skips_far_from_the_stream_are_not_kept():
    r = _reorder(0.1)
    r.push("c", 0, 0.0, "m0", [], now=0.0)
    r.push("c", 2, 0.2, "m2", [1, WILD, *range(10**5, 10**5 + 5000)], now=0.0)
    assert r.cameras["c"].skip == set()  # 1 was used at once; the rest lie beyond any expected number
    assert r.dropped == 1


def test_seq_gaps_take_a_wild_number_for_a_restart():
    gaps = SeqGaps(stride=1)
    assert [gaps.update("c", s) for s in (0, 1, 2)] == [[], [], []]
    assert gaps.update("c", WILD) == [] and gaps.restarts == 1
    assert gaps.update("c", 3) == [] and gaps.restarts == 2
    assert gaps.update("c", 6) == [4, 5]  # counting goes on normally




# ---------------------------------------------------------------------------------------------- LiveTracker
def _det(seq: int, stamp: float, camera: str = "cam0", skipped: tuple[int, ...] = ()) -> Detections:
    """One person walking right across the demo camera's view (1-based [x, y, w, h, score])."""
    u = 200.0 + 6.0 * seq
    return Detections(camera, seq, stamp, 768, 576, np.array([[u - 20.0, 215.0, 40.0, 85.0, 0.9]]), {"acf": 0.01},
                      list(skipped))


def _live(**params: float) -> LiveTracker:
    return LiveTracker(load_calibrations(DEMO_CALIBRATION), WorldTrackerParams(**params))


def test_live_tracker_fuses_in_sequence_order_and_counts_what_never_came() -> None:
    live = _live(seq_window_s=0.1)
    t0 = 1000.0
    order = [0, 1, 3, 2, 5, 6, 8]  # 3 before 2; 4 reported lost upstream (with 5); 7 never comes
    fused = []
    for i, seq in enumerate(order):
        det = _det(seq, t0 + 0.05 * seq, skipped=(4,) if seq == 5 else ())
        for msg in live.order(det, now=t0 + 0.01 * i):
            fused.append(live.fuse(msg, None, now=t0 + 1.0))
    assert [m.seq for m in fused] == [0, 1, 2, 3, 5, 6]  # 8 waits for 7
    assert live.expire(now=t0 + 0.05) == []
    released = live.expire(now=t0 + 1.0)
    assert [m.seq for m in released] == [8]
    tracks = live.fuse(released[0], None, now=t0 + 1.0)
    assert tracks is not None and tracks.stamp == pytest.approx(t0 + 0.4) and "track" in tracks.timing
    assert tracks.timing["acf"] == 0.01  # the stages' timings travel on
    counters = live.counters()
    assert counters["dropped"] == 2 and counters["late"] == 0 and counters["rejected"] == 0  # 4 and 7


def test_live_tracker_refuses_what_the_time_policy_refuses() -> None:
    live = _live()
    assert live.fuse(_det(0, 2000.0), None, now=1000.0) is None  # far ahead of the clock
    assert live.counters()["rejected_stamp_future"] == 1


def test_an_uncalibrated_camera_keeps_no_order_state_and_is_counted() -> None:
    live = _live()
    det = _det(0, 1000.0, camera="nobody")
    assert live.order(det, now=1000.0) == [det]
    assert live.fuse(det, RobotPose(1000.0, 0.0, 0.0, 0.0), now=1000.0) is None  # refused: nothing published
    assert live.seq_order.cameras == {} and live.counters()["rejected_unknown_camera"] == 1


def test_live_tracker_keeps_at_most_max_cameras_calibrations() -> None:
    live = _live()
    cal = live.tracker.calibrations["cam0"]
    assert live.add_calibration("cam0", cal) is False  # known: replaced, never evicted
    for i in range(MAX_CAMERAS - 1):
        assert live.add_calibration(f"fake{i}", cal) is True
    with pytest.raises(LimitError) as err:
        live.add_calibration("one_too_many", cal)
    assert err.value.reason == "too_many_cameras" and "one_too_many" not in live.tracker.calibrations
    assert live.add_calibration("cam0", cal) is False
