"""The world tracker's MOT preset swept on TUD-Stadtmitte with refined detections (what ``pdnav track --calibration``
tracks by default), and how steady each setting's score is against its grid neighbours.

    python scripts/world_preset_sweep.py --det DET.txt [--foot-model M] [--results DIR]

DET.txt is ``pdnav detect TUD-Stadtmitte --out DET.txt``; its boxes are refined once (with
``presets.MOT_FOOT_CONVENTION``, as ``pdnav track`` does), then every combination of ``SWEEP`` over the preset
(``mot_world_params``) is tracked and scored at 1 m (MOTA, IDF1, MOTP). Writes ``DIR/world_preset_sweep.json``: every
run, the preset's, the best MOTA of the runs that keep IDF1 >= 75 and MOTP <= 0.35 m (the issue's other two
targets), and for each run the mean MOTA of its one-step grid neighbours (``neighbour_mota``): on a 179-frame
sequence a single setting's MOTA moves by points with one identity switch, so a setting is only worth shipping
when its neighbours agree.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pdnav_core.bench.results import RESULTS_DIR
from pdnav_core.geometry import load_calibrations
from pdnav_core.io.mot import read_detections
from pdnav_core.paths import REPO_ROOT, shared_path
from pdnav_core.tracking.foot_refine import load_foot_refiner
from pdnav_core.tracking.params import WorldTrackerParams
from pdnav_core.tracking.presets import MOT_FOOT_CONVENTION, mot_world_params

from foot_refine_study import refined
from world_tracking_study import _write, score

SWEEP = {"accel_std": (0.5, 1.0, 1.5, 2.0), "refined_height_frac": (0.015, 0.02, 0.03),
         "confirm_window": (4, 5), "gate_probability": (0.99, 0.999), "max_misses": (10, 15)}
"""Grid over the preset: acceleration noise (m/s²), the refined foot-row noise (box heights), the confirmation
window (3 hits in M), the association gate and the misses that delete a confirmed track."""
TARGETS = {"idf1": 75.0, "motp_m": 0.35}


def sweep_params(base: WorldTrackerParams, s: dict) -> WorldTrackerParams:
    """``base`` with one grid point ``s`` of ``SWEEP``."""
    noise = dataclasses.replace(base.refined_floor_noise, height_frac=s["refined_height_frac"])
    rest = {k: v for k, v in s.items() if k != "refined_height_frac"}
    return dataclasses.replace(base, refined_floor_noise=noise, **rest)


def neighbour_mota(runs: list[dict]) -> None:
    """Add to each run the mean MOTA of the runs one grid step away from it (one parameter moved by one value)."""
    index = {tuple(SWEEP[k].index(r[k]) for k in SWEEP): r for r in runs}
    for pos, r in index.items():
        near = [index[p]["mota"] for i in range(len(pos)) for step in (-1, 1)
                if (p := pos[:i] + (pos[i] + step,) + pos[i + 1:]) in index]
        r["neighbour_mota"] = round(float(np.mean(near)), 1)


@dataclass(frozen=True)
class Tud:
    """TUD-Stadtmitte as the world sweeps score it: calibrations, ground truth, and the refined detections."""

    seq: Path
    cals: dict
    gt_path: Path
    n_frames: int
    dets: dict


def tud_arguments(doc: str, argv: list[str] | None) -> argparse.Namespace:
    """The command line the world sweeps share: --det, --foot-model, --calibration, --results."""
    ap = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    ap.add_argument("--det", required=True, help="pdnav detect TUD-Stadtmitte --out DET.txt")
    ap.add_argument("--foot-model", default="default", help="foot refinement model")
    ap.add_argument("--calibration", default=str(REPO_ROOT / "pdnav_core/data/demo/tud_stadtmitte_calibration.yaml"),
                    help="TUD-Stadtmitte's calibration")
    ap.add_argument("--results", default=str(RESULTS_DIR), help="folder for the JSON file")
    return ap.parse_args(argv)


def load_tud(args: argparse.Namespace, det_path: str | None = None) -> Tud:
    """TUD-Stadtmitte with ``det_path``'s boxes (default ``--det``) refined once as ``pdnav track`` does."""
    seq = shared_path("datasets", "mot15", "TUD-Stadtmitte")
    gt_path = seq / "gt" / "gt.txt"
    n_frames = int(np.loadtxt(gt_path, delimiter=",", ndmin=2)[:, 0].max())
    dets = refined(seq, read_detections(det_path or args.det), load_foot_refiner(args.foot_model), MOT_FOOT_CONVENTION)
    return Tud(seq, load_calibrations(args.calibration), gt_path, n_frames, dets)


def main(argv: list[str] | None = None) -> int:
    args = tud_arguments(__doc__, argv)
    tud = load_tud(args)
    dets, cals, gt_path, n_frames = tud.dets, tud.cals, tud.gt_path, tud.n_frames
    base = mot_world_params()
    preset = {"accel_std": base.accel_std, "refined_height_frac": base.refined_floor_noise.height_frac,
              "confirm_window": base.confirm_window, "gate_probability": base.gate_probability,
              "max_misses": base.max_misses}
    runs = []
    for values in itertools.product(*SWEEP.values()):
        s = dict(zip(SWEEP, values))
        runs.append({**s, **score(dets, cals, gt_path, n_frames, sweep_params(base, s), 25.0, True)})
        print(json.dumps(runs[-1]), file=sys.stderr)
    neighbour_mota(runs)
    ok = [r for r in runs if r["idf1"] >= TARGETS["idf1"] and r["motp_m"] <= TARGETS["motp_m"]]
    by_mota = lambda r: (r["mota"], r["idf1"])  # noqa: E731
    summary = {"preset": next(r for r in runs if all(r[k] == v for k, v in preset.items())),
               "best_mota": max(runs, key=by_mota),
               "best_mota_meeting_idf1_motp": max(ok, key=by_mota) if ok else None,
               "best_neighbour_mota_meeting_idf1_motp": max(ok, key=lambda r: (r["neighbour_mota"], r["mota"]))
               if ok else None}
    print(json.dumps(summary, indent=1))
    command = f"python scripts/world_preset_sweep.py --det {args.det} --foot-model {args.foot_model}"
    _write(Path(args.results) / "world_preset_sweep.json",
           "world tracker MOT preset swept on TUD-Stadtmitte with refined detections (1 m, 179 frames)", command,
           {"grid": {k: list(v) for k, v in SWEEP.items()}, "targets": TARGETS, **summary, "runs": runs})
    return 0


if __name__ == "__main__":
    sys.exit(main())
