"""Foot-row refinement on TUD: how much of the world-floor error it removes, the annotation convention it needs, and
the world-tracker sweep with it (``pdnav_core.tracking.presets``: ``MOT_FOOT_CONVENTION``, ``mot_world_params``).

    python scripts/foot_refine_study.py --det DET.txt --campus-det CAMPUS.txt [--foot-model M] [--results DIR]

DET.txt / CAMPUS.txt are ``pdnav detect SEQ --out ...`` of TUD-Stadtmitte / TUD-Campus. Writes
``DIR/foot_refine_study.json``:

* ``bound``: the image-plane tracker's tracks on the same detections, their box bottoms projected to the floor and
  scored at 1 m, against the world tracker (is the world tracker's association the limit, or the measurements?);
* ``convention``: the refined bottoms against TUD-Campus's ground-truth boxes (no world positions there; same
  annotators as TUD-Stadtmitte): their median (to 0.001) is the offset ``MOT_FOOT_CONVENTION`` and the one used below (robust to the cut and occluded
  people there);
* ``stadtmitte_foot_rows``: the bottom-row and floor errors of TUD-Stadtmitte's matched detections, raw, refined,
  refined with the convention (std, mean, per-person bias, lag correlation, share within 1 m);
* ``sweep``: world MOTA / IDF1 / MOTP at 1 m on TUD-Stadtmitte over refinement, measurement, foot-row noise and
  acceleration and the misses that delete a track (the issue asks for the world parameters to be chosen on this sequence).
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from pdnav_core.bench.results import RESULTS_DIR
from pdnav_core.geometry import FloorNoise, load_calibrations, project_boxes
from pdnav_core.io.frames import read_image
from pdnav_core.io.mot import read_detections, write_mot_results
from pdnav_core.paths import REPO_ROOT, shared_path
from pdnav_core.tracking.evaluation import evaluate_mot
from pdnav_core.tracking.foot_refine import load_foot_refiner
from pdnav_core.tracking.image import ImageTracker
from pdnav_core.tracking.presets import MOT_COAST, MOT_FOOT_CONVENTION, MOT_MIN_SCORE, mot_image_params, mot_world_params

from world_tracking_study import LAGS, WORLD_MATCH_M, _write, matched_pairs, score

SWEEP = {"refined": (False, True), "measurement": ("foot", "foot_height"), "height_frac": (0.02, 0.03, 0.04, 0.08),
         "accel_std": (0.5, 1.0), "max_misses": (10, 15)}


def refined(seq: Path, dets: dict[int, np.ndarray], model, convention: float) -> dict[int, np.ndarray]:
    """The detections of ``seq`` with their bottoms refined on each frame (plus ``convention`` box heights)."""
    return {f: model.refine(read_image(seq / "img1" / f"{f:06d}.jpg"), d, convention) for f, d in dets.items()}


def bottom_errors(g: np.ndarray, d: np.ndarray) -> np.ndarray:
    """``(b_gt - b) / h`` of matched detections: where the true bottom is, in the detection's box heights."""
    return (g[:, 3] + g[:, 5] - d[:, 1] - d[:, 3]) / d[:, 3]


def _lag_corr(g: np.ndarray, x: np.ndarray, lag: int) -> float:
    a, b = [], []
    for p in np.unique(g[:, 1]):
        idx = np.flatnonzero(g[:, 1] == p)
        by_frame = dict(zip(g[idx, 0].astype(int), x[idx]))
        for f, v in by_frame.items():
            if f + lag in by_frame:
                a.append(v)
                b.append(by_frame[f + lag])
    return round(float(np.corrcoef(a, b)[0, 1]), 2)


def foot_row_summary(cal, g: np.ndarray, d: np.ndarray) -> dict:
    """Bottom-row error of matched boxes (box heights) and the floor error of their foot points (m)."""
    e = bottom_errors(g, d)
    fp = project_boxes(cal.camera, cal.pose, d[:, :4], FloorNoise(max_range=100.0))
    floor = np.linalg.norm(fp.xy - g[:, 7:9], axis=1)
    bias = {str(int(p)): round(float(e[g[:, 1] == p].mean()), 4) for p in np.unique(g[:, 1])}
    return {"matched": len(g), "bottom_std": round(float(e.std()), 4), "bottom_mean": round(float(e.mean()), 4),
            "per_person_bias": bias, "lag_correlation": {str(k): _lag_corr(g, e, k) for k in LAGS},
            "floor_within_1m": round(float(np.mean(floor <= 1.0)), 3), "floor_median_m": round(float(np.median(floor)), 3)}


def image_plane_bound(dets: dict[int, np.ndarray], cal, gt_path: Path, n_frames: int, fps: float) -> dict:
    """The image-plane tracker (as ``pdnav track --image-plane``), its boxes' bottoms projected, scored at 1 m."""
    tracker = ImageTracker(mot_image_params())
    rows = []
    for frame in range(1, n_frames + 1):
        tracker.update(frame / fps, dets.get(frame, np.zeros((0, 5))))
        warmup = frame <= tracker.params.confirm_hits
        rows += [(frame, t.id, *t.box[:4], 1.0) for t in tracker.tracks(confirmed_only=not warmup)
                 if t.misses <= (MOT_COAST if t.confirmed else 0)]
    rows = np.array(rows).reshape(-1, 7)
    fp = project_boxes(cal.camera, cal.pose, rows[:, 2:6], FloorNoise(max_range=100.0))
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "res.txt"
        write_mot_results(out, rows, fp.xy)
        m = evaluate_mot(gt_path, out, 0.5, WORLD_MATCH_M)
        img = evaluate_mot(gt_path, _write_rows(Path(tmp) / "img.txt", rows), 0.5)
    return {"image_plane_iou05": {"mota": round(img["mota"], 1), "idf1": round(img["idf1"], 1)},
            "projected_at_1m": {"mota": round(m["mota"], 1), "idf1": round(m["idf1"], 1), "motp_m": round(m["motp"], 3)}}


def _write_rows(path: Path, rows: np.ndarray) -> Path:
    write_mot_results(path, rows)
    return path


def _gt(seq: Path) -> np.ndarray:
    gt = np.loadtxt(seq / "gt" / "gt.txt", delimiter=",", ndmin=2)
    return gt[gt[:, 6] >= 1]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--det", required=True, help="pdnav detect TUD-Stadtmitte --out DET.txt")
    ap.add_argument("--campus-det", required=True, help="pdnav detect TUD-Campus --out CAMPUS.txt")
    ap.add_argument("--foot-model", default="default", help="foot refinement model")
    ap.add_argument("--calibration", default=str(REPO_ROOT / "pdnav_core/data/demo/tud_stadtmitte_calibration.yaml"),
                    help="TUD-Stadtmitte's calibration")
    ap.add_argument("--results", default=str(RESULTS_DIR), help="folder for the JSON file")
    args = ap.parse_args(argv)
    stadt, campus = shared_path("datasets", "mot15", "TUD-Stadtmitte"), shared_path("datasets", "mot15", "TUD-Campus")
    model = load_foot_refiner(args.foot_model)
    cals = load_calibrations(args.calibration)
    cal = next(iter(cals.values()))
    gt, gt_path = _gt(stadt), stadt / "gt" / "gt.txt"
    n_frames, fps = int(gt[:, 0].max()), 25.0
    dets = read_detections(args.det)

    cg, cd = matched_pairs(_gt(campus), refined(campus, read_detections(args.campus_det), model, 0.0), MOT_MIN_SCORE)
    ce = bottom_errors(cg, cd)
    conv = round(float(np.median(ce)), 3)
    convention = {"sequence": campus.name, "matched": len(cg), "median": conv, "mean": round(float(ce.mean()), 4),
                  "std": round(float(ce.std()), 4), "preset": MOT_FOOT_CONVENTION}
    print(json.dumps(convention), file=sys.stderr)
    variants = {"raw": dets, "refined": refined(stadt, dets, model, 0.0),
                "refined_with_convention": refined(stadt, dets, model, conv)}
    rows = {}
    for name, dd in variants.items():
        g, d = matched_pairs(gt, dd, MOT_MIN_SCORE)
        rows[name] = foot_row_summary(cal, g, d)
    bound = {"detections": "raw", **image_plane_bound(dets, cal, gt_path, n_frames, fps),
             "world_tracker_preset_unrefined": score(dets, cals, gt_path, n_frames, mot_world_params(), fps)}
    runs = []
    for values in itertools.product(*SWEEP.values()):
        s = dict(zip(SWEEP, values))
        base = mot_world_params(measurement=s["measurement"])
        noise = "refined_floor_noise" if s["refined"] else "floor_noise"
        params = dataclasses.replace(base, accel_std=s["accel_std"], max_misses=s["max_misses"], **{
            noise: dataclasses.replace(getattr(base, noise), height_frac=s["height_frac"])})
        dd = variants["refined_with_convention" if s["refined"] else "raw"]
        runs.append({**s, **score(dd, cals, gt_path, n_frames, params, fps, s["refined"])})
        print(json.dumps(runs[-1]), file=sys.stderr)
    best = max(runs, key=lambda r: (r["mota"], r["idf1"]))
    command = (f"python scripts/foot_refine_study.py --det {args.det} --campus-det {args.campus_det} "
               f"--foot-model {args.foot_model}")
    _write(Path(args.results) / "foot_refine_study.json",
           "foot-row refinement on TUD-Stadtmitte: bound, convention (TUD-Campus), errors, world-tracker sweep", command,
           {"convention": convention, "bound": bound, "stadtmitte_foot_rows": rows,
            "sweep": {"grid": {k: list(v) for k, v in SWEEP.items()}, "best": best, "runs": runs}})
    return 0


if __name__ == "__main__":
    sys.exit(main())
