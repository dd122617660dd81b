"""A worker's share of a stream without Zenoh: which numbers it owns, which of them it lost (not the ones
upstream already reported), restarts, a membership change, and the bounds on what it remembers."""

from __future__ import annotations

from pdnav_core.schema import MAX_CAMERAS
from pdnav_core.stream.share import Accounted, WorkerShare

WILD = 2**64 - 1


def test_k_workers_own_the_numbers_of_their_residue_once_settled() -> None:
    pair = [WorkerShare(2, i) for i in (0, 1)]
    assert [[s for s in range(6) if w.owns(s, now=0.0)] for w in pair] == [[0, 2, 4], [1, 3, 5]]
    joining = WorkerShare()
    joining.settle(until=10.0)
    assert not joining.owns(0, now=9.9) and joining.owns(0, now=10.0)


def test_own_losses_are_counted_and_reported_ones_passed_on() -> None:
    share = WorkerShare(patience=8)
    assert share.account("c", 0) == Accounted([], 0, False, 0)
    assert share.account("c", 3, known=[1]) == Accounted([1], 0, False, 0)  # 2 not yet declared lost
    dropped = [share.account("c", seq).dropped for seq in range(4, 12)]
    assert dropped == [0] * 6 + [1, 0]  # 2, declared lost at 10 (8 owned numbers past it), counted once


def test_a_wild_number_is_a_restart_and_a_new_membership_counts_afresh() -> None:
    share = WorkerShare()
    results = [share.account("c", seq) for seq in (0, 1, WILD, 2, 4)]
    assert [r.skipped for r in results] == [[], [], [], [], [3]]
    assert [r.restarted for r in results] == [False, False, True, True, False]
    assert share.resize(1, 0) is False and share.resize(2, 1) is True
    assert share.account("c", 5).dropped == 0 and share.account("c", 9).skipped == [7]  # stride 2 now


def test_remembered_cameras_and_skips_are_bounded() -> None:
    share = WorkerShare()
    evicted = sum(share.account(f"fake{i}", 7).evicted for i in range(MAX_CAMERAS + 5))
    assert evicted == 5 and len(share.reported) == MAX_CAMERAS and len(share.gaps.high) == MAX_CAMERAS
    share.account("c", 0)
    share.account("c", 1, known=[2**63, *range(10**6, 10**6 + 5000)])
    assert share.reported["c"] == set()
