"""The world preset's hidden-feet rule (``WorldTrackerParams.hidden_feet_px``, ``hidden_feet_sigma``, ``feet_span``)
measured on TUD-Stadtmitte with refined detections, with its neighbours.

    python scripts/world_hidden_feet_sweep.py --det DET.txt [--foot-model M] [--results DIR]

DET.txt is ``pdnav detect TUD-Stadtmitte --out DET.txt``; its boxes are refined once (``presets.MOT_FOOT_CONVENTION``,
as ``pdnav track`` does). Scored at 1 m (MOTA, IDF1, MOTP): the preset with the rule off and on, each rule
parameter moved alone, the one-step neighbours of ``scripts/world_preset_sweep.py``'s grid with the rule on and off
(their mean MOTA says whether a gain is more than one lucky setting), and the ground-truth boxes (refined the same
way, score threshold 0): annotated boxes of hidden people have right bottoms, which the rule must not throw away.
Writes ``DIR/world_hidden_feet_sweep.json``.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

from pdnav_core.tracking.params import WorldTrackerParams
from pdnav_core.tracking.presets import mot_world_params

from world_preset_sweep import SWEEP, TARGETS, load_tud, sweep_params, tud_arguments
from world_tracking_study import _write, score

RULE = {"hidden_feet_sigma": (0.0, 0.5, 1.5, 2.0), "feet_span": (0.0, 0.25, 0.75, 1.0), "hidden_feet_px": (5.0, 15.0)}
"""Each rule parameter moved alone from the preset."""


def grid_neighbours(base: WorldTrackerParams) -> list[dict]:
    """The settings one step from ``base`` on ``world_preset_sweep.SWEEP``'s grid."""
    here = {"accel_std": base.accel_std, "refined_height_frac": base.refined_floor_noise.height_frac,
            "confirm_window": base.confirm_window, "gate_probability": base.gate_probability,
            "max_misses": base.max_misses}
    out = []
    for k, values in SWEEP.items():
        i = values.index(here[k])
        out += [{**here, k: values[j]} for j in (i - 1, i + 1) if 0 <= j < len(values)]
    return out


def main(argv: list[str] | None = None) -> int:
    args = tud_arguments(__doc__, argv)
    tud = load_tud(args)
    dets, cals, gt_path, n_frames = tud.dets, tud.cals, tud.gt_path, tud.n_frames
    base = mot_world_params()
    off = dataclasses.replace(base, hidden_feet_px=None)

    def run(what: str, params: WorldTrackerParams, boxes: dict = dets) -> dict:
        r = {"run": what, **score(boxes, cals, gt_path, n_frames, params, 25.0, True)}
        print(json.dumps(r), file=sys.stderr)
        return r

    runs = [run("preset, rule off", off), run("preset (rule on)", base)]
    runs += [run(f"{k} {v}", dataclasses.replace(base, **{k: v})) for k, values in RULE.items() for v in values]
    neighbours = {"on": [], "off": []}
    for s in grid_neighbours(base):
        for label, p in (("on", base), ("off", off)):
            neighbours[label].append(run(f"grid neighbour {s}, rule {label}", sweep_params(p, s)))
    gt_boxes = load_tud(args, str(gt_path)).dets
    gt_runs = [run("ground-truth boxes, rule off", dataclasses.replace(off, min_score=0.0), gt_boxes),
               run("ground-truth boxes, rule on", dataclasses.replace(base, min_score=0.0), gt_boxes)]
    summary = {f"neighbour_mean_mota_rule_{k}": round(float(np.mean([r["mota"] for r in v])), 1)
               for k, v in neighbours.items()}
    print(json.dumps(summary))
    command = f"python scripts/world_hidden_feet_sweep.py --det {args.det} --foot-model {args.foot_model}"
    _write(Path(args.results) / "world_hidden_feet_sweep.json",
           "world tracker's hidden-feet rule on TUD-Stadtmitte with refined detections (1 m, 179 frames)", command,
           {"targets": TARGETS, **summary, "runs": runs, "grid_neighbours": neighbours, "ground_truth_boxes": gt_runs})
    return 0


if __name__ == "__main__":
    sys.exit(main())
