"""Tests of the AdaBoost / depth-2 tree trainer (pdnav_core.acf.boost) and the window geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pdnav_core.acf import windows as W
from pdnav_core.acf.boost import TreeParams, apply_clf, quantise, train_boosted, train_tree

ALL_FEATURES = TreeParams(frac_ftrs=1.0)


def test_quantise_rounds_half_up_over_padded_range() -> None:
    """x in {0, 1, 2.55}: xMin = -0.01, xMax = 2.56, step = 2.57/255; 1 -> 1.01/step = 100.2 -> 100;
    the maximum maps to 2.56/step = 254.0 -> 254 (the +-0.01 margin keeps it off the last bin)."""
    q = quantise(np.array([[0.0], [1.0]], np.float32), np.array([[2.55]], np.float32))
    step = 2.57 / 255
    assert q.x_step[0] == pytest.approx(step)
    assert q.x0[0].tolist() == [1, int(math.floor(1.01 / step + 0.5))]
    assert q.x1[0].tolist() == [254]


def test_root_split_is_the_weighted_error_minimum() -> None:
    """With all features sampled, the root split equals a brute-force search over features and bins."""
    rng = np.random.default_rng(3)
    x0 = rng.normal(0, 1, (60, 5)).astype(np.float32)
    x1 = rng.normal(0, 1, (40, 5)).astype(np.float32)
    x1[:, 2] += 1.5
    q = quantise(x0, x1)
    w0, w1 = np.full(60, 0.5 / 60), np.full(40, 0.5 / 40)
    nodes, _, _, _ = train_tree(q, w0, w1, np.random.default_rng(0), ALL_FEATURES)
    best = (2.0, -1, -1)
    for f in range(5):
        for b in range(256):
            e = w1[q.x1[f] <= b].sum() + w0[q.x0[f] > b].sum()  # positives left, negatives right
            e = min(e, 1 - e)
            if e < best[0] - 1e-12:
                best = (e, f, b)
    assert nodes["fids"][0] == best[1] == 2
    assert nodes["thrs"][0] == pytest.approx(q.x_min[2] + q.x_step[2] * (best[2] + 0.5))


def test_separable_data_hand_case() -> None:
    """One feature, negatives {0,1,2}, positives {3,4,5}: the root splits between 2 and 3; both children
    are pure, so they get dummy splits; the tree error is 0, alpha clamps to 5 and leaves are +-5 + 0.005.
    The loss exp(-5), exp(-10), ... stays above 1e-40, so all 3 trees are trained, all the same."""
    x0 = np.array([[0.0], [1.0], [2.0]], np.float32)
    x1 = np.array([[3.0], [4.0], [5.0]], np.float32)
    clf = train_boosted(x0, x1, 3, np.random.default_rng(0), ALL_FEATURES)
    assert clf.n_weak == 3
    np.testing.assert_allclose(clf.losses, np.exp([-5.0, -10.0, -15.0]), rtol=1e-9)
    thr = float(clf.thrs[0, 0])
    assert 2.0 < thr < 3.0
    np.testing.assert_allclose(clf.hs[3:, 0], [-4.995, -4.995, 5.005, 5.005], atol=1e-5)
    np.testing.assert_array_equal(clf.child[:, 0], [2, 4, 6, 0, 0, 0, 0])
    s = apply_clf(clf, np.concatenate([x0, x1]))
    np.testing.assert_allclose(s, [3 * -4.995] * 3 + [3 * 5.005] * 3, atol=1e-4)


def test_boosting_learns_and_is_deterministic() -> None:
    rng = np.random.default_rng(7)
    x0 = rng.normal(0, 1, (300, 64)).astype(np.float32)
    x1 = rng.normal(0, 1, (200, 64)).astype(np.float32)
    x1[:, :8] += 0.8
    a = train_boosted(x0, x1, 20, np.random.default_rng(1), TreeParams(frac_ftrs=0.25))
    b = train_boosted(x0, x1, 20, np.random.default_rng(1), TreeParams(frac_ftrs=0.25))
    c = train_boosted(x0, x1, 20, np.random.default_rng(2), TreeParams(frac_ftrs=0.25))
    for k in ("fids", "thrs", "hs", "weights"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
    assert not np.array_equal(a.fids, c.fids)
    assert np.all(np.diff(a.losses) < 0)  # AdaBoost's exponential loss falls with every tree
    acc = ((apply_clf(a, x1) > 0).mean() + (apply_clf(a, x0) <= 0).mean()) / 2
    assert acc > 0.9
    assert np.all(a.errs < 0.5)


def test_bad_shapes_raise() -> None:
    with pytest.raises(ValueError, match="equal F"):
        train_boosted(np.zeros((3, 2), np.float32), np.zeros((3, 3), np.float32), 1, np.random.default_rng(0))
    with pytest.raises(ValueError, match="at least one"):
        train_boosted(np.zeros((0, 2), np.float32), np.zeros((3, 2), np.float32), 1, np.random.default_rng(0))


def test_inria_crop_window_geometry() -> None:
    """Person box of a 96x160 crop: h 96, w 39.36 centred at (49, 81); grown by [1.92, 128/41] it is
    122.88 x 184.32 at (-12.44, -11.16): crop cols -12..110 and rows -11..172 (1-based)."""
    box = W.inria_crop_box()
    np.testing.assert_allclose(box, [49 - 19.68, 33, 39.36, 96])
    big = W.window_boxes(box)[0]
    np.testing.assert_allclose(big, [-12.44, -11.16, 122.88, 184.32])
    assert W.model_ds_big() == (192, 128)


def test_crop_replicates_edges() -> None:
    """A crop hanging 2 px off the left/top edge repeats the first column/row (no resize: size kept)."""
    img = np.arange(5 * 6 * 3, dtype=np.uint8).reshape(5, 6, 3)
    p = W.crop_window(img, np.array([-1.0, -1.0, 4.0, 3.0]), out_hw=(3, 4))
    np.testing.assert_array_equal(p[:, 0], p[:, 2])
    np.testing.assert_array_equal(p[0], p[2])
    np.testing.assert_array_equal(p[2, 2], img[0, 0])
    np.testing.assert_array_equal(p[2, 3], img[0, 1])


def test_negative_grid() -> None:
    """A 300 x 200 (h x w) image: ny0 = sqrt(25*300/200) = 6.12, nx = ceil(25/6.12) = 5, ny = 7."""
    b = W.negative_grid_boxes(300, 200)
    assert b.shape == (25, 4)
    np.testing.assert_allclose(b[0], [1, 1, 41, 100])
    np.testing.assert_allclose(b[1, :2], [1, 1 + (300 - 100 - 1) / 6])  # column-major: y varies first
    assert b[:, 0].max() <= 200 - 41 and b[:, 1].max() <= 300 - 100
    assert W.negative_grid_boxes(50, 200).shape == (0, 4)


def test_jitter_shifts_and_measured_centre() -> None:
    """nTrn = 3, mTrn = 2 gives the 9 translations {-2, 0, 2}^2 (x varies slowest); nTrn = 1 gives none.
    The measured person centre (dy = -2.4) moves the window rows up by 2.4 px: crop start -13 instead of -11."""
    s = W.jitter_shifts(3, 2)
    assert s.shape == (9, 2) and {tuple(v) for v in s} == {(a, b) for a in (-2, 0, 2) for b in (-2, 0, 2)}
    np.testing.assert_array_equal(W.jitter_shifts(), [[0.0, 0.0]])
    big = W.window_boxes(W.inria_crop_box(dy=W.INRIA_CROP_DY))[0]
    assert W.matlab_round(big[1] + 0.5 - 1e-15) == -13


def test_part_windows_are_below_the_match_threshold(tmp_path) -> None:
    """A part box 0.7 x the person's height (same aspect, inside it) has IoU 0.7^2 = 0.49 < 0.5 with it."""
    from pdnav_core.eval.detection import overlaps

    person = W.inria_crop_box(dy=W.INRIA_CROP_DY)
    h, w = 0.7 * person[3], 0.7 * person[2]
    top = np.array([[person[0] + (person[2] - w) / 2, person[1], w, h]])
    assert overlaps(top, person[None], np.zeros(1, bool))[0, 0] == pytest.approx(0.49)
    import cv2

    img = np.random.default_rng(0).integers(0, 255, (160, 96, 3), dtype=np.uint8)
    cv2.imwrite(str(tmp_path / "a.png"), img)
    wins = W.inria_part_windows(tmp_path)
    assert wins.shape == (2, 192, 128, 3)


def test_too_big_window_is_centred_and_below_the_match_threshold(tmp_path) -> None:
    """The too-big negative's object box is 1.45 x the person about its centre: IoU 1 / 1.45^2 = 0.476."""
    import cv2

    from pdnav_core.eval.detection import overlaps

    person = W.inria_crop_box(dy=W.INRIA_CROP_DY)
    s = 1.45
    big = np.array([[person[0] + person[2] * (1 - s) / 2, person[1] + person[3] * (1 - s) / 2,
                     s * person[2], s * person[3]]])
    assert overlaps(big, person[None], np.zeros(1, bool))[0, 0] == pytest.approx(1 / s**2)
    # A white stripe as wide as the person, centred: it covers 1.45x fewer window columns than in the positive.
    img = np.zeros((160, 96, 3), np.uint8)
    img[:, 29:69] = 255
    cv2.imwrite(str(tmp_path / "a.png"), img)
    wins = W.inria_big_windows(tmp_path)
    pos = W.inria_positive_windows(tmp_path)
    assert wins.shape == pos.shape == (1, 192, 128, 3)
    def white(win: np.ndarray) -> float:
        return float((win[96, :, 0] > 127).sum())  # white columns of the middle row

    assert white(pos[0]) / white(wins[0]) == pytest.approx(1.45, rel=0.06)
    cols = np.flatnonzero(wins[0][96, :, 0] > 127)
    assert abs((cols[0] + cols[-1]) / 2 - 63.5) <= 1.5  # centred
