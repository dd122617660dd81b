"""End-to-end test of ACF training on a tiny configuration (few positives, few small negatives, few trees)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from pdnav_core.acf.train import TrainConfig, TrainLog, train_acf, window_features
from pdnav_core.acf import windows as W


@pytest.fixture(scope="module")
def tiny_data(shared: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """40 INRIA crops (20 windows + mirrors) and 6 negatives shrunk to 240 px on the long side."""
    root = tmp_path_factory.mktemp("tiny")
    pos, neg = root / "pos", root / "neg"
    pos.mkdir()
    neg.mkdir()
    src = sorted((shared / "datasets" / "inria" / "train_pos_96x160").glob("*.png"))[:40]
    for f in src:
        (pos / f.name).write_bytes(f.read_bytes())
    negs = sorted((shared / "datasets" / "negatives" / "urban100").glob("*.jpg"))[:6]
    for f in negs:
        img = cv2.imread(str(f))
        s = 240 / max(img.shape[:2])
        cv2.imwrite(str(neg / (f.stem + ".png")), cv2.resize(img, None, fx=s, fy=s, interpolation=cv2.INTER_AREA))
    return pos, neg


def _tiny_cfg(pos: Path, neg: Path, seed: int) -> TrainConfig:
    return TrainConfig(pos_dir=str(pos), neg_dir=str(neg), seed=seed, n_weak=(4, 8), n_neg=60,
                       n_acc_neg=100, n_per_neg=10)


def test_window_features_layout(tiny_data: tuple[Path, Path]) -> None:
    """Windows are 192x128; features are 32x16x10 cells flattened column-major (f = chan*512 + col*32 + row)."""
    pos, _ = tiny_data
    wins = W.inria_positive_windows(pos, limit=2)
    assert wins.shape == (2, 192, 128, 3)
    x = window_features(wins)
    assert x.shape == (2, 5120) and x.dtype == np.float32
    assert np.all(np.isfinite(x))
    # L channel (0..511) lies in [0, 0.371]; gradient channels (1536..) are non-negative
    assert 0 <= x[:, :512].min() and x[:, :512].max() <= 0.371
    assert x[:, 1536:].min() >= 0


def test_tiny_training_runs_and_is_deterministic(tiny_data: tuple[Path, Path]) -> None:
    pos, neg = tiny_data
    log = TrainLog()
    a = train_acf(_tiny_cfg(pos, neg, 0), log)
    b = train_acf(_tiny_cfg(pos, neg, 0))
    c = train_acf(_tiny_cfg(pos, neg, 1))
    text = log.text()
    assert "stage 1:" in text and "hard" in text and "total training time" in text
    ca, cb, cc = a, b, c
    assert ca.fids.shape == (7, 8)
    for k in ("fids", "thrs", "hs"):
        np.testing.assert_array_equal(getattr(ca, k), getattr(cb, k))
    assert not (np.array_equal(ca.fids, cc.fids) and np.array_equal(ca.thrs, cc.thrs))


def test_cli_writes_loadable_model_and_log(tiny_data: tuple[Path, Path], tmp_path: Path) -> None:
    """`pdnav train acf` writes a native model the engine loads and detects with, plus the text log."""
    from pdnav_core.acf.detector import AcfDetector
    from pdnav_core.acf.model import load_model
    from pdnav.cli.main import main

    pos, neg = tiny_data
    out = tmp_path / "m.npz"
    rc = main(["train", "acf", "--out", str(out), "--pos-dir", str(pos), "--neg-dir", str(neg), "--n-weak", "3,5",
               "--n-neg", "40", "--n-acc-neg", "60", "--n-per-neg", "5", "--n-oct-up", "1"])
    assert rc == 0
    model = load_model(out)
    assert model.n_trees == 5 and model.opts.pyramid.n_oct_up == 1
    assert model.info["trained_by"] == "pdnav train acf" and model.info["n_pos"] == 40
    log = (tmp_path / "m_train.log").read_text()
    assert "stage 1:" in log and "saved" in log
    img = cv2.imread(str(sorted(neg.iterdir())[0]))[:, :, ::-1].copy()
    assert AcfDetector(model).detect(img).shape[1] == 5


def test_bad_config_is_rejected(tmp_path: Path) -> None:
    from pdnav_core.errors import ConfigError, DataNotFoundError

    with pytest.raises(ConfigError):
        TrainConfig(n_weak=())
    with pytest.raises(ConfigError):
        TrainConfig(neg_scales=(0.0,))
    with pytest.raises(DataNotFoundError):
        train_acf(TrainConfig(pos_dir=str(tmp_path / "missing"), neg_dir=str(tmp_path)))


@pytest.mark.parametrize("model_name", ["AcfCaltech+", "LdcfCaltech"])
def test_training_features_are_what_the_detector_scans(shared: Path, model_name: str) -> None:
    """With the Caltech models' options (shrink 2, softBin 1, no colour smoothing; LDCF filters and halving),
    a window's training features are the cells the cascade reads at that window in the scale-1 level (the
    window's border effects stay outside its centre crop): bit for bit for the colour channels; the gradient
    ones differ in the last bits only, because convTri's running sums (the magnitude normalisation) start at
    the window's border instead of the image's."""
    from conftest import require_path
    from pdnav_core.acf.detector import AcfDetector
    from pdnav_core.acf.model import load_toolbox_model
    from acf_reference import REFERENCE_PARTS, reference_cases, toolbox_model_parts

    model = load_toolbox_model(require_path(shared.joinpath(*toolbox_model_parts(model_name))))
    case = next(c for c in reference_cases(shared.joinpath(*REFERENCE_PARTS)) if c.name.startswith("tud_000015"))
    img = case.image()
    y0, x0 = 120, 202  # LDCF halves pairs of 2-px cells: the window must start where the padded level's pairs do
    win = np.ascontiguousarray(img[y0:y0 + 192, x0:x0 + 128])
    x = window_features(win[None], model.opts, model.filters)[0]
    det = AcfDetector(model)
    scanned = det.scanned(det.pyramid(img).data[0])
    o, cs = model.opts, model.opts.cascade_shrink
    rows, cols = o.window_cells
    r0 = (y0 + (192 - o.model_ds_pad[0]) // 2 + o.pyramid.pad[0]) // cs
    c0 = (x0 + (128 - o.model_ds_pad[1]) // 2 + o.pyramid.pad[1]) // cs
    cells = scanned[:, r0:r0 + rows, c0:c0 + cols]
    ref = np.ascontiguousarray(cells.transpose(0, 2, 1)).reshape(-1)
    assert x.size == model.n_features == 5120
    colour = (np.arange(x.size) // (rows * cols)) % o.pyramid.chns.n_channels < 3
    np.testing.assert_array_equal(x[colour], ref[colour])
    np.testing.assert_allclose(x, ref, rtol=1e-4, atol=1e-4)


def test_decorrelation_filters_are_the_local_covariance_eigenvectors() -> None:
    """Smooth noise, correlated more along rows than along columns: the filters are orthonormal, equal (up to
    sign) the flipped eigenvectors of the covariance of explicit (circular) 5x5 patches (which would not hold
    if rows and columns were swapped), and the first one is a one-signed local average."""
    from scipy.ndimage import uniform_filter1d

    from pdnav_core.acf.ldcf import decorrelation_filters

    rng = np.random.default_rng(0)
    x = uniform_filter1d(rng.random((30, 2, 32, 16)), 7, axis=2, mode="wrap")
    x = uniform_filter1d(x, 3, axis=3, mode="wrap").astype(np.float32)
    f = decorrelation_filters(x, 5, 4)
    assert f.shape == (5, 5, 2, 4) and f.dtype == np.float32
    flat = f[:, :, 0].reshape(25, 4, order="F")
    np.testing.assert_allclose(flat.T @ flat, np.eye(4), atol=1e-5)
    xc = x[:, 0].astype(np.float64) - x[:, 0].mean()
    patches = np.stack([np.roll(xc, (-u, -v), axis=(1, 2)) for v in range(5) for u in range(5)], -1)
    cov = np.einsum("nhwp,nhwq->pq", patches, patches)
    vals, vecs = np.linalg.eigh(cov)
    top = vecs[:, np.argsort(-vals)[:4]].reshape(5, 5, 4, order="F")[::-1, ::-1]
    np.testing.assert_allclose(np.abs(f[:, :, 0]), np.abs(top), atol=1e-4)
    transposed = np.abs(np.transpose(top, (1, 0, 2)))
    assert np.abs(np.abs(f[:, :, 0]) - transposed).max() > 0.05
    first = f[:, :, 0, 0]
    assert np.all(first > 0) or np.all(first < 0)


def test_cli_trains_caltech_style_ldcf_model(tiny_data: tuple[Path, Path], tmp_path: Path) -> None:
    """`pdnav train acf` with the Caltech/LDCF options: shrink 2, softBin 1, no colour smoothing, real AdaBoost
    on depth-3 trees and 4 learned 5x5 filters per channel; the saved model loads and detects."""
    from pdnav_core.acf.detector import AcfDetector
    from pdnav_core.acf.model import load_model
    from pdnav.cli.main import main

    pos, neg = tiny_data
    out = tmp_path / "ldcf.npz"
    rc = main(["train", "acf", "--out", str(out), "--pos-dir", str(pos), "--neg-dir", str(neg), "--n-weak", "4,8",
               "--n-neg", "60", "--n-acc-neg", "100", "--n-per-neg", "10", "--shrink", "2", "--soft-bin", "1",
               "--color-smooth", "0", "--max-depth", "3", "--real-boost", "--ldcf", "5,4",
               "--neg-scales", "1", "--no-neg-flip", "--no-part-negatives", "--no-big-negatives"])
    assert rc == 0
    model = load_model(out)
    c = model.opts.pyramid.chns
    assert (c.shrink, c.bin_size, c.soft_bin, c.color_smooth) == (2, 2, 1, 0.0)
    assert model.opts.pyramid.pad == (14, 12) and model.opts.n_filters == 4 and model.n_features == 20480
    assert model.filters.shape == (5, 5, 10, 4) and model.n_trees == 8 and model.tree_depth == 0
    assert model.fids.shape[0] <= 15 and int(model.depth.max()) <= 3
    leaves = model.hs[(model.child == 0) & (model.weights > 0)]
    assert len(np.unique(np.abs(np.round(leaves, 4)))) > 4  # real AdaBoost: log-odds, not +-alpha
    assert "LDCF: 4 filters of 5x5" in (tmp_path / "ldcf_train.log").read_text()
    img = cv2.imread(str(sorted(neg.iterdir())[0]))[:, :, ::-1].copy()
    assert AcfDetector(model).detect(img).shape[1] == 5


def test_caltech_options_are_validated() -> None:
    from pdnav_core.errors import ConfigError

    with pytest.raises(ConfigError, match="ldcf needs shrink 2"):
        TrainConfig(ldcf=(5, 4))
    assert TrainConfig(ldcf=(5, 4), ldcf_halve=False).detector_options().cascade_shrink == 4
    with pytest.raises(ConfigError, match="odd width"):
        TrainConfig(shrink=2, ldcf=(4, 4))
    with pytest.raises(ConfigError, match="shrink must be one of"):
        TrainConfig(shrink=3)


def test_cli_trains_small_window_model(tiny_data: tuple[Path, Path], tmp_path: Path) -> None:
    """`pdnav train acf --model-ds 50,20.5 --model-ds-pad 64,32`: the 50-px model of the default detector, trained on
    the same window regions resampled to 96 x 64; its options are the toolbox's small geometry and it finds boxes
    from 50 px."""
    from pdnav_core.acf.detector import AcfDetector
    from pdnav_core.acf.model import load_model
    from pdnav.cli.main import main

    pos, neg = tiny_data
    out = tmp_path / "small.npz"
    rc = main(["train", "acf", "--out", str(out), "--pos-dir", str(pos), "--neg-dir", str(neg), "--n-weak", "4,8",
               "--n-neg", "60", "--n-acc-neg", "100", "--n-per-neg", "10", "--model-ds", "50,20.5",
               "--model-ds-pad", "64,32"])
    assert rc == 0
    model = load_model(out)
    o = model.opts
    assert o.model_ds == (50.0, 20.5) and o.model_ds_pad == (64, 32) and o.pyramid.min_ds == (50.0, 20.5)
    assert o.pyramid.pad == (8, 8) and model.n_features == 16 * 8 * 10
    img = cv2.imread(str(sorted(neg.iterdir())[0]))[:, :, ::-1].copy()
    boxes = AcfDetector(model).detect(img)
    assert boxes.shape[0] > 0 and boxes[:, 3].min() == pytest.approx(50.0, abs=0.5)


def test_cli_trains_unhalved_ldcf_small_model_that_pairs(tiny_data: tuple[Path, Path], tmp_path: Path) -> None:
    """`--ldcf 3,4 --no-ldcf-halve` on the small geometry at shrink 4: 40 filtered channels scanned at the
    pyramid's shrink (16 x 8 cells), so the model pairs with the shipped 100-px model on its pyramid; the pair's
    fast and reference paths give the same windows, and a halving LDCF small model is refused."""
    from dataclasses import replace

    from pdnav_core.acf.detector import load_model_any
    from pdnav_core.acf.model import load_model
    from pdnav_core.acf.pair import AcfPairDetector, check_pair
    from pdnav_core.errors import ModelFormatError
    from pdnav.cli.main import main

    pos, neg = tiny_data
    out = tmp_path / "small_ldcf.npz"
    rc = main(["train", "acf", "--out", str(out), "--pos-dir", str(pos), "--neg-dir", str(neg), "--n-weak", "4,8",
               "--n-neg", "60", "--n-acc-neg", "100", "--n-per-neg", "10", "--model-ds", "50,20.5",
               "--model-ds-pad", "64,32", "--max-depth", "3", "--ldcf", "3,4", "--no-ldcf-halve"])
    assert rc == 0
    small = load_model(out)
    o = small.opts
    assert (o.n_filters, o.ldcf_halve, o.cascade_shrink, o.window_cells) == (4, False, 4, (16, 8))
    assert small.filters.shape == (3, 3, 10, 4) and small.n_features == 16 * 8 * 40
    assert int(small.fids.max()) >= 16 * 8 * 10  # the trees read filtered channels beyond the first bank
    large = load_model_any("large")
    img = cv2.imread(str(sorted(neg.iterdir())[0]))[:, :, ::-1].copy()
    fast_raw = AcfPairDetector(large, small).detect_raw(img)
    ref_raw = AcfPairDetector(large, small, fast=False).detect_raw(img)
    np.testing.assert_array_equal(fast_raw, ref_raw)
    assert (fast_raw[:, 4] < 100).any()  # the small model's windows are there
    halving = replace(small, opts=replace(o, ldcf_halve=True))
    with pytest.raises(ModelFormatError, match="pyramid's shrink"):
        check_pair(large, halving)


def test_small_window_positives_are_the_large_ones_resampled(tiny_data: tuple[Path, Path]) -> None:
    """The 96 x 64 positives are the 192 x 128 window regions resampled in one imResample: downsampling the
    large window by 2 lands within a few grey levels of them (two bilinear passes against one)."""
    from pdnav_core.acf.channels import im_resample

    pos, _ = tiny_data
    big = W.inria_positive_windows(pos, limit=3)
    small = W.inria_positive_windows(pos, limit=3, out_hw=W.train_window_hw((64, 32)))
    assert small.shape == (3, 96, 64, 3)
    halved = np.stack([im_resample(b, 96, 64) for b in big])
    assert np.abs(halved.astype(int) - small.astype(int)).mean() < 3


def test_window_geometry_must_match_the_inria_proportions() -> None:
    from pdnav_core.errors import ConfigError

    with pytest.raises(ConfigError, match="must sit in model_ds_pad"):
        TrainConfig(model_ds=(50.0, 25.0), model_ds_pad=(64, 32))
    with pytest.raises(ConfigError, match="2:1"):
        TrainConfig(model_ds=(50.0, 41.0), model_ds_pad=(64, 64))
