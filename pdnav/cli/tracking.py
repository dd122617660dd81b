"""Commands ``pdnav track``, ``pdnav eval track`` and ``pdnav calib``."""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

from pdnav.cli.options import (ACF_MODEL_HELP, add_acf_model, add_input, add_verifier_options, load_verifier_of,
                               shared_default)

FOOT_DEFAULT = "default"

log = logging.getLogger(__name__)


def register(groups: dict) -> None:
    """Add the tracking commands to the pdnav parser."""
    p = groups["top"].add_parser(
        "track", help="track people in a sequence, write MOTChallenge results",
        description="Track the people of INPUT, from a MOTChallenge det file (--det) or from the project's "
                    "detector (ACF + CNN verifier, as pdnav detect), in the image (--image-plane) or on the floor "
                    "(--calibration), and write MOTChallenge results.")
    add_input(p, "sequence folder (MOTChallenge layout: img1/, seqinfo.ini) or any pdnav detect INPUT")
    p.add_argument("--out", required=True,
                   help="results file: frame,id,x,y,w,h,1,-1,-1,-1 (confirmed tracks; in the first N frames, as in "
                        "SORT, also the tentative ones)")
    p.add_argument("--det", help="MOTChallenge detections frame,id,x,y,w,h,score; None = run the project's "
                                 "detector, ACF + CNN verifier, as pdnav detect does by default")
    add_acf_model(p, ACF_MODEL_HELP + " (without --det)")
    add_verifier_options(p, "without --det: track the ACF proposals without the CNN verifier "
                            "(as pdnav detect --no-verifier)")
    p.add_argument("--image-plane", action="store_true", help="track boxes in pixels instead of people on the floor")
    p.add_argument("--calibration", help="calibration file (YAML/JSON) for floor tracking")
    p.add_argument("--camera", help="camera id in --calibration; None = the only one")
    p.add_argument("--association", choices=("nn", "nnjpda"), default="nn", help="data association")
    p.add_argument("--measurement", choices=("foot", "foot_height"), default="foot",
                   help="floor measurement: the foot point alone, or fused with the box height and a person-height "
                        "prior (pdnav_core.geometry.height_prior)")
    p.add_argument("--foot-model", default=FOOT_DEFAULT,
                   help="floor tracking: foot-row refinement, a CNN that moves each box's bottom onto the feet "
                        "before it is projected (pdnav_core.tracking.foot_refine): 'default' (shipped), a .pt from "
                        "pdnav train foot, or 'none'; the bottom is then put where MOTChallenge's annotators put it "
                        "(presets.MOT_FOOT_CONVENTION)")
    p.add_argument("--min-score", type=float, default=None,
                   help="ignore detections scoring below this; None = the MOT preset's ACF threshold")
    p.add_argument("--fps", type=float, default=None, help="frame rate; None = seqinfo.ini frameRate, else 25")
    p.add_argument("--coast", type=int, default=None,
                   help="also report a confirmed track for up to this many frames without a detection; None = the "
                        "MOT preset's")
    p.set_defaults(func=_track)

    e = groups["eval"].add_parser(
        "track", help="MOTA, IDF1, MOTP, ID switches, MT/ML of MOT results (IoU 0.5)",
        description="Score MOTChallenge results against ground truth (py-motmetrics): MOTA, IDF1, MOTP, ID "
                    "switches, mostly tracked / lost, false positives and misses; boxes matched by IoU, or people "
                    "by floor distance with --world.")
    e.add_argument("--gt", required=True, help="ground truth gt.txt (or its sequence folder)")
    e.add_argument("--res", required=True, help="results file")
    e.add_argument("--iou", type=float, default=0.5, help="match threshold")
    e.add_argument("--world", type=float, metavar="METRES", default=None,
                   help="match people by floor position (world columns 8, 9) within this distance instead of boxes")
    e.set_defaults(func=_eval)

    tf = groups["train"].add_parser(
        "foot", help="the foot-row refinement CNN (pdnav track --foot-model)",
        description="Train the foot-row refinement CNN on annotated people (Pascal VOC XML beside each image): "
                    "jittered copies of every untruncated box, target the true bottom row "
                    "(pdnav_core.tracking.foot_refine).")
    tf.add_argument("--scenes", nargs="+", default=[shared_default("datasets", "inria", "train_pos_full")],
                    help="folders of images with VOC .xml annotations")
    tf.add_argument("--out", required=True, help="model file to write (.pt)")
    tf.add_argument("--epochs", type=int, default=None, help="training epochs; None = the recipe's (TrainConfig)")
    tf.add_argument("--seed", type=int, default=None, help="seed of the jitter and the training; None = the recipe's")
    tf.set_defaults(func=_train_foot)
    ef = groups["eval"].add_parser(
        "foot", help="bottom-row error of jittered annotated boxes before and after foot-row refinement",
        description="Jitter every untruncated person box of VOC-annotated scenes as a detector errs, and report the "
                    "bottom-row error (in box heights) before and after the foot-row refinement.")
    ef.add_argument("--scenes", nargs="+", default=[shared_default("datasets", "pennfudan_partial")],
                    help="folders of images with VOC .xml annotations (not the training scenes)")
    ef.add_argument("--foot-model", default=FOOT_DEFAULT, help="'default' (shipped) or a .pt from pdnav train foot")
    ef.add_argument("--seed", type=int, default=1, help="seed of the jitter")
    ef.set_defaults(func=_eval_foot)

    c = groups["top"].add_parser(
        "calib", help="make a camera calibration file: fit one to point pairs, or import a Tsai one",
        description="Make a pdnav camera calibration file (YAML/JSON): `fit` a static camera to image<->floor point "
                    "pairs, or `import-tsai` a Tsai calibration.")
    sub = c.add_subparsers(dest="target", metavar="TARGET", required=True)
    f = sub.add_parser("fit", help="a static camera from image<->floor point pairs",
                       description="Fit a static camera's calibration (floor homography, focal length estimated) to "
                                   "pairs of image points and their floor positions.")
    f.add_argument("pairs", help="CSV file, one pair per line: u,v,X,Y (pixels, floor metres); '#' lines ignored")
    f.add_argument("--size", default="640x480", help="image size WxH")
    f.add_argument("--max-reprojection", type=float, default=5.0, help="largest RMS reprojection error, px")
    t = sub.add_parser("import-tsai", help="a Tsai camera calibration (PETS 2009 XML)",
                       description="Convert a Tsai camera calibration (the XML of PETS 2009: <Geometry>, <Intrinsic>, "
                                   "<Extrinsic>, mm and radians) into a pinhole camera with OpenCV distortion fitted "
                                   "to Tsai's radial model (residual printed), world in metres.")
    t.add_argument("tsai_xml", metavar="FILE.xml", help="Tsai XML file")
    for q, fn in ((f, _calib), (t, _import_tsai)):
        q.add_argument("--out", required=True, help="calibration file to write (.yaml/.yml or .json)")
        q.add_argument("--camera", default="camera0", help="camera id in the file")
        q.set_defaults(func=fn)


def _sequence(path: str):
    """The MOTChallenge sequence at ``path``, or None when the input is not one (a video, an image folder)."""
    from pdnav_core.io.sequence import Sequence

    return Sequence.open(path) if Sequence.is_sequence(path) else None


def _detections(args: argparse.Namespace):
    """Yield (frame, boxes (n, 5)) for every frame, from --det or from the project's detector; for floor tracking
    with a --foot-model, with the boxes' bottoms refined on the frame's image."""
    import numpy as np

    from pdnav_core.io.frames import open_source
    from pdnav_core.tracking.foot_refine import foot_refiner_of
    from pdnav_core.tracking.presets import MOT_FOOT_CONVENTION

    refiner = None if args.image_plane else foot_refiner_of(args.foot_model)
    if args.det:
        from pdnav_core.io.mot import read_detections

        dets = read_detections(args.det)
        if refiner is not None:
            for frame, rgb in open_source(args.input).frames():
                yield frame, refiner.refine(rgb, dets.get(frame, np.zeros((0, 5))), MOT_FOOT_CONVENTION)
            return
        seq = _sequence(args.input)
        n_frames = (seq.frame_count() if seq is not None else None) or 0
        last = max([n_frames, *dets.keys()]) if dets or n_frames else 0
        for frame in range(1, last + 1):
            yield frame, dets.get(frame, np.zeros((0, 5)))
        return
    from pdnav_core.acf import load_detector

    detector = load_detector(args.acf_model)
    verifier = load_verifier_of(args)
    for frame, rgb in open_source(args.input).frames():
        boxes = detector.detect(rgb)
        if verifier is not None:
            boxes = verifier.verify(rgb, boxes)
        boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 5)
        yield frame, boxes if refiner is None else refiner.refine(rgb, boxes, MOT_FOOT_CONVENTION)


def _track(args: argparse.Namespace) -> int:
    import numpy as np

    from pdnav_core.errors import ConfigError
    from pdnav_core.io.mot import write_mot_results
    from pdnav_core.tracking.presets import MOT_COAST

    seq = _sequence(args.input)
    fps = args.fps if args.fps is not None else (seq.frame_rate if seq is not None else None) or 25.0
    coast = MOT_COAST if args.coast is None else args.coast
    if args.image_plane:
        from pdnav_core.tracking.image import ImageTracker
        from pdnav_core.tracking.presets import mot_image_params

        rows = []
        tracker = ImageTracker(mot_image_params(args.association, args.min_score))
        for frame, boxes in _detections(args):
            tracker.update(frame / fps, boxes)
            # as SORT does: in the first N frames no track can be confirmed yet, so report the tentative ones seen
            warmup = frame <= tracker.params.confirm_hits
            rows += [(frame, t.id, *t.box[:4], 1.0) for t in tracker.tracks(confirmed_only=not warmup)
                     if t.misses <= (coast if t.confirmed else 0)]
    else:
        from pdnav_core.geometry import load_calibrations
        from pdnav_core.tracking.mot_world import track_world_sequence
        from pdnav_core.tracking.presets import mot_world_params

        if not args.calibration:
            raise ConfigError("floor tracking needs --calibration FILE (or use --image-plane)")
        cals = load_calibrations(args.calibration)
        cam = args.camera or (next(iter(cals)) if len(cals) == 1 else None)
        if cam not in cals:
            raise ConfigError(f"--camera must name one of {sorted(cals)}")
        params = mot_world_params(args.association, args.min_score, args.measurement)
        res = track_world_sequence(_detections(args), cals, cam, params, fps, coast, args.foot_model != "none")
        if res.rejections:
            log.info("rejections: %s", dict(res.rejections))
        write_mot_results(args.out, res.rows, res.floor)
        print(f"wrote {len(res.rows)} people of {len(set(res.rows[:, 1]))} tracks (box and floor x, y) to {args.out}")
        return 0
    write_mot_results(args.out, np.array(rows).reshape(-1, 7))
    print(f"wrote {len(rows)} boxes of {len({r[1] for r in rows})} tracks to {args.out}")
    return 0


def _eval(args: argparse.Namespace) -> int:
    from pdnav_core.tracking.evaluation import evaluate_mot

    gt = Path(args.gt)
    if gt.is_dir():
        gt = gt / "gt" / "gt.txt"
    m = evaluate_mot(gt, args.res, args.iou, args.world)
    motp = f"MOTP {m['motp']:.3f} m" if args.world is not None else f"MOTP {m['motp']:.1f}"
    print(f"MOTA {m['mota']:.1f}  IDF1 {m['idf1']:.1f}  {motp}  IDs {m['num_switches']:.0f}  "
          f"MT {m['mostly_tracked']:.0f}  ML {m['mostly_lost']:.0f}  FP {m['num_false_positives']:.0f}  "
          f"FN {m['num_misses']:.0f}  (GT ids {m['num_unique_objects']:.0f})")
    print(json.dumps({k: round(v, 3) for k, v in m.items()}))
    return 0


def _calib(args: argparse.Namespace) -> int:
    import numpy as np

    from pdnav_core.errors import InputError

    from pdnav_core.geometry import floor_to_image, save_calibrations, static_calibration_from_floor_points

    try:
        w, h = (int(v) for v in args.size.lower().split("x"))
        pairs = np.loadtxt(args.pairs, delimiter=",", comments="#", ndmin=2)
    except ValueError as exc:
        raise InputError(f"bad --size or pairs file: {exc}") from exc
    if pairs.shape[1] != 4:
        raise InputError(f"{args.pairs}: expected 4 columns u,v,X,Y, got {pairs.shape[1]}")
    cal = static_calibration_from_floor_points(pairs[:, :2], pairs[:, 2:], (w, h), max_reprojection_px=args.max_reprojection)
    save_calibrations(args.out, {args.camera: cal})
    c = cal.pose.translation
    pix, _ = floor_to_image(cal.camera, cal.pose, pairs[:, 2:])
    rms = float(np.sqrt(np.mean(np.sum((pix - pairs[:, :2]) ** 2, axis=1))))
    print(f"{args.camera}: f = {cal.camera.fx:.1f} px, camera at ({c[0]:.2f}, {c[1]:.2f}, {c[2]:.2f}) m, "
          f"RMS reprojection {rms:.2f} px over {len(pairs)} pairs; wrote {args.out}")
    return 0


def _import_tsai(args: argparse.Namespace) -> int:
    from pdnav_core.geometry import save_calibrations
    from pdnav_core.geometry.tsai import read_tsai_xml, tsai_to_calibration

    conv = tsai_to_calibration(read_tsai_xml(args.tsai_xml))
    save_calibrations(args.out, {args.camera: conv.calibration})
    cam, c = conv.calibration.camera, conv.calibration.pose.translation
    print(f"{args.camera}: fx {cam.fx:.1f} fy {cam.fy:.1f} px, {cam.distortion.size} distortion coefficients, "
          f"camera at ({c[0]:.2f}, {c[1]:.2f}, {c[2]:.2f}) m; distortion fit residual max {conv.max_residual_px:.3f} "
          f"px, RMS {conv.rms_residual_px:.3f} px; wrote {args.out}")
    return 0


def _scene_pairs(folders: list[str]) -> list:
    from pdnav_core.acf.scenes import annotated_scenes

    return [pair for f in folders for pair in annotated_scenes(Path(f))]


def _train_foot(args: argparse.Namespace) -> int:
    from pdnav_core.tracking.foot_refine import TrainConfig, scene_samples, train

    given = {k: v for k, v in (("epochs", args.epochs), ("seed", args.seed)) if v is not None}
    cfg = TrainConfig(**given)
    crops, targets = scene_samples(_scene_pairs(args.scenes), cfg.jitter, cfg.seed)
    print(f"{len(targets)} training crops (bottom-row offset std {targets.std():.4f} box heights)")
    refiner = train(crops, targets, cfg)
    refiner.header["scenes"] = [Path(f).name for f in args.scenes]
    refiner.save(args.out)
    print(f"wrote {args.out}")
    return 0


def _eval_foot(args: argparse.Namespace) -> int:
    from pdnav_core.tracking.foot_refine import load_foot_refiner, scene_errors

    r = scene_errors(load_foot_refiner(args.foot_model), _scene_pairs(args.scenes), seed=args.seed)
    print(f"{r['boxes']} boxes: bottom-row error std {r['before_std']:.4f} -> {r['after_std']:.4f} box heights "
          f"(mean {r['before_mean']:+.4f} -> {r['after_mean']:+.4f})")
    print(json.dumps({k: round(v, 5) for k, v in r.items()}))
    return 0
