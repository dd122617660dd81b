"""Small-people mode (one upsampled octave) on a shrunken INRIA test person, and its speed comparison."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from pdnav_core.acf.detector import AcfDetector, load_model_any
from pdnav_core.bench.acf_small_people import compare_speed
from pdnav_core.errors import ConfigError
from pdnav_core.eval.detection import overlaps
from pdnav_core.eval.small_people import with_n_oct_up
from pdnav_core.io.frames import read_image


@pytest.fixture(scope="module")
def small_person(shared: Path) -> tuple[np.ndarray, np.ndarray]:
    """INRIA person_062 (640x480, person 121x275 px) shrunk by 1/3.4: the person is ~81 px tall."""
    folder = shared / "datasets" / "inria" / "test_full"
    img = read_image(folder / "images" / "person_062.png")
    box = np.loadtxt(folder / "annotations" / "person_062.txt").reshape(1, 4)
    f = 1 / 3.4
    small = cv2.resize(img, None, fx=f, fy=f, interpolation=cv2.INTER_AREA)
    return small, np.column_stack([(box[:, :2] - 0.5) * f + 0.5, box[:, 2:] * f])


def test_upsampled_octave_finds_people_under_100px(small_person: tuple[np.ndarray, np.ndarray]) -> None:
    img, gt = small_person
    model = load_model_any("default")
    normal = AcfDetector(with_n_oct_up(model, 0)).detect(img)
    small = AcfDetector(with_n_oct_up(model, 1)).detect(img)
    assert normal.shape[0] == 0 or normal[:, 3].min() >= 100 - 1e-9  # never a box under modelDs height
    assert small.shape[0] > 0 and small[:, 3].min() < 100
    iou = overlaps(small[:, :4], gt, np.zeros(1, bool))[:, 0]
    assert iou.max() >= 0.5


def test_with_n_oct_up_keeps_trees_and_rejects_negative() -> None:
    model = load_model_any("default")
    up = with_n_oct_up(model, 1)
    assert up.opts.pyramid.n_oct_up == 1 and model.opts.pyramid.n_oct_up == 0
    assert up.fids is model.fids
    with pytest.raises(ConfigError):
        with_n_oct_up(model, -1)


def test_compare_speed_reports_both(small_person: tuple[np.ndarray, np.ndarray]) -> None:
    img, _ = small_person
    r = compare_speed(load_model_any("default"), [img] * 3, warmup=1)
    assert r.frames == 2 and r.ms_normal > 0 and r.ms_small > 0


def test_acf_modify_cli_writes_small_people_model(tmp_path: Path) -> None:
    from pdnav_core.acf.model import load_model
    from pdnav.cli.main import main

    out = tmp_path / "small.npz"
    assert main(["train", "acf-modify", "default", "--out", str(out), "--n-oct-up", "1"]) == 0
    m, base = load_model(out), load_model_any("default")
    assert m.opts.pyramid.n_oct_up == 1
    np.testing.assert_array_equal(m.hs, base.hs)
