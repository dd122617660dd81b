"""Foot-row refinement: crop geometry, jitter targets, learning a synthetic foot row, model files, the shipped model."""

from __future__ import annotations

import numpy as np
import pytest

from pdnav_core.errors import InputError, ModelFormatError
from pdnav_core.tracking import foot_refine as fr
from pdnav_core.tracking.foot_refine import FootRefiner, Jitter, TrainConfig, foot_crops, jittered_boxes


def _scene(rng: np.random.Generator, n: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """A 240×320 image of n dark figures on a textured light floor and their exact boxes (x, y, w, h)."""
    img = rng.integers(150, 230, (240, 320, 3)).astype(np.uint8)
    boxes = []
    for k in range(n):
        h = rng.uniform(50, 90)
        w = 0.4 * h
        x = 10 + k * 75 + rng.uniform(0, 75 - w - 5)
        y = rng.uniform(5, 235 - h)
        img[int(round(y)):int(round(y + h)), int(round(x)):int(round(x + w))] = rng.integers(10, 70, 3)
        boxes.append([round(x), round(y), round(x + w) - round(x), round(y + h) - round(y)])
    return img, np.array(boxes, dtype=np.float64)


def test_crop_puts_the_box_bottom_at_its_fixed_row_and_repeats_the_border():
    img = np.zeros((200, 100, 3), np.uint8)
    img[120:] = 255  # bright from row 120 down
    box = np.array([[30.0, 40.0, 32.0, 80.0]])  # bottom at 120
    crop = foot_crops(img, box)[0, :, :, 0].astype(float)
    edge = int(np.argmax(np.diff(crop[:, fr.CROP_COLS // 2]) > 60)) + 1
    assert abs(edge - fr.CROP_ROWS * fr.CROP_ABOVE / (fr.CROP_ABOVE + fr.CROP_BELOW)) <= 1
    cut = foot_crops(img, np.array([[-20.0, 150.0, 30.0, 45.0]]))  # off the left and bottom edges
    assert cut.shape == (1, fr.CROP_ROWS, fr.CROP_COLS, 3) and cut.max() == 255


def test_jittered_targets_point_back_at_the_annotated_bottom():
    gt = np.array([[10.0, 20.0, 40.0, 100.0], [200.0, 50.0, 30.0, 70.0]])
    boxes, t = jittered_boxes(gt, Jitter(copies=50), np.random.default_rng(0))
    assert boxes.shape == (100, 4)
    np.testing.assert_allclose(boxes[:, 1] + boxes[:, 3] * (1 + t), np.repeat(gt[:, 1] + gt[:, 3], 50))
    np.testing.assert_allclose(boxes[:, 2] / boxes[:, 3], 0.41)
    assert 0.02 < np.std(t) < 0.08 and np.all(np.abs(t) <= fr.MAX_SHIFT)


def _samples(seed: int, scenes: int) -> tuple[np.ndarray, np.ndarray, list]:
    rng = np.random.default_rng(seed)
    crops, targets, frames = [], [], []
    for _ in range(scenes):
        img, gt = _scene(rng)
        b, t = jittered_boxes(gt, Jitter(copies=8), rng)
        crops.append(foot_crops(img, b))
        targets.append(t)
        frames.append((img, b, t))
    return np.concatenate(crops), np.concatenate(targets), frames


def test_training_learns_where_a_figure_ends_and_refine_moves_only_the_bottom(tmp_path):
    crops, t, _ = _samples(0, 60)
    refiner = fr.train(crops, t, TrainConfig(epochs=6, batch=64, lr=3e-3), log=lambda _: None)
    _, _, held_out = _samples(1, 10)
    res, before = [], []
    for img, b, tb in held_out:
        res.append(tb - refiner.offsets(img, b))
        before.append(tb)
        out = refiner.refine(img, np.column_stack([b, np.ones(len(b))]))
        np.testing.assert_allclose(out[:, [0, 1, 2, 4]], np.column_stack([b[:, :3], np.ones(len(b))]))
    res, before = np.concatenate(res), np.concatenate(before)
    assert np.std(res) < 0.5 * np.std(before)
    path = tmp_path / "foot.pt"
    refiner.save(path)
    again = FootRefiner.load(path)
    img, b, _ = held_out[0]
    np.testing.assert_allclose(again.offsets(img, b), refiner.offsets(img, b), atol=1e-6)
    assert refiner.refine(img, np.zeros((0, 5))).shape == (0, 5)
    bad = np.array([[np.nan, 10.0, 20.0, 50.0, 1.0], [10.0, 10.0, 20.0, -5.0, 1.0], [*b[0], 1.0]])
    out = refiner.refine(img, bad)  # bad boxes pass unchanged for the tracker to count; the good one is refined
    np.testing.assert_array_equal(out[:2], bad[:2])
    assert out[2, 3] == pytest.approx(refiner.refine(img, bad[2:])[0, 3])
    with pytest.raises(InputError):
        refiner.offsets(img.astype(np.float32), b)


def test_bad_model_files_are_refused(tmp_path):
    import torch

    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a model")
    with pytest.raises(ModelFormatError):
        FootRefiner.load(junk)
    other = tmp_path / "other.pt"
    torch.save({"header": {"version": 99, "crop": [1, 2]}, "state": {}}, str(other))
    with pytest.raises(ModelFormatError, match="does not match"):
        FootRefiner.load(other)


def test_shipped_model_reduces_the_bottom_row_error_on_penn_fudan(shared):
    """Penn-Fudan is not in the shipped model's training data (INRIA full scenes)."""
    from pdnav_core.acf.scenes import annotated_scenes
    from tests.conftest import require_path

    scenes = annotated_scenes(require_path(shared / "datasets" / "pennfudan_partial"))
    r = fr.scene_errors(fr.load_foot_refiner("default"), scenes)
    assert r["boxes"] > 200
    assert r["after_std"] < 0.85 * r["before_std"] and abs(r["after_mean"]) < 0.01


def test_shipped_model_undoes_moved_bottoms_on_tud_stadtmitte(shared):
    """Ground-truth boxes of TUD-Stadtmitte (not training data) with their bottoms moved by ±5% of the height, as
    the detector's wrong pyramid scales do: the refined bottoms (with the TUD annotators' convention, measured on
    TUD-Campus) lie much nearer the true ones."""
    from pdnav_core.io.frames import read_image
    from pdnav_core.tracking.presets import MOT_FOOT_CONVENTION
    from tests.conftest import require_path

    seq = require_path(shared / "datasets" / "mot15" / "TUD-Stadtmitte")
    gt = np.loadtxt(seq / "gt" / "gt.txt", delimiter=",")
    model = fr.load_foot_refiner("default")
    rng = np.random.default_rng(0)
    before, after = [], []
    for f in range(1, 180, 12):
        g = gt[gt[:, 0] == f, 2:6]
        g = g[g[:, 1] + g[:, 3] < 470]  # feet in the image
        moved = g.copy()
        moved[:, 3] *= 1 + rng.choice([-0.05, 0.05], len(g))
        out = model.refine(read_image(seq / "img1" / f"{f:06d}.jpg"), moved, MOT_FOOT_CONVENTION)
        np.testing.assert_array_equal(out[:, :3], moved[:, :3])
        true_bottom = g[:, 1] + g[:, 3]
        before.append((moved[:, 1] + moved[:, 3] - true_bottom) / g[:, 3])
        after.append((out[:, 1] + out[:, 3] - true_bottom) / g[:, 3])
    before, after = np.concatenate(before), np.concatenate(after)
    assert len(before) > 60
    assert np.sqrt(np.mean(after**2)) < 0.7 * np.sqrt(np.mean(before**2))
