"""``pdnav detect`` and ``pdnav bench acf``."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from conftest import require_path
from pdnav_core.acf import load_detector
from pdnav_core.acf import detector as detector_mod
from acf_reference import REFERENCE_PARTS, TOOLBOX_MODEL_PARTS
from pdnav.cli.main import main
from pdnav_core.io.frames import read_image
from pdnav_core.io.mot import read_mot


@pytest.fixture(scope="module")
def mat_path(shared):
    return str(require_path(shared.joinpath(*TOOLBOX_MODEL_PARTS)))


@pytest.fixture()
def folder(shared, tmp_path):
    images = require_path(shared.joinpath(*REFERENCE_PARTS, "images"))
    out = tmp_path / "frames"
    out.mkdir()
    for name in ("inria_train_crop001078a.png", "inria_train_crop001001a.png", "inria_train_person_269a.png"):
        shutil.copy(images / name, out / name)
    return out


def test_detect_writes_mot_det_lines(folder, mat_path, tmp_path, capsys):
    out = tmp_path / "det.txt"
    assert main(["detect", str(folder), "--out", str(out), "--acf-model", mat_path, "--no-verifier"]) == 0
    rows = read_mot(out)
    det = load_detector(mat_path)
    files = sorted(folder.iterdir())
    want = [(i + 1, box) for i, f in enumerate(files) for box in det.detect(read_image(f))]
    assert rows.shape[0] == len(want) > 0 and "wrote" in capsys.readouterr().out
    for row, (frame, box) in zip(rows, want):
        assert row[0] == frame and row[1] == -1 and row[7:].tolist() == [-1, -1, -1]
        assert np.allclose(row[2:6], box[:4], atol=5e-4) and abs(row[6] - box[4]) <= 5e-5


def test_detect_reports_missing_verifier_weights(folder, tmp_path, capsys):
    missing = tmp_path / "missing.pt"
    assert main(["detect", str(folder), "--out", str(tmp_path / "d.txt"), "--verifier-model", str(missing)]) == 2
    assert "verifier weights not found" in capsys.readouterr().err
    assert not (tmp_path / "d.txt").exists()


def test_detect_reports_missing_default_model(folder, tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(detector_mod.SHIPPED, "large", tmp_path / "acf_default.npz")
    assert main(["detect", str(folder), "--out", str(tmp_path / "d.txt"), "--no-verifier"]) == 2
    assert "pdnav train acf" in capsys.readouterr().err


def test_bench_ends_with_json_line(folder, mat_path, capsys):
    assert main(["bench", "acf", str(folder), "--acf-model", mat_path]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    result = json.loads(last)
    assert result["frames"] == 1 and result["ms_per_frame"] > 0  # 3 frames, 2 of them warm-up
    assert result["fps"] == pytest.approx(1000 / result["ms_per_frame"], rel=1e-3)


def test_bench_compares_detectors_in_one_call(folder, capsys):
    """--compare (and --compare-threads) time more detectors on the same frames; each gets its ratio to
    --acf-model."""
    assert main(["bench", "acf", str(folder), "--acf-model", "large", "--compare", "default",
                 "--compare", "upsampled", "--compare-threads", "2"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    result = json.loads(out[-1])
    assert result["model"] == "large"
    assert [c["model"] for c in result["compare"]] == ["default", "upsampled", "large on 2 threads"]
    boxes = [line.split("; ")[-2] for line in out if line.startswith("  large")]
    assert len(boxes) == 2 and boxes[0] == boxes[1]  # the same boxes on 2 threads
    for c in result["compare"]:
        assert c["ratio"] == pytest.approx(c["ms_per_frame"] / result["ms_per_frame"], rel=1e-2)


@pytest.mark.parametrize("name", ["AcfCaltech+", "LdcfCaltech"])
def test_detect_and_bench_with_the_caltech_models(folder, shared, tmp_path, capsys, name):
    """The Caltech toolbox models (refused before they were ported) run in `pdnav detect` and `pdnav bench acf`."""
    from acf_reference import toolbox_model_parts

    model = str(require_path(shared.joinpath(*toolbox_model_parts(name))))
    out = tmp_path / "det.txt"
    assert main(["detect", str(folder), "--out", str(out), "--acf-model", model, "--no-verifier"]) == 0
    det = load_detector(model)
    want = sum(det.detect(read_image(f)).shape[0] for f in sorted(folder.iterdir()))
    assert read_mot(out).shape[0] == want > 0
    capsys.readouterr()
    assert main(["bench", "acf", str(folder), "--acf-model", model]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["model"] == model and result["frames"] == 1 and result["ms_per_frame"] > 0
