"""Real-data check of the geometry: TUD-Stadtmitte's ground truth gives each person's floor position (m), so a
homography calibration fitted to foot pixels <-> floor points must map boxes back to the floor and imply
human heights; world-floor tracking of the ground-truth boxes must then match the people on the floor."""

from __future__ import annotations

import json

import numpy as np

from pdnav.cli.main import main
from pdnav_core.geometry import FloorNoise, load_calibrations, project_boxes


def _pairs(gt: np.ndarray) -> np.ndarray:
    inside = (gt[:, 2] > 0) & (gt[:, 2] + gt[:, 4] < 640) & (gt[:, 3] + gt[:, 5] < 480)
    g = gt[inside]
    return np.column_stack([g[:, 2] + g[:, 4] / 2, g[:, 3] + g[:, 5], g[:, 7], g[:, 8]])


def test_calibration_from_tud_floor_points_and_world_tracking(shared, tmp_path, capsys):
    seq = shared / "datasets" / "mot15" / "TUD-Stadtmitte"
    gt = np.loadtxt(seq / "gt" / "gt.txt", delimiter=",")
    pairs = tmp_path / "pairs.csv"
    np.savetxt(pairs, _pairs(gt), delimiter=",", fmt="%.4f")
    calib = tmp_path / "stadtmitte.yaml"
    assert main(["calib", "fit", str(pairs), "--out", str(calib), "--camera", "stadtmitte",
                 "--max-reprojection", "5"]) == 0
    cal = load_calibrations(calib)["stadtmitte"]
    assert 1.0 < cal.pose.translation[2] < 2.5  # a camera at about eye level

    fp = project_boxes(cal.camera, cal.pose, gt[:, 2:6], FloorNoise(max_range=60.0))
    err = np.linalg.norm(fp.xy - gt[:, 7:9], axis=1)
    assert fp.valid.all() and np.median(err) < 0.15 and np.sqrt(np.mean(err**2)) < 0.3
    assert 1.6 < np.median(fp.height) < 1.9  # the boxes imply people of human height

    res = tmp_path / "world.txt"
    capsys.readouterr()
    assert main(["track", str(seq), "--det", str(seq / "gt" / "gt.txt"), "--calibration", str(calib), "--out", str(res),
                 "--min-score", "0"]) == 0
    assert main(["eval", "track", "--gt", str(seq), "--res", str(res), "--world", "1.0"]) == 0
    m = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert m["mota"] > 80 and m["motp"] < 0.3, m
