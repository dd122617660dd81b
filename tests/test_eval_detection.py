"""Tests of the Caltech-protocol detection evaluator (pdnav_core.eval)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from pdnav.cli.main import main
from pdnav_core.errors import InputError
from pdnav_core.eval import Frame, SETTINGS, evaluate, load_ground_truth, match_frame, read_mot_detections


def _hand_case() -> list[Frame]:
    f1 = Frame(
        gt=[[0, 0, 50, 100], [200, 0, 40, 80]],
        dt=[[0, 0, 50, 100], [2, 0, 50, 100], [212, 0, 40, 100], [300, 0, 20, 60]],
        scores=[0.9, 0.8, 0.7, 0.95],
    )
    f2 = Frame(
        gt=[[0, 0, 60, 120], [300, 0, 50, 110]],
        dt=[[100, 100, 60, 120], [0, 0, 60, 120]],
        scores=[0.6, 0.5],
    )
    return [f1, f2]


def test_hand_computed_case() -> None:
    """Two frames, setting ``near`` (gt h >= 100, detections kept if h >= 80).

    Frame 1: gt A=[0,0,50,100] counts; gt B=[200,0,40,80] (h 80 < 100) is ignore.
      d(0.95) h=60 < 80: dropped.  d(0.9)=A exactly: TP.  d(0.8) IoU(A)=0.92 but A taken, no other: FP.
      d(0.7)=[212,0,40,100]: IoU with B = 2240/4960 = 0.45 < 0.5, but with an ignore box the overlap is
      inter/area(dt) = 28*80/4000 = 0.56 >= 0.5, so it falls on B: ignored (neither TP nor FP).
    Frame 2: gt C=[0,0,60,120], D=[300,0,50,110], both count. d(0.6) misses everything: FP. d(0.5)=C: TP.
    n_gt = 3 (A, C, D), 2 frames. Kept detections by score: 0.9 TP, 0.8 FP, 0.6 FP, 0.5 TP.
      cumulative FP 0,1,2,2 -> FPPI 0, 0.5, 1, 1;  recall 1/3, 1/3, 1/3, 2/3.
    Reference FPPI 10^(-2:.25:0): the 7 points below 0.5 read FPPI 0 (recall 1/3); 0.562 reads FPPI 0.5
    (recall 1/3); 1.0 reads the last entry with FPPI <= 1 (recall 2/3). Miss rates: 2/3 x 8, 1/3 x 1.
    LAMR = exp((8 ln(2/3) + ln(1/3)) / 9) = 0.617250...;  recall@0.1 = 1/3, recall@1 = 2/3.
    """
    c = evaluate(_hand_case(), "near")
    expected = math.exp((8 * math.log(2 / 3) + math.log(1 / 3)) / 9)
    assert c.lamr == pytest.approx(expected, rel=1e-12)
    assert c.lamr == pytest.approx(0.617250, abs=1e-6)
    assert c.recall_at[0.1] == pytest.approx(1 / 3)
    assert c.recall_at[1.0] == pytest.approx(2 / 3)
    assert c.n_gt == 3
    np.testing.assert_allclose(c.fppi, [0, 0.5, 1, 1])
    np.testing.assert_allclose(c.miss_rate, [2 / 3, 2 / 3, 2 / 3, 1 / 3])


def test_reasonable_counts_smaller_gt() -> None:
    """In ``reasonable`` (h >= 50), B (h 80) counts: d(0.7) has IoU 0.45 with it -> FP now; d(0.95) h=60
    is kept (>= 40) and hits nothing -> FP. n_gt = 4 (recall steps 1/4, 2/4); order 0.95 FP, 0.9 TP, 0.8 FP, 0.7 FP, 0.6 FP, 0.5 TP."""
    c = evaluate(_hand_case(), "reasonable")
    assert c.n_gt == 4
    np.testing.assert_allclose(c.fppi, [0.5, 0.5, 1.0, 1.5, 2.0, 2.0])
    np.testing.assert_allclose(1 - c.miss_rate, [0, 0.25, 0.25, 0.25, 0.25, 0.5])
    # the 7 reference FPPIs < 0.5 read the start (recall 0, miss 1); 0.562 and 1.0 read recall 0.25
    expected = math.exp((7 * math.log(1.0) + 2 * math.log(0.75)) / 9)
    assert c.lamr == pytest.approx(expected)


def test_real_gt_preferred_over_ignore_and_ignore_absorbs_many() -> None:
    """A detection on a real and an ignore box of the same place matches the real one (TP); the next
    identical detection cannot take it again and is absorbed by the ignore box, and so is a third."""
    f = Frame(gt=[[0, 0, 50, 100], [0, 0, 50, 100]], gt_ignore=[True, False],
              dt=[[0, 0, 50, 100]] * 3, scores=[3, 2, 1])
    r = match_frame(f, SETTINGS["near"])
    assert r.n_gt == 1
    np.testing.assert_array_equal(r.tp, [1.0])
    np.testing.assert_array_equal(r.scores, [3.0])


def test_no_detections_gives_full_miss() -> None:
    c = evaluate([Frame(gt=[[0, 0, 50, 100]], dt=np.zeros((0, 4)), scores=[])], "near")
    assert c.lamr == pytest.approx(1.0)
    assert c.recall_at[1.0] == 0.0


def test_bad_input_errors() -> None:
    with pytest.raises(InputError, match="NaN"):
        Frame(gt=[[0, 0, np.nan, 1]], dt=np.zeros((0, 4)), scores=[])
    with pytest.raises(InputError, match="scores"):
        Frame(gt=np.zeros((0, 4)), dt=[[0, 0, 1, 1]], scores=[])
    with pytest.raises(InputError, match="no ground truth counts"):
        evaluate([Frame(gt=[[0, 0, 10, 20]], dt=np.zeros((0, 4)), scores=[])], "near")
    with pytest.raises(InputError, match="unknown setting"):
        evaluate(_hand_case(), "far")


def test_mot_files_and_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """MOT gt with a conf==0 row (ignore) and a 3-frame seqinfo; the CLI prints a table and one JSON line."""
    seq = tmp_path / "SEQ"
    (seq / "gt").mkdir(parents=True)
    (seq / "seqinfo.ini").write_text("[Sequence]\nname=SEQ\nseqLength=3\n")
    (seq / "gt" / "gt.txt").write_text(
        "1,1,10,10,50,120,1,-1,-1,-1\n1,2,100,10,50,120,0,-1,-1,-1\n2,1,12,10,50,120,1,-1,-1,-1\n"
    )
    det = tmp_path / "det.txt"
    det.write_text("1,-1,10,10,50,120,5,-1,-1,-1\n1,-1,100,10,50,120,4,-1,-1,-1\n3,-1,0,0,50,120,1,-1,-1,-1\n")
    gt = load_ground_truth(seq)
    assert gt.frame_ids == [1, 2, 3]
    assert gt.boxes[1][1].tolist() == [False, True]
    assert sorted(read_mot_detections(det)) == [1, 3]
    png = tmp_path / "roc.png"
    assert main(["eval", "detect", "--gt", str(seq), "--det", str(det), "--setting", "near",
                 "--plot", str(png)]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    res = json.loads(out[-1])["results"][0]
    # 2 counted gt; 5 -> TP, 4 -> ignored (conf 0), 1 -> FP at FPPI 1/3: recall 0.5 everywhere from 0.01 on
    assert res["recall_fppi_1"] == pytest.approx(0.5)
    assert res["lamr"] == pytest.approx(0.5)
    assert png.stat().st_size > 1000


def test_malformed_det_file(tmp_path: Path) -> None:
    det = tmp_path / "det.txt"
    det.write_text("1,-1,10,10,50\n")
    with pytest.raises(InputError, match="at least 7"):
        read_mot_detections(det)


def test_inria_folder_with_gt_as_detections(shared: Path) -> None:
    """The INRIA test_full gt itself, written as detections, is found perfectly (LAMR at the 1e-10 floor)."""
    folder = shared / "datasets" / "inria" / "test_full"
    gt = load_ground_truth(folder)
    assert gt.frame_ids == [1, 2, 3, 4, 5]
    assert sum(b.shape[0] for b, _ in gt.boxes.values()) == 7  # 1+1+1+2+2 (MANIFEST's "8" is a miscount)
    frames = [Frame(gt=gt.boxes[f][0], dt=gt.boxes[f][0], scores=np.ones(gt.boxes[f][0].shape[0]))
              for f in gt.frame_ids]
    c = evaluate(frames, "reasonable")
    assert c.lamr == pytest.approx(1e-10)
    assert c.recall_at[0.1] == 1.0


def test_perfect_rerank_puts_every_hit_first_and_skips_ignored_people() -> None:
    from pdnav_core.eval import perfect_rerank

    person = np.array([[10.0, 10.0, 50.0, 120.0]])
    child = np.array([[200.0, 10.0, 30.0, 60.0]])  # under 100 px: ignore in the near setting
    frames = [
        # frame 1: a high-scoring false positive, the person found at a low score
        Frame(gt=person, dt=np.array([[300.0, 10.0, 50.0, 120.0], [12.0, 12.0, 50.0, 120.0]]), scores=[90.0, 5.0]),
        # frame 2: the person missed entirely, a box on the child (not counted), a high-scoring miss elsewhere
        Frame(gt=np.vstack([person, child]), dt=np.array([[200.0, 10.0, 30.0, 60.0], [400.0, 10.0, 50.0, 120.0]]),
              scores=[3.0, 80.0]),
    ]
    before = evaluate(frames, "near")
    out = perfect_rerank(frames, "near")
    assert out[0].scores[1] > max(out[0].scores[0], *out[1].scores)  # the only counted hit outranks everything
    assert out[1].scores.tolist() == [3.0, 80.0] and out[0].scores[0] == 90.0
    after = evaluate(out, "near")
    assert after.lamr < before.lamr and after.recall_at[0.1] == 0.5
