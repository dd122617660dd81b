"""Verifier inference: batching, zero proposals, the paper and fused decision modes, fusion fitting, traced graph."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from pdnav_core.errors import ConfigError, InputError, ModelFormatError
from pdnav_core.verifier import load_verifier
from pdnav_core.verifier.fusion import FusionRule, fit_fusion
from pdnav_core.verifier.network import NetConfig, VerifierNet, save_checkpoint
from pdnav_core.verifier.verifier import Verifier


class BrightnessNet(nn.Module):
    """Stub CNN: logit +10 on a white crop, -10 on a black one; counts its calls."""

    def __init__(self) -> None:
        super().__init__()
        self.calls = 0
        self.batches: list[int] = []

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        self.calls += 1
        self.batches.append(x.shape[0])
        return x.mean(dim=(1, 2, 3)) / 255.0 * 20.0 - 10.0


def _frame() -> np.ndarray:
    img = np.zeros((480, 640, 3), np.uint8)
    img[:, :320] = 255  # left half "pedestrians", right half background
    return img


RULE = FusionRule(cnn_weight=2.0, a=0.1, b=0.2, c=-3.0, n_pos=10, n_neg=10).to_dict()
BOXES = np.array([
    [100.0, 100.0, 41.0, 100.0, 80.0],  # white, high score -> pedestrian
    [120.0, 250.0, 41.0, 100.0, 10.0],  # white, low score
    [450.0, 100.0, 41.0, 100.0, 90.0],  # black, high score -> false positive
    [500.0, 300.0, 41.0, 100.0, 30.0],  # black, low score
])


def test_zero_proposals_do_not_call_the_network() -> None:
    net = BrightnessNet()
    v = Verifier(net, {"fusion": RULE}, mode="fused", compile=False)
    for empty in (np.zeros((0, 5)), np.empty((0,)), []):
        for mode in ("paper", "fused"):
            out = v.verify(_frame(), empty, mode=mode)
            assert out.shape == (0, 5)
    assert v.logits(_frame(), np.zeros((0, 5))).shape == (0,)
    assert net.calls == 0 and v.calls == 0


def test_paper_mode_thresholds_then_keeps_cnn_pedestrians_with_acf_score() -> None:
    net = BrightnessNet()
    v = Verifier(net, {}, mode="paper", compile=False)
    out = v.verify(_frame(), BOXES)
    assert np.array_equal(out, BOXES[[0]])  # score >= 40 and CNN says pedestrian; ACF score unchanged
    assert net.batches == [2]  # one batch, only the two proposals >= 40
    low = v.verify(_frame(), BOXES, threshold=5.0)
    assert np.array_equal(low, BOXES[[0, 1]])
    # Nothing over the threshold: the network is not called.
    assert v.verify(_frame(), BOXES, threshold=100.0).shape == (0, 5) and net.calls == 2


def test_fused_mode_rescores_every_proposal_in_one_batch() -> None:
    net = BrightnessNet()
    v = Verifier(net, {"fusion": RULE}, mode="fused", compile=False)
    out = v.verify(_frame(), BOXES)
    assert net.batches == [4]
    logits = np.array([10.0, 10.0, -10.0, -10.0])
    expect = BOXES[:, 4] + 2.0 * logits
    order = np.argsort(-expect)
    assert np.allclose(out[:, 4], expect[order], atol=1e-4)
    assert np.array_equal(out[:, :4], BOXES[order, :4])
    # Fused scores 100, 30, 70, 10: the low-ACF pedestrian (10 -> 30) is recovered above the low-ACF false
    # positive (30 -> 10); paper mode drops it (ACF 10 < 40) and can never get it back.
    kept = v.verify(_frame(), BOXES, threshold=25.0)
    assert np.array_equal(kept[:, :4], BOXES[[0, 2, 1], :4])
    assert not np.any(np.all(v.verify(_frame(), BOXES, mode="paper")[:, :4] == BOXES[1, :4], axis=1))


def test_mode_and_input_errors() -> None:
    with pytest.raises(ModelFormatError, match="no fusion rule"):
        Verifier(BrightnessNet(), {}, mode="fused", compile=False)
    with pytest.raises(ConfigError):
        Verifier(BrightnessNet(), {}, mode="vote", compile=False)
    v = Verifier(BrightnessNet(), {}, mode="paper", compile=False)
    with pytest.raises(InputError, match="NaN"):
        v.verify(_frame(), np.array([[1, 1, 10, np.nan, 50.0]]))
    with pytest.raises(InputError, match=r"\(n, 5\)"):
        v.verify(_frame(), np.array([[1, 1, 10, 20]]))
    with pytest.raises(InputError, match="positive width"):
        v.verify(_frame(), np.array([[1, 1, 0, 20, 50.0]]))
    with pytest.raises(InputError, match="HxWx3 uint8"):
        v.verify(np.zeros((480, 640), np.uint8), BOXES)


def test_traced_network_matches_eager_for_any_batch_size() -> None:
    torch.manual_seed(0)
    net = VerifierNet(NetConfig(num_blocks=4)).eval()
    v = Verifier(net, {}, mode="paper", compile=True)
    eager = Verifier(net, {}, mode="paper", compile=False)
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (240, 320, 3), dtype=np.uint8)
    for n in (1, 3, 7):
        boxes = np.c_[rng.uniform(-10, 300, n), rng.uniform(-10, 200, n), np.full(n, 30.0), np.full(n, 70.0),
                      np.full(n, 50.0)]
        assert np.allclose(v.logits(img, boxes), eager.logits(img, boxes), atol=1e-4)


def test_fit_fusion_recovers_known_weights() -> None:
    rng = np.random.default_rng(0)
    n = 4000
    acf = rng.uniform(-1, 120, n)
    logit = rng.normal(0, 4, n)
    p = 1 / (1 + np.exp(-(0.05 * acf + 1.0 * logit - 3.0)))
    y = rng.random(n) < p
    rule = fit_fusion(acf, logit, y)
    assert rule.cnn_weight == pytest.approx(20.0, rel=0.15)
    assert rule.a == pytest.approx(0.05, rel=0.15) and rule.b == pytest.approx(1.0, rel=0.15)
    with pytest.raises(InputError, match="at least 5"):
        fit_fusion(acf[:6], logit[:6], np.array([1, 0, 0, 0, 0, 0]))
    with pytest.raises(InputError, match="ACF score weight"):
        fit_fusion(acf, logit, acf < 40)  # higher ACF score = less likely: no valid rule


def test_even_odds_score_is_where_the_fused_posterior_is_one_half() -> None:
    rule = FusionRule(cnn_weight=2.0, a=0.1, b=0.2, c=-3.0, n_pos=10, n_neg=10)
    threshold = rule.even_odds_score()
    assert threshold == pytest.approx(30.0)
    acf = np.array([threshold - 1.0, threshold, threshold + 1.0])
    posterior = 1 / (1 + np.exp(-(rule.a * acf + rule.c)))  # logit 0: the fused score is the ACF score
    assert rule.score(acf, np.zeros(3))[1] == pytest.approx(threshold) and posterior[1] == pytest.approx(0.5)
    assert posterior[0] < 0.5 < posterior[2]


def test_fit_fusion_drops_a_cnn_that_does_not_help_on_separable_data() -> None:
    # 40 proposals separable by the ACF score, CNN logit pure noise: a maximum-likelihood fit would diverge.
    rng = np.random.default_rng(3)
    acf = np.r_[rng.uniform(50, 90, 20), rng.uniform(-1, 30, 20)]
    y = np.r_[np.ones(20, bool), np.zeros(20, bool)]
    rule = fit_fusion(acf, rng.normal(0, 4, 40), y)
    assert rule.cnn_weight == 0.0 and rule.b == 0.0
    assert rule.loo_logloss is not None and rule.loo_logloss[0] <= rule.loo_logloss[1]
    assert 0 < rule.a < 1.0  # the prior keeps the separable fit finite
    assert FusionRule.from_dict(json.loads(json.dumps(rule.to_dict()))) == rule


def test_veto_rule_only_lowers_scores_the_cnn_rejects() -> None:
    rng = np.random.default_rng(4)
    n = 3000
    acf = rng.uniform(-1, 120, n)
    logit = rng.normal(0, 4, n)
    y = rng.random(n) < 1 / (1 + np.exp(-(0.05 * acf + 1.0 * np.minimum(logit, 0) - 2.0)))
    rule = fit_fusion(acf, logit, y, veto=True)
    assert rule.veto and rule.cnn_weight == pytest.approx(20.0, rel=0.2)
    fused = rule.score(acf, logit)
    assert np.all(fused[logit >= 0] == acf[logit >= 0]) and np.all(fused[logit < 0] < acf[logit < 0])


def test_load_verifier_from_file_and_bad_rule(tmp_path: Path) -> None:
    net = VerifierNet(NetConfig(num_blocks=2)).eval()
    path = tmp_path / "v.pt"
    save_checkpoint(path, net, {"fusion": RULE})
    v = load_verifier(path, mode="fused")
    assert v.mode == "fused" and v.fusion is not None and v.fusion.cnn_weight == 2.0
    assert v.verify(_frame(), BOXES).shape == (4, 5)
    save_checkpoint(path, net, {"fusion": {"cnn_weight": 1.0}})
    with pytest.raises(ModelFormatError, match="bad fusion rule"):
        load_verifier(path, mode="fused")


def test_shipped_default_verifier_on_a_real_frame(shared: Path) -> None:
    from pdnav_core.verifier.dataset import read_rgb

    v = load_verifier("default")
    rgb = read_rgb(shared / "datasets" / "mot15" / "TUD-Stadtmitte" / "img1" / "000001.jpg")
    # Two ground-truth people of frame 1 (gt.txt) and a background box on the building.
    gt = np.loadtxt(shared / "datasets" / "mot15" / "TUD-Stadtmitte" / "gt" / "gt.txt", delimiter=",")
    people = gt[gt[:, 0] == 1][:2, 2:6]
    boxes = np.vstack([np.c_[people, [60.0, 60.0]], [[300.0, 5.0, 30.0, 73.0, 60.0]]])
    p = v.probabilities(rgb, boxes)
    assert p[0] > 0.5 and p[1] > 0.5 and p[2] < 0.5
    assert v.mode in ("paper", "fused") and json.dumps(v.meta["fusion"])


def test_pdnav_detect_uses_the_verifier(shared: Path, tmp_path: Path) -> None:
    import shutil

    from pdnav.cli.main import main

    frames = tmp_path / "frames"
    frames.mkdir()
    shutil.copy(shared / "datasets" / "mot15" / "TUD-Stadtmitte" / "img1" / "000001.jpg", frames / "000001.jpg")
    weights = tmp_path / "v.pt"
    net = VerifierNet(NetConfig(num_blocks=2)).eval()
    with torch.no_grad():  # a CNN that accepts every crop, so paper mode keeps exactly the ACF scores >= 40
        net.head[-1].weight.zero_()
        net.head[-1].bias.fill_(10.0)
    save_checkpoint(weights, net, {"fusion": RULE})
    out = {}
    for name, extra in {"acf": ["--no-verifier"], "paper": ["--verifier-mode", "paper"], "fused": ["--verifier-mode", "fused"],
                        "fused_thr": ["--verifier-mode", "fused", "--threshold", "1e9"]}.items():
        path = tmp_path / f"{name}.txt"
        assert main(["detect", str(frames), "--out", str(path), "--verifier-model", str(weights), *extra]) == 0
        out[name] = np.loadtxt(path, delimiter=",", ndmin=2).reshape(-1, 10)
    acf = out["acf"]
    assert len(acf) > 0
    assert len(out["fused"]) == len(acf)  # rescored, none dropped without a threshold
    assert len(out["fused_thr"]) == 0
    assert 0 < len(out["paper"]) == int((acf[:, 6] >= 40).sum())
    assert np.all(out["paper"][:, 6] >= 40)


def test_eval_verifier_on_a_sequence_reports_both_aucs(shared: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from pdnav.cli.main import main

    seq = shared / "datasets" / "mot15" / "ETH-Bahnhof-first11"
    assert main(["eval", "verifier", "--sequence", str(seq)]) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res["proposals"] > res["pedestrians"] > 10
    assert 0.5 < res["auc_acf_score"] <= 1.0 and 0.0 <= res["auc_cnn_logit"] <= 1.0


def test_paper_mode_uses_the_threshold_stored_with_the_weights() -> None:
    net = BrightnessNet()
    v = Verifier(net, {"paper_threshold": {"value": 5.0}}, mode="paper", compile=False)
    assert v.paper_threshold == 5.0
    assert np.array_equal(v.verify(_frame(), BOXES), BOXES[[0, 1]])  # as threshold=5 above
    assert np.array_equal(v.verify(_frame(), BOXES, threshold=40.0), BOXES[[0]])  # an explicit one wins
    assert Verifier(net, {}, mode="paper", compile=False).paper_threshold == 40.0  # the paper's, without one
