"""``pdnav train acf`` (train the ACF pedestrian detector, by default with the shipped model's recipe, and save it)
and ``pdnav train acf-modify`` (a copy of a model with changed detection options)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from pdnav.cli.options import shared_default

if TYPE_CHECKING:
    from pdnav_core.acf.train import TrainConfig

#: Where the training images are under the shared data folder.
POS_DIR = ("datasets", "inria", "train_pos_96x160")
NEG_DIR = ("datasets", "negatives")
SCENE_DIR = ("datasets", "inria", "train_pos_full")


def register(groups: dict[str, argparse._SubParsersAction]) -> None:
    """Add ``pdnav train acf`` and ``pdnav train acf-modify``."""
    p = groups["train"].add_parser(
        "acf",
        help="train an ACF detector (4 boosting stages with hard-negative mining)",
        description=(
            "Train an ACF pedestrian detector as the toolbox's acfDemoInria does: positives = the INRIA 96x160 "
            "crops (mirrors included), negatives = person-free images, stages of 32/128/512/2048 depth-2 trees "
            "with hard-negative mining between stages. The defaults are the recipe of the shipped model "
            "(pdnav_core/models/acf_default.npz, the 100-px model); the default detector's 50-px model "
            "(acf_small.npz) is --model-ds 50,20.5 --model-ds-pad 64,32 --max-depth 3 --ldcf 3,4 --no-ldcf-halve, "
            "then `pdnav train acf-pair-offset`; the toolbox's own settings are --n-neg 5000 --n-acc-neg 10000 "
            "--neg-scales 1 --no-neg-flip --no-part-negatives --no-big-negatives. The channel and tree options "
            "of the toolbox's Caltech models are available (--shrink 2 --soft-bin 1 --color-smooth 0 "
            "--max-depth 5 --real-boost, plus --ldcf 5,4 for LDCF). Writes the model (native npz) and its log "
            "PATH-stem_train.log."
        ),
    )
    p.add_argument("--out", default="acf_model.npz", help="output model path")
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.add_argument("--n-oct-up", type=int, default=0, help="upsampled pyramid octaves stored in the model")
    p.add_argument("--n-weak", default="32,128,512,2048", help="trees per stage")
    p.add_argument("--n-neg", type=int, default=10000, help="negatives sampled per stage")
    p.add_argument("--n-acc-neg", type=int, default=20000, help="most negatives kept")
    p.add_argument("--n-per-neg", type=int, default=25, help="windows per negative image")
    p.add_argument("--pos-dy", type=float, default=None,
                   help="person centre offset (px) from the INRIA crop centre; None = the measured offset "
                        "(pdnav_core.acf.windows.INRIA_CROP_DY)")
    p.add_argument("--pos-n-trn", type=int, default=1,
                   help="positive jitter: translations per axis (toolbox pJitter.nTrn; 1 = none)")
    p.add_argument("--pos-m-trn", type=float, default=0.0,
                   help="positive jitter: largest translation in crop pixels (pJitter.mTrn)")
    p.add_argument("--part-negatives", action=argparse.BooleanOptionalAction, default=True,
                   help="add head/torso and leg windows (IoU 0.49 with the person) of every crop as negatives")
    p.add_argument("--big-negatives", action=argparse.BooleanOptionalAction, default=True,
                   help="add the window of a box 1.45x the person (IoU 0.48) of every crop as a negative")
    p.add_argument("--neg-flip", action=argparse.BooleanOptionalAction, default=True,
                   help="also mine the mirrored negative images")
    p.add_argument("--neg-scales", default="1,1.5", help="negative images resized by these factors")
    p.add_argument("--shrink", type=int, choices=(2, 4), default=4,
                   help="channel cell size in pixels, also the histogram bin size (Caltech models: 2)")
    p.add_argument("--soft-bin", type=int, choices=(0, 1), default=0,
                   help="pGradHist.softBin: 1 = bilinear spatial histogram binning (Caltech models: 1)")
    p.add_argument("--color-smooth", type=float, default=1.0,
                   help="pColor.smooth: convTri radius on LUV before the gradients (Caltech models: 0)")
    p.add_argument("--max-depth", type=int, default=2,
                   help="tree depth; 2 gives complete trees, deeper ones variable shapes (Caltech models: 5)")
    p.add_argument("--real-boost", action="store_true",
                   help="real AdaBoost (leaves output half log-odds) instead of discrete (Caltech models use it)")
    p.add_argument("--ldcf", default=None, metavar="W,N",
                   help="LDCF: learn N decorrelating WxW filters per channel from the positives (paper: 5,4; "
                        "needs --shrink 2 unless --no-ldcf-halve); None = plain ACF")
    p.add_argument("--ldcf-halve", action=argparse.BooleanOptionalAction, default=True,
                   help="LDCF: halve the filtered channels as the toolbox does (cascade cells of 2x the shrink); "
                        "--no-ldcf-halve scans them at the shrink, so a shrink-4 model shares a plain "
                        "model's pyramid (the default detector's pair)")
    p.add_argument("--model-ds", default="100,41", metavar="H,W",
                   help="object size in the window (toolbox modelDs); the default detector's small model: 50,20.5")
    p.add_argument("--model-ds-pad", default="128,64", metavar="H,W",
                   help="scanned window (toolbox modelDsPad); the default detector's small model: 64,32")
    p.add_argument("--scene-positives", action=argparse.BooleanOptionalAction, default=False,
                   help="add every boxed, untruncated person of the --scene-dir scenes (>= --scene-min-height px, "
                        "at its real size) and its mirror as positives")
    p.add_argument("--scene-negatives", action=argparse.BooleanOptionalAction, default=False,
                   help="from stage 1 on, add the detector's mislocated boxes on the scenes' boxed people "
                        "(IoU 0.1-0.45) as hard negatives")
    p.add_argument("--scene-min-height", type=float, default=50.0, help="smallest scene person used as a positive (px)")
    p.add_argument("--scene-dir", default=shared_default(*SCENE_DIR),
                   help="full scenes with Pascal VOC person boxes (the default is under $PDNAV_SHARED)")
    p.add_argument("--pos-dir", default=shared_default(*POS_DIR),
                   help="INRIA 96x160 crops (the default is under $PDNAV_SHARED)")
    p.add_argument("--neg-dir", default=shared_default(*NEG_DIR),
                   help="negative images (the default is under $PDNAV_SHARED)")
    p.set_defaults(func=_run)

    m = groups["train"].add_parser(
        "acf-modify",
        help="copy an ACF model with changed detection options (toolbox acfModify), e.g. small-people mode",
        description="Write a copy of an ACF model (default, .npz or toolbox .mat) as native .npz with changed "
                    "detection options; the trees are unchanged. --n-oct-up 1 adds one upsampled pyramid octave, "
                    "so the 100-px model also finds people down to ~50 px (about 3x slower).",
    )
    m.add_argument("acf_model", metavar="ACF_MODEL",
                   help="one ACF model: 'default' or 'large' (the shipped 100-px model), 'small' (the shipped 50-px "
                        "model), a pdnav .npz or a toolbox .mat")
    m.add_argument("--out", required=True, help="output .npz")
    m.add_argument("--n-oct-up", type=int, default=None,
                   help="upsampled pyramid octaves (toolbox nOctUp); None = the model's")
    m.add_argument("--casc-thr", type=float, default=None,
                   help="soft-cascade rejection threshold (cascThr); None = the model's")
    m.set_defaults(func=_modify)

    c = groups["train"].add_parser(
        "acf-pair-offset",
        help="calibrate a small (50-px) ACF model's scores against the large one it is paired with",
        description="Shift a small model's scores by the offset that gives the pair (the default detector's design: "
                    "large model on every level, small model on the levels above scale 0.5, one NMS) its lowest "
                    "reasonable LAMR on the annotated INRIA training scenes resized by --scene-scale (not an "
                    "evaluation set), and write the calibrated copy (same cascade decisions).",
    )
    c.add_argument("small", metavar="SMALL", help="the small model (.npz) to calibrate")
    c.add_argument("--large", default="large", help="the large model it is paired with: 'large' (shipped) or a .npz")
    c.add_argument("--out", required=True, help="output .npz (the calibrated small model)")
    c.add_argument("--scene-scale", type=float, default=0.35,
                   help="resize factor of the scenes (0.35 puts most of their people at 50-130 px)")
    c.add_argument("--offsets", default="-20,30,2.5", metavar="LO,HI,STEP", help="offset grid searched")
    c.add_argument("--scene-dir", default=shared_default(*SCENE_DIR),
                   help="full scenes with Pascal VOC person boxes (the default is under $PDNAV_SHARED)")
    c.set_defaults(func=_pair_offset)


def log_path_for(model_path: Path) -> Path:
    """The training log written next to a model: ``x.npz`` -> ``x_train.log``."""
    return model_path.with_name(model_path.stem + "_train.log")


def train_config(args: argparse.Namespace) -> TrainConfig:
    """The :class:`pdnav_core.acf.train.TrainConfig` of parsed ``pdnav train acf`` arguments."""
    from pdnav_core.acf.boost import TreeParams
    from pdnav_core.acf.train import TrainConfig
    from pdnav_core.errors import ConfigError

    try:
        n_weak = tuple(int(v) for v in args.n_weak.split(","))
        neg_scales = tuple(float(v) for v in args.neg_scales.split(","))
        ldcf = None if args.ldcf is None else tuple(int(v) for v in args.ldcf.split(","))
        tree = TreeParams(max_depth=args.max_depth)
        model_ds = tuple(float(v) for v in args.model_ds.split(","))
        model_ds_pad = tuple(int(v) for v in args.model_ds_pad.split(","))
    except ValueError:
        raise ConfigError(f"--n-weak / --neg-scales / --ldcf / --model-ds / --model-ds-pad must be comma-separated "
                          f"numbers and --max-depth in 1..16, got {args.n_weak!r} / {args.neg_scales!r} / "
                          f"{args.ldcf!r} / {args.model_ds!r} / {args.model_ds_pad!r} / {args.max_depth}") from None
    if ldcf is not None and len(ldcf) != 2:
        raise ConfigError(f"--ldcf must be W,N (filter width and count), got {args.ldcf!r}")
    if len(model_ds) != 2 or len(model_ds_pad) != 2:
        raise ConfigError(f"--model-ds and --model-ds-pad must be H,W, got {args.model_ds!r}, {args.model_ds_pad!r}")
    extra = {} if args.pos_dy is None else {"pos_dy": args.pos_dy}
    return TrainConfig(**extra, pos_dir=args.pos_dir, neg_dir=args.neg_dir, seed=args.seed, n_weak=n_weak,
                       n_neg=args.n_neg, n_acc_neg=args.n_acc_neg, n_per_neg=args.n_per_neg,
                       n_oct_up=args.n_oct_up, pos_n_trn=args.pos_n_trn,
                       pos_m_trn=args.pos_m_trn, part_negatives=args.part_negatives,
                       big_negatives=args.big_negatives, neg_flip=args.neg_flip, neg_scales=neg_scales,
                       shrink=args.shrink, soft_bin=args.soft_bin, color_smooth=args.color_smooth,
                       discrete=not args.real_boost, ldcf=ldcf, ldcf_halve=args.ldcf_halve, tree=tree,
                       model_ds=model_ds,
                       model_ds_pad=model_ds_pad, scene_dir=args.scene_dir, scene_positives=args.scene_positives,
                       scene_negatives=args.scene_negatives, scene_min_height=args.scene_min_height)


def _run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from pdnav_core.acf.model import save_model
    from pdnav_core.acf.train import TrainLog, train_acf

    log = TrainLog(echo=tqdm.write)
    model = train_acf(train_config(args), log)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    save_model(out, model)
    log(f"saved {out}")
    log_path_for(out).write_text(log.text())
    print(f"model: {out}\nlog: {log_path_for(out)}")
    return 0


def _modify(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from pdnav_core.acf.detector import load_model_any
    from pdnav_core.acf.model import save_model
    from pdnav_core.eval.small_people import with_n_oct_up

    model = load_model_any(args.acf_model)
    if args.n_oct_up is not None:
        model = with_n_oct_up(model, args.n_oct_up)
    if args.casc_thr is not None:
        model = replace(model, opts=replace(model.opts, casc_thr=float(args.casc_thr)))
    model.info = {**model.info, "modified_from": str(args.acf_model)}
    save_model(args.out, model)
    print(f"wrote {args.out} (n_oct_up {model.opts.pyramid.n_oct_up}, casc_thr {model.opts.casc_thr})")
    return 0


def _pair_offset(args: argparse.Namespace) -> int:
    import numpy as np

    from pdnav_core.acf.calibrate import calibration_frames, fit_offset, with_score_offset
    from pdnav_core.acf.detector import detector_sha256, load_model_any
    from pdnav_core.acf.model import save_model
    from pdnav_core.acf.pair import AcfPairDetector
    from pdnav_core.acf.scenes import annotated_scenes
    from pdnav_core.errors import ConfigError

    try:
        lo, hi, step = (float(v) for v in args.offsets.split(","))
    except ValueError:
        raise ConfigError(f"--offsets must be LO,HI,STEP, got {args.offsets!r}") from None
    if step <= 0 or hi < lo or not 0 < args.scene_scale <= 1:
        raise ConfigError(f"--offsets needs STEP > 0 and HI >= LO, --scene-scale a factor in (0, 1]; got "
                          f"{args.offsets!r}, {args.scene_scale}")
    small = load_model_any(args.small)
    pair = AcfPairDetector(load_model_any(args.large), small)
    scenes = annotated_scenes(Path(args.scene_dir))
    best, table = fit_offset(pair, calibration_frames(scenes, args.scene_scale), np.arange(lo, hi + step / 2, step))
    for c, lamr in table:
        print(f"offset {c:+7.2f}: reasonable LAMR {100 * lamr:6.2f}%{'  <- best' if c == best else ''}")
    out = with_score_offset(small, best)
    out.info = {**out.info, "score_offset_fit": {"scenes": str(args.scene_dir), "n_scenes": len(scenes),
                                                 "scene_scale": args.scene_scale, "offsets": args.offsets,
                                                 "large": str(args.large),
                                                 "large_sha256": detector_sha256(args.large)}}
    save_model(args.out, out)
    print(f"wrote {args.out} (scores {best:+.2f})")
    return 0
