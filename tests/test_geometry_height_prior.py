"""Foot + height floor measurement: exactness, NEES consistency, range error against camera height, cue rules."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from pdnav_core.geometry import CameraModel, FloorNoise, look_at, project_boxes
from pdnav_core.geometry.height_prior import Cues, HeightPrior, cue_mask, fuse_foot_and_height
from pdnav_core.geometry.transforms import RigidTransform
from pdnav_core.tracking.params import WorldTrackerParams
from pdnav_core.tracking.synthetic import ASPECT, Walker
from pdnav_core.tracking.world import WorldTracker
from pdnav_core.geometry.calibration import Calibration

NOISE = FloorNoise(pixel_sigma=1.0, width_frac=0.05, height_frac=0.02, max_range=40.0)


def _level_camera(height: float, pitch_down: float = 0.0, focal: float = 600.0) -> tuple[CameraModel, RigidTransform]:
    cam = CameraModel(fx=focal, fy=focal, cx=319.5, cy=239.5, width=640, height=480)
    return cam, look_at((0.0, 0.0, height), (0.0, 10.0, height - 10.0 * np.tan(pitch_down)))


def _all_cues(n: int) -> Cues:
    return Cues(foot=np.ones(n, bool), top=np.ones(n, bool), extra_u_var=np.zeros(n))


def _pixels(cam: CameraModel, pose: RigidTransform, xy: np.ndarray, heights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    inv = pose.inverse()
    foot, _ = cam.project(inv.apply(np.column_stack([xy, np.zeros(len(xy))])))
    head, _ = cam.project(inv.apply(np.column_stack([xy, heights])))
    return foot, head


def _boxes(foot: np.ndarray, top_v: np.ndarray) -> np.ndarray:
    h = foot[:, 1] - top_v
    w = ASPECT * h
    return np.column_stack([foot[:, 0] - 0.5 * w, top_v, w, h])


def _noisy_boxes(cam, pose, xy, prior, rng, n, row_offset_std=0.0):
    """n noisy boxes of a person at ``xy`` drawn from the measurement model: height ~ prior, rows ~ FloorNoise."""
    heights = rng.normal(prior.mean, prior.std, n)
    foot, head = _pixels(cam, pose, np.repeat(xy[None], n, axis=0), heights)
    h = foot[:, 1] - head[:, 1]
    su = np.sqrt(NOISE.pixel_sigma**2 + (NOISE.width_frac * ASPECT * h) ** 2)
    sv = np.sqrt(NOISE.pixel_sigma**2 + (NOISE.height_frac * h) ** 2)
    shift = rng.normal(0.0, row_offset_std * cam.fy, n)
    foot = foot + np.column_stack([rng.normal(0, su), rng.normal(0, sv) + shift])
    top_v = head[:, 1] + rng.normal(0, sv) + shift
    return _boxes(foot, top_v)


@pytest.mark.parametrize("height,pitch", [(0.8, 0.0), (1.2, 0.05), (3.0, 0.25)])
def test_noise_free_boxes_give_the_person_exactly(height, pitch):
    cam, pose = _level_camera(height, pitch)
    truth = np.array([[0.5, 4.0], [-1.0, 7.0], [1.0, 11.0]])
    hts = np.array([1.7, 1.6, 1.85])
    foot, head = _pixels(cam, pose, truth, hts)
    for i in range(3):  # one box at a time: the person's own height as the prior
        fp = fuse_foot_and_height(cam, pose, _boxes(foot[i:i + 1], head[i:i + 1, 1]), NOISE,
                                  HeightPrior(mean=hts[i], std=0.1), _all_cues(1))
        assert fp.valid.all()
        np.testing.assert_allclose(fp.xy[0], truth[i], atol=1e-6)
        np.testing.assert_allclose(fp.height[0], hts[i], atol=1e-6)


@pytest.mark.parametrize("height,pitch,dist,pitch_std", [
    (0.8, 0.0, 5.0, 0.0), (0.8, 0.0, 12.0, 0.0), (1.5, 0.02, 8.0, 0.0), (3.0, 0.25, 6.0, 0.0),
    (1.2, 0.0, 8.0, 0.01)])
def test_nees_within_chi_square_bounds(height, pitch, dist, pitch_std):
    """Normalised estimation error squared of the floor point, averaged over N draws, lies in its 99% bounds."""
    cam, pose = _level_camera(height, pitch)
    prior = HeightPrior(pitch_std=pitch_std)
    rng = np.random.default_rng(int(height * 100 + dist))
    n = 400
    xy = np.array([0.7, dist])
    boxes = _noisy_boxes(cam, pose, xy, prior, rng, n, row_offset_std=pitch_std)
    fp = fuse_foot_and_height(cam, pose, boxes, NOISE, prior, _all_cues(n))
    assert fp.valid.all()
    err = fp.xy - xy
    nees = np.einsum("ni,nij,nj->n", err, np.linalg.inv(fp.cov), err)
    lo, hi = chi2.ppf([0.005, 0.995], 2 * n) / n
    assert lo <= nees.mean() <= hi, (nees.mean(), lo, hi)


def _range_std(cam, pose, fp_cov, xy):
    u = xy / np.linalg.norm(xy)
    return float(np.sqrt(u @ fp_cov @ u))


@pytest.mark.parametrize("height", [0.6, 1.0, 1.7, 2.8])
def test_range_std_against_camera_height_matches_the_level_camera_formula(height):
    """Level camera, range d: foot cue relative std ``s d / h_c``, head cue ``sqrt(s² d² + σ_H²) / |h_c - H|``
    (``s`` the row std in normalised units); fused = their inverse-variance combination; none at head height."""
    cam, pose = _level_camera(height)
    prior = HeightPrior()
    for d in (5.0, 10.0, 20.0):
        xy = np.array([0.0, d])
        foot, head = _pixels(cam, pose, xy[None], np.array([prior.mean]))
        box = _boxes(foot, head[:, 1])
        fused = _range_std(cam, pose, fuse_foot_and_height(cam, pose, box, NOISE, prior, _all_cues(1)).cov[0], xy)
        only_foot = _range_std(cam, pose, project_boxes(cam, pose, box, NOISE).cov[0], xy)
        s = np.sqrt(NOISE.pixel_sigma**2 + (NOISE.height_frac * box[0, 3]) ** 2) / cam.fy
        rel_foot = s * d / height
        rel_head = np.sqrt(s**2 * d**2 + prior.std**2) / max(abs(height - prior.mean), 1e-9)
        rel_fused = 1 / np.sqrt(1 / rel_foot**2 + 1 / rel_head**2)
        assert only_foot / d == pytest.approx(rel_foot, rel=0.05)
        assert fused / d == pytest.approx(rel_fused, rel=0.05)


def test_with_a_tilt_error_range_comes_from_the_box_height():
    """A common row offset (pitch error, 0.01 rad) spoils the foot row (relative range error ~0.01 d / h_c = 6.7%
    at 10 m); the box height (~6% from the 0.1 m height spread) is unaffected, so fusing cuts the error."""
    cam, pose = _level_camera(1.5, 0.02)
    prior = HeightPrior(pitch_std=0.01)
    rng = np.random.default_rng(3)
    n = 400
    xy = np.array([0.0, 10.0])
    boxes = _noisy_boxes(cam, pose, xy, prior, rng, n, row_offset_std=0.01)
    fused = fuse_foot_and_height(cam, pose, boxes, NOISE, prior, _all_cues(n))
    foot = project_boxes(cam, pose, boxes, NOISE)
    rmse = lambda p: float(np.sqrt(np.nanmean(np.sum((p.xy - xy) ** 2, axis=1))))  # noqa: E731
    assert rmse(fused) < 0.75 * rmse(foot)
    # and its covariance says so: range std within 25% of the empirical one
    emp = np.std(fused.xy[:, 1])
    assert abs(np.sqrt(np.mean(fused.cov[:, 1, 1])) / emp - 1) < 0.25


def test_cue_rules():
    w, h = 640, 480
    boxes = np.array([
        [100.0, 200.0, 40.0, 279.5],   # bottom at the image border: foot dropped
        [300.0, 0.5, 40.0, 200.0],     # top at the border: head dropped
        [0.0, 100.0, 40.0, 100.0],     # left border: centre unsure
        [500.0, 80.0, 30.0, 100.0],    # far person (head above the nearer one) ...
        [480.0, 90.0, 60.0, 150.0],    # ... whose feet this nearer one hides
    ])
    c = cue_mask(boxes, w, h)
    np.testing.assert_array_equal(c.foot, [False, True, True, False, True])
    np.testing.assert_array_equal(c.top, [True, False, True, True, True])
    assert c.extra_u_var[2] == pytest.approx(20.0**2) and c.extra_u_var[[0, 1, 3, 4]].sum() == 0


def test_box_without_range_cue_is_invalid_and_cut_box_keeps_range_from_the_other():
    cam, pose = _level_camera(0.8)
    xy = np.array([[0.3, 6.0]])
    foot, head = _pixels(cam, pose, xy, np.array([1.7]))
    box = _boxes(foot, head[:, 1])
    none = Cues(np.zeros(1, bool), np.zeros(1, bool), np.zeros(1))
    assert not fuse_foot_and_height(cam, pose, box, NOISE, HeightPrior(), none).valid[0]
    head_only = Cues(np.zeros(1, bool), np.ones(1, bool), np.zeros(1))
    fp = fuse_foot_and_height(cam, pose, box, NOISE, HeightPrior(), head_only)
    assert fp.valid[0]
    np.testing.assert_allclose(fp.xy[0], xy[0], atol=1e-6)
    assert fp.cov[0, 1, 1] > fuse_foot_and_height(cam, pose, box, NOISE, HeightPrior(), _all_cues(1)).cov[0, 1, 1]


def test_world_tracker_with_foot_height_tracks_a_walker_from_a_low_camera():
    cam, pose = _level_camera(0.7)
    cal = Calibration(camera=cam, mount="static", pose=pose)
    walker = Walker(-1.0, 8.0, 0.5, 0.0, 1.7)
    rng = np.random.default_rng(5)
    params = WorldTrackerParams(measurement="foot_height", reorder_window_s=0.0)
    tracker = WorldTracker({"cam": cal}, params)
    errs = []
    for f in range(60):
        t = f / 15.0
        box = _noisy_boxes(cam, pose, walker.position(t), HeightPrior(std=0.0001), rng, 1)
        tracker.add_detections("cam", t, np.column_stack([box, [50.0]]))
        tracks = tracker.tracks_at(t, confirmed_only=True)
        if f > 20:
            assert len(tracks) == 1
            errs.append(np.hypot(tracks[0].x - walker.position(t)[0], tracks[0].y - walker.position(t)[1]))
    assert np.median(errs) < 0.3
    with pytest.raises(Exception, match="measurement"):
        WorldTrackerParams(measurement="head")  # type: ignore[arg-type]


@pytest.mark.parametrize("cam_height,target", [(8.0, (0.0, 5.0, 0.0)), (1.5, (0.0, 10.0, 1.2)), (0.6, (0.0, 8.0, 0.9))])
def test_default_iterations_reach_the_minimum(cam_height, target):
    """The shipped iteration count converges from the start (a camera looking down steeply included, where the
    box-height range of a level camera is far off): more iterations change no fit."""
    cam = CameraModel(fx=300.0, fy=300.0, cx=319.5, cy=239.5, width=640, height=480)
    pose = look_at((0.0, -3.0, cam_height), target)
    rng = np.random.default_rng(5)
    xy = np.column_stack([rng.uniform(-2, 2, 30), rng.uniform(2, 9, 30)])
    foot, head = _pixels(cam, pose, xy, rng.normal(1.75, 0.08, 30))
    boxes = _boxes(foot + rng.normal(0, 1.5, foot.shape), head[:, 1] + rng.normal(0, 1.5, 30))
    inside = (boxes[:, 0] > 3) & (boxes[:, 0] + boxes[:, 2] < 637) & (boxes[:, 1] > 3) & (boxes[:, 1] + boxes[:, 3] < 477)
    fp = fuse_foot_and_height(cam, pose, boxes[inside], NOISE, HeightPrior(), _all_cues(int(inside.sum())))
    ref = fuse_foot_and_height(cam, pose, boxes[inside], NOISE, HeightPrior(iterations=40), _all_cues(int(inside.sum())))
    assert fp.valid.sum() >= 10
    np.testing.assert_allclose(fp.xy, ref.xy, atol=1e-3)
