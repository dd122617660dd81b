"""Training-set builder (positives, mined negatives, grouped split, cache) and a tiny end-to-end training run."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from pdnav.cli.main import main
from pdnav_core.errors import InputError
from pdnav_core.verifier.dataset import BuildConfig, build_training_set, inria_group
from pdnav_core.verifier.network import NetConfig, load_checkpoint
from pdnav_core.verifier.train import TrainConfig, roc_auc, train_verifier
from pdnav_core.verifier.verifier import Verifier


class FixedDetector:
    """Stub ACF: three boxes per image, scores 50, 20, 5."""

    def __init__(self) -> None:
        self.calls = 0

    def detect(self, rgb: np.ndarray) -> np.ndarray:
        self.calls += 1
        return np.array([[5.0, 5.0, 20.0, 48.0, 50.0], [40.0, 20.0, 20.0, 48.0, 20.0], [70.0, 40.0, 25.0, 60.0, 5.0]])


def _write_sets(root: Path, n_pairs: int = 6, n_neg: int = 4) -> tuple[Path, Path]:
    rng = np.random.default_rng(0)
    pos, neg = root / "pos", root / "neg"
    pos.mkdir()
    neg.mkdir()
    for i in range(n_pairs):
        img = rng.integers(0, 40, (160, 96, 3), dtype=np.uint8)
        img[30:130, 36:60] = 230  # a bright upright "person"
        cv2.imwrite(str(pos / f"crop{i:06d}a.png"), img)
        cv2.imwrite(str(pos / f"crop{i:06d}b.png"), img[:, ::-1])
    for i in range(n_neg):
        cv2.imwrite(str(neg / f"n{i}.jpg"), rng.integers(0, 60, (120, 160, 3), dtype=np.uint8))
    return pos, neg


def test_inria_group_pairs_window_and_mirror() -> None:
    assert inria_group("crop001001a.png") == inria_group("crop001001b.png") != inria_group("crop001001c.png")
    assert inria_group("person_and_bike_027d.png") == inria_group("person_and_bike_027c.png")


def test_build_training_set_counts_split_and_cache(tmp_path: Path) -> None:
    pos, neg = _write_sets(tmp_path)
    cfg = BuildConfig(num_negatives=20, per_image=2, val_fraction=0.34)
    det = FixedDetector()
    data = build_training_set(pos, neg, det, "sha-x", cfg, tmp_path / "cache", "stub")
    c = data.manifest["counts"]
    # 12 crops -> 24 positives (window + deformed copy); 4 images x 2 views x 2 best proposals = 16 negatives.
    assert (c["positives"], c["negatives"], c["negative_proposals_found"]) == (24, 16, 24)
    assert data.crops.shape == (40, 64, 64, 3) and data.crops.dtype == np.uint8
    assert det.calls == 8  # each image and its mirror
    assert data.manifest["negative_scores"]["min"] == 20.0  # the two best of each view were kept
    # Grouped split: a window, its mirror and their deformed copies are on the same side.
    val_pos = data.is_val[:24].reshape(6, 4)
    assert np.all(val_pos == val_pos[:, :1]) and 0 < val_pos[:, 0].sum() < 6
    # The deformed copy differs from the window but stays close (edges moved by <= 5 px).
    assert not np.array_equal(data.crops[0], data.crops[1])
    assert set(data.manifest["val_negative_images"]) <= {f"n{i}.jpg" for i in range(4)}
    # Second build: cache hit, no detector needed, identical arrays.
    again = build_training_set(pos, neg, None, "sha-x", cfg, tmp_path / "cache")
    assert np.array_equal(again.crops, data.crops) and np.array_equal(again.is_val, data.is_val)
    manifest = json.loads((tmp_path / "cache" / data.manifest["key"] / "manifest.json").read_text())
    assert manifest["seed"] == 0 and manifest["detector_sha256"] == "sha-x"
    # Another detector hash is another cache entry, which needs a detector.
    with pytest.raises(InputError, match="not cached"):
        build_training_set(pos, neg, None, "sha-y", cfg, tmp_path / "cache")


def test_roc_auc_by_hand() -> None:
    assert roc_auc(np.array([0.1, 0.4, 0.35, 0.8]), np.array([0, 0, 1, 1])) == pytest.approx(0.75)
    assert roc_auc(np.array([1.0, 1.0]), np.array([0, 1])) == pytest.approx(0.5)
    assert np.isnan(roc_auc(np.array([1.0, 2.0]), np.array([1, 1])))


def test_tiny_training_run_learns_and_checkpoints(tmp_path: Path) -> None:
    pos, neg = _write_sets(tmp_path, n_pairs=8, n_neg=6)
    data = build_training_set(pos, neg, FixedDetector(), "sha", BuildConfig(num_negatives=40, val_fraction=0.3),
                              tmp_path / "cache")
    net, hist = train_verifier(
        data, NetConfig(num_blocks=2), TrainConfig(epochs=6, batch=8, lr=0.01, freeze=1), tmp_path / "run",
        {"note": "tiny"}, progress=False,
    )
    assert [h["epoch"] for h in hist] == list(range(1, 7))
    assert all(np.isfinite(h["train_loss"]) for h in hist)
    assert hist[-1]["train_loss"] < hist[0]["train_loss"]
    assert max(h["auc"] for h in hist) > 0.9
    assert (tmp_path / "run" / "epoch_06.pt").is_file()
    assert len((tmp_path / "run" / "history.jsonl").read_text().splitlines()) == 6
    back, meta = load_checkpoint(tmp_path / "run" / "epoch_06.pt")
    assert meta["note"] == "tiny" and len(meta["history"]) == 6
    x_va, y_va = data.split(val=True)
    v = Verifier(net, {}, mode="paper")
    img = np.zeros((200, 200, 3), np.uint8)
    assert v.logits(img, np.array([[10.0, 10.0, 40.0, 100.0, 50.0]])).shape == (1,)
    with pytest.raises(InputError, match="freeze"):
        train_verifier(data, NetConfig(num_blocks=2), TrainConfig(epochs=1, freeze=9), progress=False)


def test_bench_command_ends_with_json_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from pdnav_core.verifier.network import VerifierNet, save_checkpoint

    weights = tmp_path / "v.pt"
    save_checkpoint(weights, VerifierNet(NetConfig(num_blocks=2)).eval(), {})
    frame = tmp_path / "f.png"
    cv2.imwrite(str(frame), np.full((120, 160, 3), 90, np.uint8))
    assert main(["bench", "verifier", "--verifier-model", str(weights), "--frame", str(frame), "--repeats", "2",
                 "--results", str(tmp_path)]) == 0
    last = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(last["ms_per_frame"]) == {"1", "5", "20", "50"} and last["threads"] == 2
    assert all(v > 0 for v in last["ms_per_frame"].values())
    record = json.loads((tmp_path / "verifier.json").read_text())
    assert record["figures"] == last and f"--verifier-model {weights}" in record["command"]
