"""The world tracker's time policy (issue 11, item 1): a future-stamped message is refused and counted, a camera
whose clock steps either way is re-anchored within a few frames, and the real person stays tracked throughout,
for a static and a robot-mounted camera, with the tracker's clock and offline."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import pytest

from pdnav_core.errors import ConfigError
from pdnav_core.geometry import planar_pose
from pdnav_core.tracking import WorldTracker, WorldTrackerParams
from pdnav_core.tracking.synthetic import Walker, ceiling_camera, render_boxes, robot_camera

T0 = 1_700_000_000.0  # wall-clock epoch, as the service's stamps are
FPS = 15.0
DELAY = 0.08  # capture -> tracker
FRAMES = 90
FAULT = 40  # frame of the fault
HOUR = 3600.0
N = WorldTrackerParams().resync_messages
CAMERAS = {"static": ceiling_camera((0.0, -6.0, 4.0), (0.0, 4.0, 0.0)), "robot": robot_camera(1.2, 0.12)}
SIDE = ceiling_camera((-9.0, 4.0, 4.0), (1.0, 4.0, 0.0))
WALKERS = {"static": Walker(-1.0, 3.0, 0.5, 0.2), "robot": Walker(6.0, 1.0, -0.6, 0.0)}


def robot_pose(tau: float) -> tuple[float, float, float]:
    """The robot drives forward at 0.3 m/s, turning slightly."""
    return (0.3 * tau, 0.05 * tau, 0.02 * tau)


@dataclass
class Run:
    """What the tracker did with each frame of one camera."""

    tracker: WorldTracker
    admitted: list[bool] = field(default_factory=list)
    ids: list[list[int]] = field(default_factory=list)  # confirmed track ids after each frame

    def longest_refusal(self) -> int:
        """The most consecutive frames the time policy refused."""
        longest = run = 0
        for ok in self.admitted:
            run = 0 if ok else run + 1
            longest = max(longest, run)
        return longest


def frame(mount: str, k: int) -> tuple[np.ndarray, tuple[float, float, float] | None]:
    """Boxes of the walker seen by the ``mount`` camera at frame ``k``, and the robot pose (robot camera)."""
    cal, tau = CAMERAS[mount], k / FPS
    pose = robot_pose(tau) if mount == "robot" else None
    world_from_cam = cal.pose if pose is None else cal.world_from_camera(planar_pose(pose))
    boxes, _ = render_boxes(cal, world_from_cam, WALKERS[mount].position(tau)[None], np.array([1.75]))
    return boxes, pose


def drive(mount: str, skew: Callable[[int], float], clock: bool = True, tracker: WorldTracker | None = None) -> Run:
    """Feed FRAMES frames of one camera whose stamp at frame k is off by ``skew(k)`` s; the tracker's clock is
    the true capture time plus DELAY (none when ``clock`` is False)."""
    run = Run(tracker or WorldTracker({mount: CAMERAS[mount]}))
    for k in range(FRAMES):
        boxes, pose = frame(mount, k)
        t = T0 + k / FPS
        run.tracker.add_detections(mount, t + skew(k), boxes, robot_pose=pose, now=t + DELAY if clock else None)
        run.admitted.append(run.tracker.admitted_stamp is not None)
        if run.admitted[-1]:
            run.ids.append([tr.id for tr in run.tracker.tracks_at(run.tracker.admitted_stamp, confirmed_only=True)])
    return run


def assert_still_tracked(run: Run, mount: str) -> None:
    """One confirmed track, the one from before the fault, at the walker's true position after the last frame."""
    tracks = run.tracker.tracks_at(run.tracker.admitted_stamp, confirmed_only=True)
    assert [tr.id for tr in tracks] == [1], run.ids
    np.testing.assert_allclose([tracks[0].x, tracks[0].y], WALKERS[mount].position((FRAMES - 1) / FPS), atol=0.15)
    assert all(ids == [1] for ids in run.ids[5:]), run.ids  # never lost nor duplicated after confirmation


def step(offset: float) -> Callable[[int], float]:
    """A host clock step of ``offset`` s at frame FAULT, lasting."""
    return lambda k: offset if k >= FAULT else 0.0


def one_bad(offset: float) -> Callable[[int], float]:
    """One message off by ``offset`` s at frame FAULT among good ones."""
    return lambda k: offset if k == FAULT else 0.0


@pytest.mark.parametrize("mount", ["static", "robot"])
def test_one_message_from_the_future_is_refused_and_blinds_nothing(mount):
    run = drive(mount, one_bad(HOUR))
    assert run.tracker.rejections == {"stamp_future": 1}
    assert not run.tracker.events and run.admitted.count(False) == 1 and not run.admitted[FAULT]
    assert_still_tracked(run, mount)


@pytest.mark.parametrize("mount", ["static", "robot"])
def test_one_old_message_among_good_ones_is_refused(mount):
    run = drive(mount, one_bad(-HOUR))
    assert run.tracker.rejections == {"stamp_backwards": 1} and not run.tracker.events
    assert run.admitted.count(False) == 1
    assert_still_tracked(run, mount)


@pytest.mark.parametrize("mount", ["static", "robot"])
@pytest.mark.parametrize("offset, reason", [(HOUR, "stamp_future"), (-HOUR, "stamp_backwards"), (-2.0, "stamp_backwards")])
def test_a_clock_step_is_recovered_within_a_few_frames(mount, offset, reason):
    run = drive(mount, step(offset))
    assert run.tracker.events == {"clock_step": 1}
    assert run.tracker.rejections == {reason: N - 1}  # the N-th agreeing message re-anchors and is fused
    assert run.longest_refusal() == N - 1 and (N - 1) / FPS < 1.0
    assert all(run.admitted[FAULT + N - 1:])
    assert abs(run.tracker.admitted_stamp - (T0 + (FRAMES - 1) / FPS)) < 1e-6  # back on the true time line
    assert_still_tracked(run, mount)


def test_steps_there_and_back_each_recover():
    run = drive("static", lambda k: HOUR if FAULT <= k < FAULT + 20 else 0.0)
    assert run.tracker.events == {"clock_step": 2}
    assert run.tracker.rejections == {"stamp_future": N - 1, "stamp_backwards": N - 1}
    assert_still_tracked(run, "static")


def test_scattered_bad_stamps_never_move_the_time_base():
    rng = np.random.default_rng(4)
    bad = {int(k): float(rng.choice([-1, 1]) * rng.uniform(2.0, 1e6)) for k in rng.choice(FRAMES, 20, replace=False)
           if 10 <= k < FRAMES - 1}
    run = drive("static", lambda k: bad.get(k, 0.0))
    assert not run.tracker.events, "isolated bad stamps re-anchored the camera"
    assert sum(run.tracker.rejections.values()) == run.admitted.count(False) <= len(bad)
    assert_still_tracked(run, "static")


def test_fewer_than_n_agreeing_bad_messages_are_only_refused():
    run = drive("static", lambda k: HOUR if FAULT <= k < FAULT + N - 1 else 0.0)
    assert not run.tracker.events and run.tracker.rejections == {"stamp_future": N - 1}
    assert_still_tracked(run, "static")


def test_a_slightly_future_message_makes_no_other_camera_late():
    """Within the tolerance a message is fused, but the reorder horizon does not run ahead of the clock."""
    cams = {"static": CAMERAS["static"], "side": SIDE}
    tracker = WorldTracker(cams)
    for k in range(FRAMES):
        t = T0 + k / FPS
        for cid, cal in cams.items():
            boxes, _ = render_boxes(cal, cal.pose, WALKERS["static"].position(k / FPS)[None], np.array([1.75]))
            ahead = 0.45 if (cid == "static" and k == FAULT) else 0.0
            tracker.add_detections(cid, t + ahead, boxes, now=t + DELAY)
    assert tracker.rejections["late"] == 0, tracker.rejections
    assert tracker.rejections["stamp_backwards"] <= N - 1  # the bumped camera only, bounded
    tracks = tracker.tracks_at(T0 + (FRAMES - 1) / FPS, confirmed_only=True)
    assert len(tracks) == 1
    np.testing.assert_allclose([tracks[0].x, tracks[0].y], WALKERS["static"].position((FRAMES - 1) / FPS), atol=0.15)


def test_a_stepped_camera_neither_stalls_nor_delays_the_other():
    """Two static cameras; one's clock steps an hour ahead: the other is fused throughout, never late."""
    cams = {"static": CAMERAS["static"], "side": SIDE}
    tracker = WorldTracker(cams)
    side_admitted = []
    for k in range(FRAMES):
        t = T0 + k / FPS
        for cid, cal in cams.items():
            boxes, _ = render_boxes(cal, cal.pose, WALKERS["static"].position(k / FPS)[None], np.array([1.75]))
            tracker.add_detections(cid, t + (HOUR if cid == "static" and k >= FAULT else 0.0), boxes, now=t + DELAY)
            if cid == "side":
                side_admitted.append(tracker.admitted_stamp is not None)
    assert all(side_admitted) and tracker.rejections == {"stamp_future": N - 1}, tracker.rejections
    assert tracker.events == {"clock_step": 1}
    tracks = tracker.tracks_at(T0 + (FRAMES - 1) / FPS, confirmed_only=True)
    assert [tr.id for tr in tracks] == [1]
    np.testing.assert_allclose([tracks[0].x, tracks[0].y], WALKERS["static"].position((FRAMES - 1) / FPS), atol=0.15)


@pytest.mark.parametrize("mount", ["static", "robot"])
def test_offline_a_backward_step_is_recovered_from_the_stamps_alone(mount):
    run = drive(mount, step(-HOUR), clock=False)
    assert run.tracker.events == {"clock_step": 1} and run.tracker.rejections == {"stamp_backwards": N - 1}
    assert_still_tracked(run, mount)


def test_time_policy_parameters_are_checked():
    with pytest.raises(ConfigError, match="resync_messages"):
        WorldTrackerParams(resync_messages=1)  # one message could then move a time base
    with pytest.raises(ConfigError, match="max_future_s"):
        WorldTrackerParams(max_future_s=-1.0)
