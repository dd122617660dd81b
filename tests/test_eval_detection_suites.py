"""Evaluation sets built from ../shared (pdnav_core.eval.suites): the half-size TUD sequences, ETH-Bahnhof and
Penn-Fudan."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from pdnav_core.eval.suites import SUITES, build_suite, evaluate_sequence, scale_boxes, write_scaled_sequence
from pdnav_core.eval.sources import load_ground_truth
from pdnav_core.io.frames import read_image


def test_scale_boxes_keeps_the_pixel_grid() -> None:
    """Pixel k covers [k - 0.5, k + 0.5]: a box over pixels 1..4 covers pixels 1..2 at half size."""
    np.testing.assert_allclose(scale_boxes(np.array([[1.0, 3.0, 4.0, 8.0]]), 0.5), [[0.75, 1.75, 2.0, 4.0]])
    np.testing.assert_allclose(scale_boxes(np.array([[10.0, 20.0, 30.0, 40.0]]), 1.0), [[10, 20, 30, 40]])


def _tiny_sequence(root: Path) -> Path:
    """A 2-frame 64x48 MOT sequence: a bright 8x16 block at (17, 9) (1-based) with its gt box."""
    seq = root / "tiny"
    (seq / "img1").mkdir(parents=True)
    (seq / "gt").mkdir()
    img = np.zeros((48, 64, 3), np.uint8)
    img[8:24, 16:24] = 200
    for k in (1, 2):
        cv2.imwrite(str(seq / "img1" / f"{k:06d}.jpg"), img)
    (seq / "gt" / "gt.txt").write_text("1,1,17,9,8,16,1,-1,-1,-1\n2,1,17,9,8,16,1,-1,-1,-1\n")
    (seq / "seqinfo.ini").write_text("[Sequence]\nname=tiny\nimDir=img1\nframeRate=25\nseqLength=2\n"
                                     "imWidth=64\nimHeight=48\nimExt=.jpg\n")
    return seq


def test_write_scaled_sequence_halves_frames_and_boxes(tmp_path: Path) -> None:
    out = write_scaled_sequence(_tiny_sequence(tmp_path), 0.5, tmp_path / "half")
    img = read_image(out / "img1" / "000001.png")
    assert img.shape == (24, 32, 3)
    assert img[4:12, 8:12].min() > 150 and img[:3].max() < 30  # the block moved to rows 5..12, cols 9..12
    gt = load_ground_truth(out)
    np.testing.assert_allclose(gt.boxes[1][0], [[8.75, 4.75, 4.0, 8.0]])
    assert gt.frame_ids == [1, 2]
    assert "imWidth=32" in (out / "seqinfo.ini").read_text()


def test_small_people_set_and_its_figures(shared: Path, tmp_path: Path) -> None:
    """Half-size TUD-Stadtmitte's people are 61-123 px (TUD-Campus's 64-155); the 100-px model alone misses most
    of Campus's, so the sequence scores far worse than at full size (36.8%)."""
    from pdnav_core.acf import load_detector

    entries = build_suite("small-people", tmp_path, shared)
    assert [e.name for e, _ in entries] == [e.name for e in SUITES["small-people"]]
    folders = dict((e.name, f) for e, f in entries)
    gt = load_ground_truth(folders["TUD-Stadtmitte-half"])
    heights = np.concatenate([b[:, 3] for b, _ in gt.boxes.values()])
    assert 60 < heights.min() and heights.max() < 124
    half = folders["TUD-Campus-half"]
    assert read_image(half / "img1" / "000001.png").shape == (240, 320, 3)
    large = load_detector("large")
    curve = evaluate_sequence(half, "reasonable", large.detect)
    assert curve.n_gt == 359 and curve.lamr > 0.5


def test_eval_detect_suite_cli(shared: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from pdnav.cli.main import main

    assert main(["eval", "detect", "--suite", "small-people", "--acf-model", "upsampled", "--no-verifier",
                 "--set-dir", str(tmp_path)]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    eth = summary["results"][2]
    assert eth["sequence"] == "ETH-Bahnhof-first11" and eth["setting"] == "reasonable" and eth["lamr"] < 0.1
    assert main(["eval", "detect", "--suite", "tud", "--gt", str(tmp_path)]) == 2
    assert "--suite runs the detector itself" in capsys.readouterr().err
    assert main(["eval", "detect", "--gt", str(tmp_path)]) == 2
    assert "needs --gt and --det, or --suite" in capsys.readouterr().err


def _voc(path: Path, boxes: list[tuple[int, int, int, int, int]]) -> None:
    """A VOC XML with one ``person`` per (xmin, ymin, xmax, ymax, truncated)."""
    objs = "".join(f"<object><name>person</name><truncated>{t}</truncated><bndbox><xmin>{a}</xmin><ymin>{b}</ymin>"
                   f"<xmax>{c}</xmax><ymax>{d}</ymax></bndbox></object>" for a, b, c, d, t in boxes)
    path.write_text(f"<annotation>{objs}</annotation>")


def test_voc_folder_ground_truth_leaves_out_images_without_xml(tmp_path: Path) -> None:
    for name in ("a.jpg", "b.jpg", "c.jpg"):
        cv2.imwrite(str(tmp_path / name), np.zeros((140, 60, 3), np.uint8))
    _voc(tmp_path / "a.xml", [(3, 4, 12, 123, 0), (20, 1, 29, 20, 1)])
    _voc(tmp_path / "c.xml", [])
    gt = load_ground_truth(tmp_path)
    assert gt.frame_ids == [1, 3]  # b.jpg has people nobody boxed: not a frame without people
    np.testing.assert_allclose(gt.boxes[1][0], [[3, 4, 10, 120], [20, 1, 10, 20]])
    assert gt.boxes[1][1].tolist() == [False, True]  # truncated: ignore
    assert len(gt.boxes[3][0]) == 0
    seen = []
    curve = evaluate_sequence(tmp_path, "reasonable", lambda rgb: seen.append(rgb.shape) or np.zeros((0, 5)))
    assert len(seen) == 2 and curve.n_frames == 2


def test_pennfudan_set_is_read_in_place(shared: Path, tmp_path: Path) -> None:
    (entry, folder), = build_suite("pennfudan", tmp_path, shared)
    assert folder == shared / "datasets" / "pennfudan_partial" and entry.setting == "near"
    assert not any(tmp_path.iterdir())  # nothing copied
    gt = load_ground_truth(folder)
    assert len(gt.frame_ids) == 129 and sum(len(b) for b, _ in gt.boxes.values()) == 302  # MANIFEST's counts


def test_evaluate_sequence_resizes_frames_and_ground_truth_alike(tmp_path: Path) -> None:
    """With a scale, the detector sees each frame resized and is judged against the boxes resized the same way: the
    resized ground-truth box as the only detection is a perfect result; the full-size box is not."""
    cv2.imwrite(str(tmp_path / "a.jpg"), np.zeros((280, 120, 3), np.uint8))
    _voc(tmp_path / "a.xml", [(10, 20, 49, 259, 0)])
    box = load_ground_truth(tmp_path).boxes[1][0]
    seen = []

    def detect(resized: np.ndarray, boxes: np.ndarray) -> np.ndarray:
        seen.append(resized.shape)
        return np.hstack([boxes, [[1.0]]])

    assert evaluate_sequence(tmp_path, "reasonable", lambda rgb: detect(rgb, scale_boxes(box, 0.5)), 0.5).lamr < 1e-9
    assert seen == [(140, 60, 3)]
    assert evaluate_sequence(tmp_path, "reasonable", lambda rgb: detect(rgb, box), 0.5).lamr > 0.99


def test_small_pennfudan_set_is_resized_as_read(shared: Path, tmp_path: Path) -> None:
    """pennfudan-small: the Penn-Fudan scenes in place, resized by 0.27 on reading (people about 50-90 px)."""
    (entry, folder), = build_suite("pennfudan-small", tmp_path, shared)
    assert folder == shared / "datasets" / "pennfudan_partial" and entry.setting == "reasonable"
    assert entry.read_scale == 0.27 and SUITES["small-people"][0].read_scale == 1.0  # written sets: resized already
    assert not any(tmp_path.iterdir())
