"""The int8 ONNX export of the verifier: agreement with torch, weights digest, backend choice, bad files."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest
import torch

from pdnav_core.errors import ConfigError, DataNotFoundError, ModelFormatError
from pdnav_core.verifier import load_verifier
from pdnav_core.verifier.network import NetConfig, VerifierNet, save_checkpoint
from pdnav_core.verifier.runtime import OnnxRunner, export_int8, int8_is_fast, int8_path, weights_digest


def _crops(n: int, seed: int) -> np.ndarray:
    """Smooth random crops (natural-image-like statistics, so activation ranges are meaningful)."""
    import cv2

    rng = np.random.default_rng(seed)
    raw = rng.integers(0, 256, (n, 64, 64, 3), dtype=np.uint8)
    return np.stack([cv2.GaussianBlur(c, (0, 0), 3.0) for c in raw])


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, VerifierNet]:
    torch.manual_seed(0)
    net = VerifierNet(NetConfig(num_blocks=3)).eval()
    net.load_pretrained()  # ImageNet features: a randomly initialised net answers almost the same for every crop
    path = tmp_path_factory.mktemp("v") / "v.pt"
    save_checkpoint(path, net, {})
    export_int8(net, _crops(200, 0), int8_path(path))
    return path, net


#: Least correlation of int8 and float logits here, per weight bit width. This 3-block net with a random head
#: answers in a narrow range, so it is harder than a trained one: the shipped weights' logits on their validation
#: crops correlate 0.998 (8-bit) and 0.995 (7-bit) with torch's.
MIN_CORRELATION = {8: 0.98, 7: 0.93}


@pytest.mark.parametrize("bits", [7, 8])
def test_int8_logits_track_the_float_network(exported: tuple[Path, VerifierNet], tmp_path: Path, bits: int) -> None:
    path, net = exported
    if bits != 7:  # the fixture's export has the default 7-bit weights
        path = tmp_path / "v.pt"
        save_checkpoint(path, net, {})
        export_int8(net, _crops(200, 0), int8_path(path), weight_bits=bits)
    runner = OnnxRunner(int8_path(path))
    assert runner.digest == weights_digest(net) and runner.weight_bits == bits
    x = _crops(64, 1).transpose(0, 3, 1, 2).astype(np.float32)
    with torch.inference_mode():
        ref = net(torch.from_numpy(x)).numpy()
    out = runner(x)
    assert out.shape == (64,)
    assert np.corrcoef(out, ref)[0, 1] > MIN_CORRELATION[bits]
    assert runner(x[:1]).shape == (1,)  # any batch size


def test_auto_backend_uses_a_matching_export_and_skips_a_stale_one(
    exported: tuple[Path, VerifierNet], tmp_path: Path, caplog: pytest.LogCaptureFixture,
    monkeypatch: pytest.MonkeyPatch
) -> None:
    path, net = exported
    monkeypatch.setattr("pdnav_core.verifier.verifier.int8_is_fast", lambda: True)  # a VNNI CPU
    v = load_verifier(path, mode="paper")
    assert v.backend == "int8"
    rng = np.random.default_rng(0)
    img = np.concatenate([np.concatenate(list(_crops(5, 2)), axis=1)] * 4, axis=0)  # 256 x 320
    boxes = np.c_[rng.uniform(0, 250, 8), rng.uniform(0, 150, 8), np.full(8, 30.0), np.full(8, 70.0), np.full(8, 50.0)]
    torch_v = load_verifier(path, mode="paper", backend="torch")
    assert torch_v.backend == "torch"
    assert np.corrcoef(v.logits(img, boxes), torch_v.logits(img, boxes))[0, 1] > 0.95

    # Other weights next to the same export: auto falls back to torch with a warning; int8 refuses.
    stale = tmp_path / "v.pt"
    other = VerifierNet(NetConfig(num_blocks=3))
    other.load_state_dict(net.state_dict())
    with torch.no_grad():
        other.head[-1].bias += 1.0
    save_checkpoint(stale, other, {})
    int8_path(stale).write_bytes(int8_path(path).read_bytes())
    with caplog.at_level(logging.WARNING):
        assert load_verifier(stale, mode="paper").backend == "torch"
    assert "weights digest differs" in caplog.text
    with pytest.raises(ModelFormatError, match="weights digest differs"):
        load_verifier(stale, mode="paper", backend="int8")


def test_missing_corrupt_and_bad_backend(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "w.pt"
    save_checkpoint(path, VerifierNet(NetConfig(num_blocks=2)), {})
    assert load_verifier(path, mode="paper").backend == "torch"  # no export: torch
    with pytest.raises(DataNotFoundError, match="pdnav export verifier"):
        load_verifier(path, mode="paper", backend="int8")
    int8_path(path).write_bytes(b"not an onnx file")
    with pytest.raises(ModelFormatError, match="cannot load int8 verifier model"):
        load_verifier(path, mode="paper", backend="int8")
    monkeypatch.setattr("pdnav_core.verifier.verifier.int8_is_fast", lambda: True)  # auto reads it on a VNNI CPU
    with pytest.raises(ModelFormatError, match="cannot load int8 verifier model"):
        load_verifier(path, mode="paper")
    with pytest.raises(ConfigError, match="backend"):
        load_verifier(path, mode="paper", backend="gpu")
    with pytest.raises(ModelFormatError, match="calibration crops"):
        export_int8(VerifierNet(NetConfig(num_blocks=2)), np.zeros((3, 32, 32, 3), np.uint8), tmp_path / "x.onnx")


def test_auto_backend_takes_torch_where_8_bit_weights_are_not_fast(exported: tuple[Path, VerifierNet],
                                                                    tmp_path: Path,
                                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    path, net = exported
    monkeypatch.setattr("pdnav_core.verifier.verifier.int8_is_fast", lambda: False)  # x86 without VNNI
    assert load_verifier(path, mode="paper").backend == "int8"  # 7-bit weights: exact fast kernels everywhere
    eight = tmp_path / "v8.pt"
    save_checkpoint(eight, net, {})
    export_int8(net, _crops(200, 0), int8_path(eight), weight_bits=8)
    assert load_verifier(eight, mode="paper").backend == "torch"
    assert load_verifier(eight, mode="paper", backend="int8").backend == "int8"  # asked for: still given
    with pytest.raises(ModelFormatError, match="weight_bits"):
        export_int8(net, _crops(10, 0), tmp_path / "x.onnx", weight_bits=6)


@pytest.mark.parametrize(("flags", "fast"), [("fpu sse2 avx2 fma", False), ("avx2 avx512f avx512_vnni", True),
                                             ("avx2 avx_vnni", True)])
def test_int8_is_fast_reads_the_vnni_flags(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, flags: str,
                                           fast: bool) -> None:
    monkeypatch.setattr("platform.machine", lambda: "x86_64")
    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text(f"processor\t: 0\nflags\t\t: {flags}\n\nprocessor\t: 1\nflags\t\t: {flags}\n")
    assert int8_is_fast(cpuinfo) is fast
    assert int8_is_fast(tmp_path / "missing") is False
    monkeypatch.setattr("platform.machine", lambda: "aarch64")
    assert int8_is_fast(cpuinfo) is True
