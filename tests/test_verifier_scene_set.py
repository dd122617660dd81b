"""The scene training set (positives from boxed people, mislocated-box negatives), scene-folder labelling and the
paper-mode threshold calibration."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from pdnav_core.errors import InputError
from pdnav_core.geometry.boxes import box_iou
from pdnav_core.verifier.calibrate import equivalent_threshold, labelled_proposals, matched_scores
from pdnav_core.verifier.dataset import BuildConfig
from pdnav_core.verifier.scene_set import (
    SceneConfig, acf_boxes, build_scene_training_set, deformed, jittered_negatives,
)
from pdnav_core.verifier.verifier import load_verifier

PEOPLE = np.array([[41.0, 21.0, 40.0, 100.0], [151.0, 31.0, 50.0, 110.0]])
#: Scene detector output: on person 0 (IoU ~0.8: not a negative), half on person 0 (mislocated), far from both.
SCENE_DETS = np.array([[42.0, 22.0, 41.0, 100.0, 60.0], [41.0, 71.0, 41.0, 100.0, 30.0],
                       [231.0, 121.0, 20.0, 50.0, 10.0]])


class FixedDetector:
    def __init__(self, dets: np.ndarray) -> None:
        self.dets = dets

    def detect(self, rgb: np.ndarray) -> np.ndarray:
        return self.dets.copy()


def _voc(path: Path, boxes: np.ndarray, truncated: tuple[bool, ...]) -> None:
    objs = "".join(
        f"<object><name>person</name><truncated>{int(t)}</truncated><bndbox><xmin>{int(x)}</xmin><ymin>{int(y)}"
        f"</ymin><xmax>{int(x + w - 1)}</xmax><ymax>{int(y + h - 1)}</ymax></bndbox></object>"
        for (x, y, w, h), t in zip(boxes, truncated))
    path.write_text(f"<annotation><size><width>260</width><height>180</height></size>{objs}</annotation>")


def _write_scenes(root: Path, n: int = 5) -> tuple[Path, Path]:
    rng = np.random.default_rng(0)
    scenes, neg = root / "scenes", root / "neg"
    scenes.mkdir()
    neg.mkdir()
    for i in range(n):
        img = rng.integers(0, 60, (180, 260, 3), dtype=np.uint8)
        cv2.imwrite(str(scenes / f"s{i}.jpg"), img)
        _voc(scenes / f"s{i}.xml", PEOPLE, (False, True))  # person 1 truncated: no positive from it
    cv2.imwrite(str(scenes / "unboxed.jpg"), rng.integers(0, 60, (180, 260, 3), dtype=np.uint8))  # never read
    for i in range(3):
        cv2.imwrite(str(neg / f"n{i}.jpg"), rng.integers(0, 60, (120, 160, 3), dtype=np.uint8))
    return scenes, neg


def test_acf_boxes_keep_height_and_centre() -> None:
    b = acf_boxes(PEOPLE)
    assert np.allclose(b[:, 2], 0.41 * PEOPLE[:, 3]) and np.allclose(b[:, 3], PEOPLE[:, 3])
    assert np.allclose(b[:, 0] + b[:, 2] / 2, PEOPLE[:, 0] + PEOPLE[:, 2] / 2)


def test_deformed_edges_move_within_bounds() -> None:
    base = np.repeat(acf_boxes(PEOPLE[:1]), 500, axis=0)
    d = deformed(base, (0.08, 0.04), np.random.default_rng(1))
    w, h = base[0, 2], base[0, 3]
    left, right = d[:, 0] - base[:, 0], (d[:, 0] + d[:, 2]) - (base[:, 0] + base[:, 2])
    top, bottom = d[:, 1] - base[:, 1], (d[:, 1] + d[:, 3]) - (base[:, 1] + base[:, 3])
    assert np.abs(left).max() <= 0.08 * w + 1e-9 and np.abs(right).max() <= 0.08 * w + 1e-9
    assert np.abs(top).max() <= 0.04 * h + 1e-9 and np.abs(bottom).max() <= 0.04 * h + 1e-9
    assert np.abs(left).max() > 0.05 * w  # they do move
    assert box_iou(d, base[:1]).min() > 0.7  # still well placed


def test_jittered_negatives_overlap_a_person_but_never_match() -> None:
    cfg = SceneConfig(jitter_negatives=6)
    out = jittered_negatives(PEOPLE, np.array([True, True]), cfg, np.random.default_rng(0))
    assert len(out) == 12
    best = box_iou(out, PEOPLE).max(axis=1)
    assert best.min() >= 0.1 and best.max() < 0.45
    assert np.allclose(out[:, 2], 0.41 * out[:, 3])  # ACF-shaped
    assert len(jittered_negatives(PEOPLE, np.array([False, False]), cfg, np.random.default_rng(0))) == 0


def test_scene_training_set_kinds_split_and_cache(tmp_path: Path) -> None:
    scenes, neg = _write_scenes(tmp_path)
    cfg = SceneConfig(free=BuildConfig(num_negatives=50, per_image=2, val_fraction=0.4), deform_copies=2,
                      scene_proposals=5, jitter_negatives=3)
    free = FixedDetector(np.array([[5.0, 5.0, 20.0, 48.0, 50.0], [40.0, 20.0, 20.0, 48.0, 20.0]]))
    data = build_scene_training_set(scenes, neg, free, FixedDetector(SCENE_DETS), ("a", "b"), cfg, tmp_path / "c")
    c = data.manifest["counts"]
    # 5 scenes: 1 untruncated person x (1 + 2 deformed) x mirror = 6 positives each; of the 3 proposals only the
    # mislocated one (IoU 0.33), mirrored; 3 jittered boxes mirrored; person-free: 3 images x 2 views x 2.
    assert c["by_kind"] == {"positive": 30, "proposal": 10, "jitter": 30, "person_free": 12}
    assert c["scenes"] == 5 and c["positives"] == 30 and data.labels[:30].all() and not data.labels[30:].any()
    assert data.crops.shape == (82, 64, 64, 3)
    assert np.array_equal(data.crops[1], data.crops[0][:, ::-1])  # a crop is followed by its mirror
    # Split by scene: every window of a scene on one side.
    lo, hi = data.manifest["kind_ranges"]["positive"]
    val_pos = data.is_val[lo:hi].reshape(5, 6)
    assert np.all(val_pos == val_pos[:, :1]) and 0 < val_pos[:, 0].sum() < 5
    assert set(data.manifest["val_scenes"]) <= {f"s{i}.jpg" for i in range(5)}
    again = build_scene_training_set(scenes, neg, None, None, ("a", "b"), cfg, tmp_path / "c")
    assert np.array_equal(again.crops, data.crops) and np.array_equal(again.is_val, data.is_val)
    with pytest.raises(InputError, match="not cached"):
        build_scene_training_set(scenes, neg, None, None, ("a", "other"), cfg, tmp_path / "c")


def test_scene_folder_labels_only_proposals_touching_a_box(tmp_path: Path) -> None:
    scenes, _ = _write_scenes(tmp_path, n=2)
    acf, logits, labels = labelled_proposals(FixedDetector(SCENE_DETS), lambda rgb, d: d[:, 4] / 10, scenes)
    # Per scene the far proposal (maybe an unboxed person) is left out: 2 labelled of 3.
    assert acf.tolist() == [60.0, 30.0] * 2 and labels.tolist() == [True, False] * 2
    assert np.allclose(logits, acf / 10)
    assert matched_scores(FixedDetector(SCENE_DETS), [scenes], 100.0).tolist() == [60.0, 60.0]
    assert matched_scores(FixedDetector(SCENE_DETS), [scenes], 101.0).size == 0


def test_equivalent_threshold_keeps_the_reference_share() -> None:
    ref = np.arange(100.0)  # 40 keeps 60%
    own = np.linspace(0.0, 10.0, 1001)
    value, share = equivalent_threshold(ref, own, 40.0)
    assert share == pytest.approx(0.6) and value == pytest.approx(4.0)
    assert np.mean(own >= value) == pytest.approx(0.6, abs=1e-3)
    with pytest.raises(InputError, match="matched proposals"):
        equivalent_threshold(ref[:3], own, 40.0)


def test_eval_verifier_on_pennfudan_scenes(shared: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from pdnav.cli.main import main

    assert main(["eval", "verifier", "--sequence", "pennfudan"]) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res["sequence"].endswith("pennfudan_partial") and res["proposals"] > res["pedestrians"] > 100
    # The shipped weights (trained with mislocated-box negatives) separate placement on scenes they never saw:
    # 0.85 measured, against 0.69 for the weights trained on crops and person-free negatives alone.
    assert res["auc_cnn_logit"] > 0.8


def test_train_verifier_command_on_scenes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from pdnav.cli.main import main

    scenes, neg = _write_scenes(tmp_path, n=4)
    save = tmp_path / "v.pt"
    assert main(["train", "verifier", "--num-blocks", "2", "--freeze", "1", "--epochs", "1", "--batch", "8",
                 "--acf-model", "default", "--mine-trees", "4", "--min-score=-1e9", "--per-image", "3",
                 "--scene-acf-model", "large", "--scene-dir", str(scenes), "--neg-dir", str(neg),
                 "--cache", str(tmp_path / "cache"), "--out", str(tmp_path / "run"), "--save", str(save),
                 "--crop-context", "1.5,1.8", "--no-fusion", "--no-progress"]) == 0
    log = json.loads((tmp_path / "v_train.log.json").read_text())
    assert log["positives"] == "scenes" and log["manifest"]["recipe"] == "scenes"
    # The crop window is part of the training set and travels with the weights to inference.
    assert log["manifest"]["config"]["free"]["context"] == [1.5, 1.8] and log["context"] == [1.5, 1.8]
    assert load_verifier(save, mode="paper", backend="torch").context == (1.5, 1.8)
    kinds = log["trainset_counts"]["by_kind"]
    assert kinds["positive"] == 4 * 6 and kinds["jitter"] == 4 * 8 and kinds["person_free"] == 3 * 2 * 3
    assert save.is_file() and save.with_suffix(".int8.onnx").is_file()
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["weights"] == str(save)
