"""Image-plane tracking, MOTChallenge files, evaluation and the ``pdnav track`` / ``pdnav eval track`` commands."""

from __future__ import annotations

import json

import numpy as np

from pdnav.cli.main import main
from pdnav_core.io.mot import read_detections, read_mot, write_mot_results
from pdnav_core.tracking import ImageTracker, ImageTrackerParams
from pdnav_core.tracking.evaluation import evaluate_mot


def _people(frame: int) -> np.ndarray:
    """Two people crossing in the image, one walking towards the camera (growing box)."""
    t = frame / 25
    a = [50 + 120 * t, 100, 41, 100]
    h = 120 + 20 * t
    b = [550 - 110 * t, 90, 0.41 * h, h]
    return np.array([a, b])


def test_crossing_boxes_keep_identity_and_velocity():
    rng = np.random.default_rng(0)
    for association in ("nn", "nnjpda"):
        tracker = ImageTracker(ImageTrackerParams(association=association))
        ids: dict[int, set[int]] = {0: set(), 1: set()}
        speeds = []
        for frame in range(1, 101):
            truth = _people(frame)
            noisy = truth + rng.normal(0, 1.5, truth.shape)
            tracker.update(frame / 25, np.column_stack([noisy, np.ones(2)]))
            for tr in tracker.tracks():
                i = int(np.argmin(np.abs(truth[:, 0] + truth[:, 2] / 2 - (tr.box[0] + tr.box[2] / 2))))
                ids[i].add(tr.id)
            if frame > 75:
                speeds.append(sorted(tr.vx for tr in tracker.tracks()))
        assert all(len(v) == 1 for v in ids.values()), (association, ids)
        # centre speeds (px/s), averaged over the last second: 120 and -110 + d(w/2)/dt
        np.testing.assert_allclose(np.mean(speeds, axis=0), [-110 + 0.5 * 20 * 0.41, 120], atol=5)


def test_occluded_box_coasts_and_is_reassociated():
    tracker = ImageTracker(ImageTrackerParams(max_misses=15))
    ids = set()
    for frame in range(1, 80):
        boxes = _people(frame)[:1] if not 30 <= frame < 42 else np.zeros((0, 4))
        tracker.update(frame / 25, boxes)
        ids |= {t.id for t in tracker.tracks()}
    assert ids == {1}


def test_mot_files_round_trip_and_evaluation(tmp_path):
    gt_rows = []
    for frame in range(1, 31):
        for pid, box in enumerate(_people(frame), start=1):
            gt_rows.append(f"{frame},{pid},{box[0]:.2f},{box[1]:.2f},{box[2]:.2f},{box[3]:.2f},1,-1,-1,-1")
    gt = tmp_path / "gt.txt"
    gt.write_text("\n".join(gt_rows) + "\n")
    dets = read_detections(gt)
    assert len(dets) == 30 and dets[1].shape == (2, 5)
    res = tmp_path / "res.txt"
    # identities swapped after frame 15, one person missed in frames 1-5
    rows = [(f, (pid if f <= 15 else 3 - pid), box) for f, b in dets.items() for pid, box in enumerate(b, start=1)
            if not (pid == 2 and f <= 5)]
    write_mot_results(res, np.array([[f, tid, *box[:4], 1.0] for f, tid, box in rows]))
    assert len(read_mot(res)) == 55
    m = evaluate_mot(gt, res)
    assert m["num_switches"] == 2 and m["num_misses"] == 5 and m["num_false_positives"] == 0
    np.testing.assert_allclose(m["mota"], 100 * (1 - 7 / 60))
    np.testing.assert_allclose(m["motp"], 100.0, atol=0.1)


def test_track_command_on_tud_campus_ground_truth_boxes(tmp_path, shared, capsys):
    """Feeding the ground-truth boxes as detections must give an almost perfect tracking result."""
    seq = shared / "datasets" / "mot15" / "TUD-Campus"
    gt = seq / "gt" / "gt.txt"
    res = tmp_path / "res.txt"
    args = ["track", str(seq), "--out", str(res), "--det", str(gt), "--image-plane", "--coast", "0", "--min-score", "0"]
    assert main(args) == 0
    assert main(["eval", "track", "--gt", str(seq), "--res", str(res)]) == 0
    m = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert m["mota"] > 95 and m["idf1"] > 95 and m["num_switches"] <= 2, m


def test_bench_tracker_ends_with_a_json_line(tmp_path, capsys):
    assert main(["bench", "tracker", "--frames", "30", "--association", "nn", "--results", str(tmp_path)]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["bench"] == "tracker" and {"nn_5", "nn_20", "nn_50"} <= set(result)
    assert all(result[k] > 0 for k in ("nn_5", "nn_20", "nn_50"))
    assert json.loads((tmp_path / "tracker.json").read_text())["figures"] == result


def test_second_box_on_a_tracked_person_starts_no_track():
    for limit, expected in ((1.0, 2), (0.5, 1)):
        tracker = ImageTracker(ImageTrackerParams(birth_max_iou=limit))
        for frame in range(1, 8):
            person = [100.0 + 2 * frame, 100, 41, 100, 50]
            boxes = [person] if frame < 4 else [person, [person[0] - 4, 90, 49, 120, 40]]  # plus a mis-scaled box
            tracker.update(frame / 25, np.array(boxes))
        assert len(tracker.tracks(confirmed_only=True)) == expected
