"""World-floor tracking with known truth: crossings, occlusion, clutter, two delayed cameras, a moving robot."""

from __future__ import annotations

import dataclasses
import heapq

import numpy as np
import pytest

from pdnav_core.geometry import planar_pose
from pdnav_core.tracking import WorldTracker, WorldTrackerParams
from pdnav_core.tracking.synthetic import Walker, ceiling_camera, render_boxes, robot_camera

FPS = 15.0
CEILING = ceiling_camera((0.0, -6.0, 4.0), (0.0, 4.0, 0.0))
SIDE = ceiling_camera((-9.0, 4.0, 4.0), (1.0, 4.0, 0.0))


class Scorer:
    """Matches confirmed tracks to the true walkers (nearest within 1 m) and collects errors and identities."""

    def __init__(self, walkers: list[Walker], settle_s: float = 1.5) -> None:
        self.walkers = walkers
        self.settle_s = settle_s
        self.pos_err: list[float] = []
        self.vel_err: list[float] = []
        self.ids: dict[int, list[int]] = {i: [] for i in range(len(walkers))}
        self.false_tracks = 0

    def score(self, t: float, tracks) -> None:
        truth = np.stack([w.position(t) for w in self.walkers])
        for tr in tracks:
            d = np.linalg.norm(truth - [tr.x, tr.y], axis=1)
            i = int(np.argmin(d))
            if d[i] > 1.0:
                self.false_tracks += 1
                continue
            self.ids[i].append(tr.id)
            if t >= self.settle_s:
                w = self.walkers[i]
                self.pos_err.append(d[i] ** 2)
                self.vel_err.append((tr.vx - w.vx) ** 2 + (tr.vy - w.vy) ** 2)

    def rmse(self) -> tuple[float, float]:
        return float(np.sqrt(np.mean(self.pos_err))), float(np.sqrt(np.mean(self.vel_err)))

    def one_id_each(self) -> bool:
        return all(len(set(v)) == 1 for v in self.ids.values() if v)


def run_static(walkers, params, seconds=8.0, hidden=None, clutter=0.0, seed=0, cal=CEILING) -> tuple[Scorer, WorldTracker]:
    rng = np.random.default_rng(seed)
    tracker = WorldTracker({"ceiling": cal}, params)
    scorer = Scorer(walkers)
    heights = np.array([w.height for w in walkers])
    for k in range(int(seconds * FPS)):
        t = k / FPS
        pos = np.stack([w.position(t) for w in walkers])
        keep = np.ones(len(walkers), dtype=bool) if hidden is None else ~hidden(t)
        boxes, _ = render_boxes(cal, cal.pose, pos[keep], heights[keep], rng, 1.0)
        if clutter:  # person-sized ghosts at random floor points, and random boxes of any size
            n_fp = rng.poisson(clutter)
            ghosts, _ = render_boxes(cal, cal.pose, rng.uniform([-5, 0], [5, 10], (n_fp, 2)), rng.uniform(1.5, 1.9, n_fp))
            n_fp = rng.poisson(2 * clutter)
            h = rng.uniform(30, 200, n_fp)
            junk = np.column_stack([rng.uniform(0, 560, n_fp), rng.uniform(0, 240, n_fp), 0.41 * h, h, np.ones(n_fp)])
            boxes = np.vstack([boxes, ghosts, junk])
        tracker.add_detections("ceiling", t, boxes)
        scorer.score(t, tracker.tracks_at(t, confirmed_only=True))
    return scorer, tracker


@pytest.mark.parametrize("association", ["nn", "nnjpda"])
def test_crossing_walkers_keep_identity(association):
    walkers = [Walker(-3.0, 2.0, 0.8, 0.4), Walker(3.0, 2.2, -0.8, 0.4), Walker(0.0, 7.0, 0.1, -0.5)]
    scorer, tracker = run_static(walkers, WorldTrackerParams(association=association))
    pos, vel = scorer.rmse()
    assert scorer.one_id_each(), scorer.ids
    assert pos < 0.10 and vel <= 0.15, (pos, vel)
    assert scorer.false_tracks == 0 and not tracker.rejections


def test_occlusion_gap_of_one_second():
    walkers = [Walker(-3.0, 3.0, 0.9, 0.0), Walker(2.0, 5.0, -0.5, 0.2)]

    def hidden(t: float) -> np.ndarray:
        return np.array([3.0 <= t < 4.0, False])

    scorer, _ = run_static(walkers, WorldTrackerParams(max_misses=20), hidden=hidden)
    assert scorer.one_id_each(), scorer.ids
    assert scorer.rmse()[1] <= 0.15


@pytest.mark.parametrize("association", ["nn", "nnjpda"])
def test_clutter_makes_no_lasting_false_tracks(association):
    walkers = [Walker(-2.0, 2.0, 0.6, 0.3), Walker(2.0, 6.0, -0.6, -0.2)]
    scorer, tracker = run_static(walkers, WorldTrackerParams(association=association), clutter=1.0, seed=3)
    assert scorer.one_id_each(), scorer.ids
    pos, vel = scorer.rmse()
    assert pos < 0.15 and vel <= 0.2
    frames = int(8.0 * FPS)
    assert scorer.false_tracks < 0.1 * frames  # clutter rarely reaches confirmation (3 hits in 5 frames)
    junk = tracker.rejections["implausible_height"] + tracker.rejections["ray_misses_floor"]
    assert junk > frames  # most of the ~2 random boxes per frame are not person-sized


def test_two_cameras_with_different_delays_fuse_in_stamp_order():
    walkers = [Walker(-2.0, 2.0, 0.7, 0.4), Walker(2.0, 6.0, -0.6, -0.3), Walker(0.0, 4.0, 0.0, 0.6)]
    cams = {"ceiling": CEILING, "side": SIDE}
    delays = {"ceiling": 0.05, "side": 0.3}
    rng = np.random.default_rng(5)
    arrivals: list[tuple[float, int, str, float, np.ndarray]] = []
    heights = np.array([w.height for w in walkers])
    n = 0
    for cid, cal in cams.items():
        offset = 0.0 if cid == "ceiling" else 0.5 / FPS  # the cameras are not synchronised
        for k in range(int(8.0 * FPS)):
            t = k / FPS + offset
            boxes, _ = render_boxes(cal, cal.pose, np.stack([w.position(t) for w in walkers]), heights, rng, 1.0)
            heapq.heappush(arrivals, (t + delays[cid] + rng.uniform(0, 0.02), n, cid, t, boxes))
            n += 1
    tracker = WorldTracker(cams, WorldTrackerParams(reorder_window_s=0.5))
    scorer = Scorer(walkers)
    fused_order: list[float] = []
    original_fuse = tracker._fuse
    tracker._fuse = lambda m: (fused_order.append(m.stamp), original_fuse(m))  # type: ignore[method-assign]
    while arrivals:
        arrival, _, cid, t, boxes = heapq.heappop(arrivals)
        tracker.add_detections(cid, t, boxes)
        scorer.score(arrival - 0.3, tracker.tracks_at(arrival - 0.3, confirmed_only=True))
    tracker.flush()
    assert fused_order == sorted(fused_order) and len(fused_order) == n
    assert tracker.rejections["late"] == 0
    assert scorer.one_id_each() and scorer.false_tracks == 0, (scorer.ids, scorer.false_tracks)
    pos, vel = scorer.rmse()
    assert pos < 0.12 and vel <= 0.15, (pos, vel)


def test_message_later_than_the_window_is_counted_not_fused():
    walkers = [Walker(0.0, 3.0, 0.5, 0.0)]
    cams = {"ceiling": CEILING, "side": SIDE}
    tracker = WorldTracker(cams, WorldTrackerParams(reorder_window_s=0.2))
    heights = np.array([1.75])
    for k in range(30):
        t = k / FPS
        boxes, _ = render_boxes(CEILING, CEILING.pose, walkers[0].position(t)[None], heights)
        tracker.add_detections("ceiling", t, boxes)
    stale = 5 / FPS
    boxes, _ = render_boxes(SIDE, SIDE.pose, walkers[0].position(stale)[None], heights)
    assert tracker.add_detections("side", stale, boxes) == 0
    assert tracker.rejections["late"] == 1
    assert len(tracker.tracks_at(30 / FPS, confirmed_only=True)) == 1


def test_onboard_camera_on_a_moving_robot():
    walkers = [Walker(6.0, 1.0, -0.6, 0.0), Walker(7.0, -1.5, 0.0, 0.5), Walker(5.0, 0.0, 0.0, 0.0)]
    cal = robot_camera(height=1.2, pitch_down=0.12)
    tracker = WorldTracker({"front": cal}, WorldTrackerParams())
    scorer = Scorer(walkers)
    rng = np.random.default_rng(2)
    heights = np.array([w.height for w in walkers])
    for k in range(int(5.0 * FPS)):
        t = k / FPS
        pose = (0.4 * t, 0.1 * np.sin(0.5 * t), 0.05 * np.sin(0.8 * t))  # driving forward, weaving a little
        world_from_cam = cal.world_from_camera(planar_pose(pose))
        boxes, _ = render_boxes(cal, world_from_cam, np.stack([w.position(t) for w in walkers]), heights, rng, 1.0)
        tracker.add_detections("front", t, boxes, robot_pose=pose)
        scorer.score(t, tracker.tracks_at(t, confirmed_only=True))
    assert scorer.one_id_each(), scorer.ids
    assert len({i for v in scorer.ids.values() for i in v}) == 3
    pos, vel = scorer.rmse()
    assert pos < 0.25 and vel <= 0.15, (pos, vel)


def test_batched_kalman_steps_match_filterpy():
    """The world tracker's batched predict/update equal filterpy's KalmanFilter.predict/update track by track."""
    from pdnav_core.tracking.kalman import cv_process_noise, cv_transition, new_cv_filter, predict_many, update_many

    rng = np.random.default_rng(4)
    f, q = cv_transition(2, 0.07), cv_process_noise(2, 0.07, 0.8)
    filters, zs, rs = [], [], []
    for _ in range(6):
        a = rng.normal(size=(2, 2))
        filters.append(new_cv_filter(rng.normal(size=2), a @ a.T + 0.1 * np.eye(2), 0.7))
        b = rng.normal(size=(2, 2))
        zs.append(rng.normal(size=2))
        rs.append(b @ b.T + 0.05 * np.eye(2))
    x, p = np.stack([k.x for k in filters]), np.stack([k.P for k in filters])
    x, p = predict_many(x, p, f, q)
    x, p = update_many(x, p, np.stack(zs), np.stack(rs))
    for k, z, r, xk, pk in zip(filters, zs, rs, x, p):
        k.predict(F=f, Q=q)
        k.update(z, R=r)
        np.testing.assert_allclose(xk, k.x, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(pk, k.P, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("measurement,cam_height,dist", [
    (m, h, d) for m in ("foot", "foot_height") for h, d in ((0.6, 5.0), (0.6, 12.0), (1.2, 6.0), (3.0, 5.0), (3.0, 9.0))])
def test_track_nees_within_chi_square_bounds(measurement, cam_height, dist):
    """Consistency of the whole world tracker: walkers drawn from the filter's own motion model (white-noise
    acceleration, start velocity from its prior), each with one height drawn from the height prior, foot and head
    pixels with the FloorNoise the tracker assumes; the track's position NEES at the end of N runs averages inside
    the 99% bounds of chi-square(2N) / N, for cameras below, near and above head height at several ranges. The gate
    is opened wide (a 1% gate miss would start a second track, which is association, not estimation). A person's
    height is the same in every frame: with ``foot_height`` the track carries it as a state, so the prior counts
    once (fusing each frame's fit, prior included, as independent failed this test from the 0.6 m camera)."""
    from scipy.stats import chi2

    from pdnav_core.geometry import FloorNoise
    from pdnav_core.geometry.height_prior import HeightPrior
    from pdnav_core.tracking.kalman import cv_process_noise, cv_transition

    noise = FloorNoise(pixel_sigma=1.5, width_frac=0.0, height_frac=0.0, max_range=40.0)
    params = WorldTrackerParams(reorder_window_s=0.0, measurement=measurement, floor_noise=noise, accel_std=0.3,
                                init_velocity_std=0.3, height_range=(0.5, 3.0), gate_probability=1 - 1e-6,
                                height_prior=HeightPrior(border_px=-1.0, max_position_std=40.0))
    cal = ceiling_camera((0.0, 0.0, cam_height), (0.0, dist, 0.85))
    rng = np.random.default_rng(7)
    runs, frames, dt = 100, 25, 1 / FPS
    f, q = cv_transition(2, dt), cv_process_noise(2, dt, params.accel_std**2)
    nees = []
    for _ in range(runs):
        tracker = WorldTracker({"cam": cal}, params)
        state = np.array([0.0, dist, *rng.normal(0, params.init_velocity_std, 2)])
        height = rng.normal(params.height_prior.mean, params.height_prior.std)
        for k in range(frames):
            if k:
                state = f @ state + rng.multivariate_normal(np.zeros(4), q)
            boxes, seen = render_boxes(cal, cal.pose, state[None, :2], np.array([height]), rng, noise.pixel_sigma)
            assert seen.all()
            tracker.add_detections("cam", k * dt, boxes)
        (track,) = tracker.tracks_at((frames - 1) * dt)
        e = np.array([track.x, track.y]) - state[:2]
        nees.append(e @ np.linalg.solve(track.cov, e))
    lo, hi = chi2.ppf([0.005, 0.995], 2 * runs) / runs
    assert lo <= np.mean(nees) <= hi, (np.mean(nees), lo, hi)


def test_mot_world_results_report_tentative_tracks_only_before_any_can_be_confirmed() -> None:
    """As SORT (and ``pdnav track --image-plane``): in the first ``confirm_hits`` frames the tentative tracks are
    reported, later only confirmed ones, so a one-frame false detection after the start is not."""
    from pdnav_core.tracking.mot_world import track_world_sequence
    from pdnav_core.tracking.presets import mot_world_params

    cal = ceiling_camera((0.0, 0.0, 3.0), (0.0, 6.0, 0.0))
    params = mot_world_params(min_score=0.0)
    frames = []
    for f in range(1, 11):
        people = [(0.05 * f, 6.0)] + ([(2.0, 8.0)] * (f == 7))  # the second one is seen once only
        boxes, _ = render_boxes(cal, cal.pose, np.array(people), np.full(len(people), 1.75))
        frames.append((f, boxes))
    res = track_world_sequence(frames, {"cam": cal}, "cam", params, 10.0, 0)
    per_frame = np.bincount(res.rows[:, 0].astype(int), minlength=11)
    assert per_frame[1:params.confirm_hits + 1].tolist() == [1] * params.confirm_hits  # tentative, reported
    assert per_frame[7] == 1 and len(np.unique(res.rows[:, 1])) == 1  # the one-frame box never shows


def test_mot_world_results_coast_a_missed_person_only_inside_the_image() -> None:
    """A person missed for 3 frames in view is reported at the predicted position; once they walked out of the
    image they are not, however long the coast (the tracker counts no misses out of view, so it keeps them)."""
    from pdnav_core.geometry import floor_to_image
    from pdnav_core.tracking.mot_world import track_world_sequence
    from pdnav_core.tracking.presets import mot_world_params

    cal = ceiling_camera((0.0, 0.0, 3.0), (0.0, 6.0, 0.0))
    frames, seen = [], []
    for f in range(1, 41):
        boxes, in_view = render_boxes(cal, cal.pose, np.array([[0.2 * f, 6.0]]), np.array([1.75]))
        frames.append((f, boxes[:0] if f in (10, 11, 12) else boxes))  # missed for 3 frames in view; none out of it
        seen.append(bool(in_view[0]))
    assert seen[0] and not seen[-1], "the walker should leave the view"
    res = track_world_sequence(frames, {"cam": cal}, "cam", mot_world_params(min_score=0.0), 10.0, 100)
    reported = set(res.rows[:, 0].astype(int))
    assert {10, 11, 12} <= reported
    assert floor_to_image(cal.camera, cal.pose, res.floor)[1].all()
    assert max(reported) <= max(f for f, s in zip(range(1, 41), seen) if s) + 2


def test_bearing_update_moves_a_track_across_its_ray_only():
    """The bearing-only update (``kalman.bearing_update``): a track 10 m out on the x axis, a floor point 12 m out
    at 5 degrees: the track moves onto the point's bearing at its own range (not to the point), the variance
    across the ray shrinks to about the point's, along the ray it stays, and the velocity is left alone where
    it is uncorrelated with the position."""
    from pdnav_core.tracking.kalman import bearing_update

    x = np.array([[10.0, 0.0, 0.3, -0.2]])
    p = np.diag([0.25, 0.25, 1.0, 1.0])[None]
    theta = np.deg2rad(5.0)
    z = 12.0 * np.array([[np.cos(theta), np.sin(theta)]])
    rot = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    r = (rot @ np.diag([4.0, 0.01]) @ rot.T)[None]  # 2 m along the point's ray, 0.1 m across
    xs, ps = bearing_update(x, p, z, r, np.zeros(2))
    bearing = np.arctan2(xs[0, 1], xs[0, 0])
    assert abs(np.hypot(*xs[0, :2]) - 10.0) < 0.05  # range kept
    assert 0.95 * theta < bearing < theta  # (0.05 rad)^2 prior against (0.1 / 12 rad)^2: gain 0.97
    np.testing.assert_allclose(xs[0, 2:], x[0, 2:])
    across = np.array([-np.sin(bearing), np.cos(bearing)])
    along = np.array([np.cos(bearing), np.sin(bearing)])
    assert across @ ps[0, :2, :2] @ across < 0.1 * 0.25  # about (0.1 m * 10 / 12)^2 = 0.007 m^2
    assert along @ ps[0, :2, :2] @ along > 0.24
    np.testing.assert_allclose(ps[0], ps[0].T)


def _occluded_far_walker(params: WorldTrackerParams) -> tuple[float, int]:
    """A level camera at head height (1.6 m), a person standing 18 m away and a nearer one (12 m) walking across in
    front of them. While the nearer box covers more than half of the middle half of the far one's bottom (its
    feet), the far box's bottom is moved a fifth of the way down to the nearer one's (what the foot refinement
    does with hidden feet). Returns the far person's largest floor error and the number of ids that tracked them
    (confirmed tracks more than 3 m behind the nearer person)."""
    cal = ceiling_camera((0.0, 0.0, 1.6), (0.0, 10.0, 1.6), focal=800.0)
    far, near = Walker(0.4, 18.0, 0.0, 0.0, 1.75), Walker(-3.0, 12.0, 0.4, 0.0, 1.7)
    rng = np.random.default_rng(5)
    tracker = WorldTracker({"cam": cal}, params)
    worst, ids = 0.0, set()
    for k in range(int(12 * FPS)):
        t = k / FPS
        boxes, seen = render_boxes(cal, cal.pose, np.stack([far.position(t), near.position(t)]), np.array([1.75, 1.7]),
                                   rng, 0.5)
        assert seen.all()
        (fx, fy, fw, fh, _), (nx, ny, nw, nh, _) = boxes
        covered = max(0.0, min(fx + 0.75 * fw, nx + nw) - max(fx + 0.25 * fw, nx)) / (0.5 * fw)
        if covered > 0.5:
            boxes[0, 3] += 0.2 * (ny + nh - fy - fh)  # 7 px, 2 foot-row std, 1.9 m toward the camera
        tracker.add_detections("cam", t, boxes)
        behind = [tr for tr in tracker.tracks_at(t, confirmed_only=True) if tr.y > 15.0]
        if behind:
            worst = max(worst, min(np.hypot(tr.x - far.x0, tr.y - far.y0) for tr in behind))
        ids |= {tr.id for tr in behind}
    return worst, len(ids)


def test_hidden_feet_give_the_bearing_not_the_range():
    """Per-box cue selection by the track (``hidden_feet_px``): with the rule the far person keeps one track, under
    0.5 m off, while a nearer person hides their feet (their boxes update its bearing only); without it the
    corrupted foot rows drag the track metres toward the camera."""
    from pdnav_core.tracking.presets import MOT_HIDDEN_FEET_PX

    base = WorldTrackerParams(max_position_std=3.0)
    with_rule, ids = _occluded_far_walker(dataclasses.replace(base, hidden_feet_px=MOT_HIDDEN_FEET_PX))
    without, _ = _occluded_far_walker(base)
    assert with_rule < 0.5 and ids == 1, (with_rule, ids)
    assert without > 1.5, without


def test_feet_span_is_checked():
    from pdnav_core.errors import ConfigError

    with pytest.raises(ConfigError, match="feet_span"):
        WorldTrackerParams(feet_span=1.5)
