"""Aspect-ratio standardisation of the detection evaluation (Caltech dbEval ``aspectRatio``, ``--ar``): the
Caltech models' boxes are 0.41 x their height, TUD's ground truth narrower, so IoU alone misses good boxes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pdnav_core.errors import InputError
from pdnav_core.eval.detection import Frame, evaluate, standardize_aspect


def _frame() -> Frame:
    # a counted person 30 x 100 and an ignore box (conf 0); one detection 60 x 100 on the person, centred
    gt = np.array([[100.0, 50.0, 30.0, 100.0], [300.0, 50.0, 20.0, 110.0]])
    dt = np.array([[85.0, 50.0, 60.0, 100.0]])
    return Frame(gt=gt, dt=dt, scores=np.array([5.0]), gt_ignore=np.array([False, True]))


def test_standardize_aspect_keeps_centres_heights_and_ignore_boxes():
    out = standardize_aspect([_frame()], "near", 0.41)[0]
    np.testing.assert_allclose(out.gt[0], [115 - 20.5, 50, 41, 100])
    np.testing.assert_allclose(out.dt[0], [115 - 20.5, 50, 41, 100])
    np.testing.assert_array_equal(out.gt[1], _frame().gt[1])  # ignore box unchanged
    assert out.scores[0] == 5.0 and out.gt_ignore.tolist() == [False, True]
    # a person below the setting's height range is ignore there and keeps its shape
    f = Frame(gt=np.array([[0.0, 0.0, 20.0, 60.0]]), dt=np.zeros((0, 4)), scores=np.zeros(0))
    np.testing.assert_array_equal(standardize_aspect([f], "near", 0.41)[0].gt, f.gt)
    np.testing.assert_allclose(standardize_aspect([f], "reasonable", 0.41)[0].gt[0, 2], 0.41 * 60)
    with pytest.raises(InputError):
        standardize_aspect([f], "near", 0.0)


def test_aspect_ratio_turns_a_too_wide_box_into_a_hit():
    wide = Frame(gt=_frame().gt, dt=np.array([[80.0, 50.0, 70.0, 100.0]]), scores=np.array([5.0]),
                 gt_ignore=np.array([False, True]))
    plain = evaluate([wide], "near")
    assert plain.n_gt == 1 and plain.recall_at[1.0] == 0.0  # IoU 30/70 < 0.5: a miss and a false positive
    assert evaluate(standardize_aspect([wide], "near", 0.41), "near").recall_at[1.0] == 1.0


def test_eval_detect_cli_ar_option(tmp_path, capsys):
    from pdnav.cli.main import main

    gt = tmp_path / "gt.txt"
    gt.write_text("1,1,100,50,30,100,1,1,1\n1,2,300,50,20,110,0,1,1\n")
    det = tmp_path / "det.txt"
    det.write_text("1,-1,80,50,70,100,5,-1,-1,-1\n")
    results = {}
    for extra in ([], ["--ar", "0.41"]):
        assert main(["eval", "detect", "--gt", str(gt), "--det", str(det), "--setting", "near", *extra]) == 0
        summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        results[summary["ar"]] = summary["results"][0]["recall_fppi_1"]
    assert results == {None: 0.0, 0.41: 1.0}
