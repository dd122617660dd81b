"""World-floor tracking on a sequence with world ground truth (MOT15 TUD-Stadtmitte): where the floor error comes
from, and the parameter sweep behind ``pdnav_core.tracking.presets.mot_world_params``.

    python scripts/world_tracking_study.py --det DET.txt [--sequence SEQ] [--calibration CAL] [--results DIR]

DET.txt is ``pdnav detect SEQ --out DET.txt`` (MOTChallenge det). Writes ``DIR/world_tracking_diagnosis.json``
(calibration check, detector box errors against the ground-truth boxes, the floor error they cause, its NEES and
time correlation, the foot+height measurement against the foot point, and world MOTA with the detector's foot-row
error scaled down) and ``DIR/tracker_world_presets.json`` (the sweep). Detections are matched to ground truth by
IoU >= 0.5 (Hungarian, per frame) above the MOT preset's score threshold.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import itertools
import json
import sys
import tempfile
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

from pdnav_core.bench.results import RESULTS_DIR, _commit
from pdnav_core.geometry import Calibration, FloorNoise, load_calibrations, project_boxes
from pdnav_core.geometry.height_prior import fuse_foot_and_height
from pdnav_core.io.mot import read_detections, write_mot_results
from pdnav_core.paths import REPO_ROOT, shared_path
from pdnav_core.geometry.boxes import box_iou
from pdnav_core.tracking.evaluation import evaluate_mot
from pdnav_core.tracking.mot_world import track_world_sequence
from pdnav_core.tracking.params import WorldTrackerParams
from pdnav_core.tracking.presets import MOT_COAST, MOT_MIN_SCORE, mot_world_params

WORLD_MATCH_M = 1.0
LAGS = (1, 5, 10, 25, 50)
FOOT_ROW_SCALES = (1.0, 0.75, 0.5, 0.25, 0.0)
CUE_RULES = {"as shipped": {}, "no occlusion rule": {"occlusion_px": 1e9},
             "no occlusion or border rule": {"occlusion_px": 1e9, "border_px": -1e9}}
"""Variants of the foot+height measurement's per-box cue rules (HeightPrior fields) scored at the preset."""
SWEEP = {"measurement": ("foot", "foot_height"), "height_frac": (0.04, 0.06, 0.08, 0.10),
         "accel_std": (0.5, 1.0, 2.0), "max_position_std": (3.0, 5.0)}


def matched_pairs(gt: np.ndarray, dets: dict[int, np.ndarray], min_score: float) -> tuple[np.ndarray, np.ndarray]:
    """Ground-truth rows (m, 10) and the detection boxes (m, 5) matched to them (IoU >= 0.5, one to one per frame)."""
    g_rows, d_rows = [], []
    for f in np.unique(gt[:, 0]).astype(int):
        g = gt[gt[:, 0] == f]
        d = dets.get(f, np.zeros((0, 5)))
        d = d[d[:, 4] >= min_score]
        if not len(d):
            continue
        iou = box_iou(g[:, 2:6], d[:, :4])
        for i, j in zip(*linear_sum_assignment(-iou)):
            if iou[i, j] >= 0.5:
                g_rows.append(g[i])
                d_rows.append(d[j])
    return np.array(g_rows), np.array(d_rows)


def _stats(x: np.ndarray, digits: int = 3) -> dict[str, float]:
    return {"mean": round(float(np.mean(x)), digits), "std": round(float(np.std(x)), digits)}


def calibration_check(cal: Calibration, gt: np.ndarray) -> dict:
    """Ground-truth boxes through the calibration against the ground truth's own floor positions, and the person
    heights the boxes imply (a wrong focal length or camera height shows as heights far from human)."""
    fp = project_boxes(cal.camera, cal.pose, gt[:, 2:6], FloorNoise(max_range=100.0))
    err = np.linalg.norm(fp.xy - gt[:, 7:9], axis=1)
    c = cal.pose.translation
    people = {}
    for pid in np.unique(gt[:, 1]).astype(int):
        m = gt[:, 1] == pid
        people[str(pid)] = {"implied_height_m": round(float(np.nanmedian(fp.height[m])), 2),
                            "range_m": round(float(np.median(np.linalg.norm(gt[m, 7:9] - c[:2], axis=1))), 1)}
    return {"camera_height_m": round(float(c[2]), 3), "focal_px": round(float(cal.camera.fx), 1),
            "gt_boxes_floor_error_m": {"median": round(float(np.nanmedian(err)), 3),
                                       "p95": round(float(np.nanpercentile(err, 95)), 3),
                                       "max": round(float(np.nanmax(err)), 3)},
            "people": people}


def detector_box_errors(g: np.ndarray, d: np.ndarray) -> dict:
    """Bottom (foot row), top (head row) and height errors of the matched boxes, as fractions of the true height."""
    gh = g[:, 5]
    bottom = (d[:, 1] + d[:, 3] - g[:, 3] - g[:, 5]) / gh
    top = (d[:, 1] - g[:, 3]) / gh
    return {"matched": len(g), "bottom_rel": _stats(bottom, 4), "top_rel": _stats(top, 4),
            "height_ratio": _stats(d[:, 3] / gh, 4), "corr_top_bottom": round(float(np.corrcoef(top, bottom)[0, 1]), 2),
            "bottom_px": _stats(d[:, 1] + d[:, 3] - g[:, 3] - g[:, 5], 2),
            "median_gt_height_px": round(float(np.median(gh)), 1)}


def floor_errors(cal: Calibration, g: np.ndarray, d: np.ndarray) -> dict:
    """Per-detection floor error of the foot-point measurement: size, range/lateral split, per-person bias, NEES
    for several foot-row noises and the range error's correlation over time."""
    c = cal.pose.translation[:2]
    fp = project_boxes(cal.camera, cal.pose, d[:, :4], FloorNoise(max_range=100.0))
    e = fp.xy - g[:, 7:9]
    bearing = (g[:, 7:9] - c) / np.linalg.norm(g[:, 7:9] - c, axis=1, keepdims=True)
    rng_err = np.sum(e * bearing, axis=1)
    lat_err = e[:, 1] * bearing[:, 0] - e[:, 0] * bearing[:, 1]
    norm = np.linalg.norm(e, axis=1)
    people = {str(int(p)): {"n": int((g[:, 1] == p).sum()), "range_error_m": _stats(rng_err[g[:, 1] == p], 2)}
              for p in np.unique(g[:, 1])}
    nees = {}
    for hf in SWEEP["height_frac"]:
        f = project_boxes(cal.camera, cal.pose, d[:, :4], FloorNoise(max_range=100.0, height_frac=hf))
        q = np.einsum("ni,nij,nj->n", e, np.linalg.inv(f.cov), e)
        nees[str(hf)] = {"mean": round(float(q.mean()), 2), "median": round(float(np.median(q)), 2)}
    corr = {}
    for lag in LAGS:
        a, b = [], []
        for p in np.unique(g[:, 1]):
            idx = np.flatnonzero(g[:, 1] == p)
            by_frame = dict(zip(g[idx, 0].astype(int), rng_err[idx]))
            pairs = [(v, by_frame[f + lag]) for f, v in by_frame.items() if f + lag in by_frame]
            a += [x for x, _ in pairs]
            b += [y for _, y in pairs]
        corr[str(lag)] = round(float(np.corrcoef(a, b)[0, 1]), 2)
    return {"median_m": round(float(np.median(norm)), 3), "within_1m": round(float(np.mean(norm <= 1.0)), 3),
            "range_error_m": _stats(rng_err), "lateral_error_m": _stats(lat_err), "people": people,
            "nees_by_height_frac": nees, "nees_expected": {"mean": 2.0, "median": 1.39},
            "range_error_autocorrelation_by_lag_frames": corr}


def foot_height_vs_foot(cal: Calibration, g: np.ndarray, d: np.ndarray, params: WorldTrackerParams) -> dict:
    """The foot+height measurement of the same boxes (cue rules applied per frame), against the foot point."""
    xy = np.full((len(d), 2), np.nan)
    for f in np.unique(g[:, 0]):
        m = g[:, 0] == f
        xy[m] = fuse_foot_and_height(cal.camera, cal.pose, d[m, :4], params.floor_noise, params.height_prior).xy
    foot = project_boxes(cal.camera, cal.pose, d[:, :4], params.floor_noise).xy
    valid = np.isfinite(xy[:, 0]) & np.isfinite(foot[:, 0])
    err = np.linalg.norm(xy - g[:, 7:9], axis=1)[valid]
    gap = np.linalg.norm(xy - foot, axis=1)[valid]
    return {"valid": int(valid.sum()), "of": len(d), "within_1m": round(float(np.mean(err <= 1.0)), 3),
            "median_m": round(float(np.median(err)), 3), "distance_to_foot_point_m": {
                "median": round(float(np.median(gap)), 3), "p90": round(float(np.percentile(gap, 90)), 3)}}


def score(dets: dict[int, np.ndarray], cals: dict[str, Calibration], gt_path: Path, n_frames: int,
          params: WorldTrackerParams, fps: float, foot_refined: bool = False) -> dict[str, float]:
    """World MOTA, IDF1 (%) and MOTP (m) at 1 m of ``pdnav track --calibration`` with ``params`` (``foot_refined``:
    the detections' bottoms were refined)."""
    frames = ((f, dets.get(f, np.zeros((0, 5)))) for f in range(1, n_frames + 1))
    res = track_world_sequence(frames, cals, next(iter(cals)), params, fps, MOT_COAST, foot_refined)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "res.txt"
        write_mot_results(out, res.rows, res.floor)
        m = evaluate_mot(gt_path, out, 0.5, WORLD_MATCH_M)
    return {"mota": round(m["mota"], 1), "idf1": round(m["idf1"], 1), "motp_m": round(m["motp"], 3),
            "fp": int(m["num_false_positives"]), "fn": int(m["num_misses"]), "ids": int(m["num_switches"])}


def scaled_foot_rows(dets: dict[int, np.ndarray], gt: np.ndarray, scale: float) -> dict[int, np.ndarray]:
    """The detections with each matched box's foot-row error (its bottom against the true box's) times ``scale``."""
    out = {}
    for f, d in dets.items():
        d = d.copy()
        g = gt[gt[:, 0] == f]
        if len(d) and len(g):
            iou = box_iou(d[:, :4], g[:, 2:6])
            for i, j in zip(*linear_sum_assignment(-iou)):
                if iou[i, j] >= 0.5:
                    d[i, 3] += (scale - 1.0) * (d[i, 1] + d[i, 3] - g[j, 3] - g[j, 5])
        out[f] = d
    return out


def _params(measurement: str, height_frac: float, accel_std: float, max_position_std: float) -> WorldTrackerParams:
    base = mot_world_params(measurement=measurement)
    return dataclasses.replace(base, floor_noise=dataclasses.replace(base.floor_noise, height_frac=height_frac),
                               accel_std=accel_std, max_position_std=max_position_std)


def _write(path: Path, what: str, command: str, body: dict) -> None:
    record = {"what": what, "command": command, "date": datetime.date.today().isoformat(), "commit": _commit(), **body}
    path.write_text(json.dumps(record, indent=1) + "\n")
    print(f"wrote {path}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--det", required=True, help="MOTChallenge detections of the sequence (pdnav detect SEQ --out)")
    ap.add_argument("--sequence", default=str(shared_path("datasets", "mot15", "TUD-Stadtmitte")),
                    help="MOTChallenge sequence with world positions in gt columns 8, 9")
    ap.add_argument("--calibration", default=str(REPO_ROOT / "pdnav_core/data/demo/tud_stadtmitte_calibration.yaml"),
                    help="calibration file of the sequence's camera")
    ap.add_argument("--results", default=str(RESULTS_DIR), help="folder for the two JSON files")
    args = ap.parse_args(argv)
    seq = Path(args.sequence)
    gt_path = seq / "gt" / "gt.txt"
    gt = np.loadtxt(gt_path, delimiter=",", ndmin=2)
    gt = gt[gt[:, 6] >= 1]
    cals = load_calibrations(args.calibration)
    cal = next(iter(cals.values()))
    dets = read_detections(args.det)
    n_frames, fps = int(gt[:, 0].max()), 25.0
    command = f"python scripts/world_tracking_study.py --det {args.det} (det: pdnav detect SEQ --out DET.txt)"
    preset = mot_world_params()
    g, d = matched_pairs(gt, dets, preset.min_score)
    diagnosis = {
        "sequence": seq.name, "min_score": MOT_MIN_SCORE, "world_match_m": WORLD_MATCH_M,
        "calibration": calibration_check(cal, gt),
        "detector_boxes": detector_box_errors(g, d),
        "foot_point_floor_error": floor_errors(cal, g, d),
        "foot_height_floor_error": foot_height_vs_foot(cal, g, d, mot_world_params(measurement="foot_height")),
        "world_tracking_of_the_ground_truth_boxes": score(
            {int(f): np.column_stack([gt[gt[:, 0] == f, 2:6], np.full((gt[:, 0] == f).sum(), 100.0)])
             for f in np.unique(gt[:, 0])}, cals, gt_path, n_frames, preset, fps),
        "foot_height_cue_rules": {
            name: score(dets, cals, gt_path, n_frames, dataclasses.replace(
                mot_world_params(measurement="foot_height"), height_prior=dataclasses.replace(
                    preset.height_prior, **rules)), fps) for name, rules in CUE_RULES.items()},
        "world_tracking_with_scaled_foot_row_error": {
            str(s): score(scaled_foot_rows(dets, gt, s), cals, gt_path, n_frames, preset, fps) for s in FOOT_ROW_SCALES},
    }
    out = Path(args.results)
    _write(out / "world_tracking_diagnosis.json", f"where the world-floor error on {seq.name} comes from", command,
           diagnosis)
    runs = []
    for values in itertools.product(*SWEEP.values()):
        setting = dict(zip(SWEEP, values))
        runs.append({**setting, **score(dets, cals, gt_path, n_frames, _params(**setting), fps)})
        print(json.dumps(runs[-1]), file=sys.stderr)
    best = max(runs, key=lambda r: (r["mota"], r["idf1"]))
    _write(out / "tracker_world_presets.json",
           f"world-frame tracker sweep on {seq.name} (the issue asks for parameters chosen on it), min_score "
           f"{MOT_MIN_SCORE}, coast {MOT_COAST}, world match {WORLD_MATCH_M} m", command,
           {"grid": {k: list(v) for k, v in SWEEP.items()}, "best": best, "runs": runs})
    return 0


if __name__ == "__main__":
    sys.exit(main())
