"""``pdnav train verifier``, ``pdnav eval verifier`` and ``pdnav export verifier``: the CNN verifier's commands."""

from __future__ import annotations

import argparse
from dataclasses import asdict
import json
import logging
import platform
import sys
import time
from pathlib import Path
from typing import Any

from pdnav.cli.acf_train import NEG_DIR, POS_DIR, SCENE_DIR
from pdnav.cli.config_args import comma_numbers
from pdnav.cli.options import ACF_MODEL_HELP, add_acf_model, add_verifier_model, shared_default

log = logging.getLogger("pdnav.verifier")

DEFAULT_CACHE = Path("~/.cache/pdnav/verifier").expanduser()
#: Per backbone: (lite0 blocks kept, backbone stages frozen). See README "CNN verifier" for the measurements.
BACKBONE_DEFAULTS = {"lite0": (8, 6), "vgg16": (16, 5)}
#: Training crops that calibrate the int8 export (seeded random sample of the training split).
CALIBRATION_CROPS = 1000
#: The data the fused-mode rule and paper mode's threshold are fitted on, under the shared data folder.
FUSION_SETS = (("datasets", "pennfudan_partial"), ("datasets", "mot15", "ETH-Bahnhof-first11"))
#: Short names for --sequence of `pdnav eval verifier` (under the shared data folder).
SEQUENCE_NAMES = {"pennfudan": ("datasets", "pennfudan_partial"), "eth": FUSION_SETS[1],
                  "stadtmitte": ("datasets", "mot15", "TUD-Stadtmitte"), "campus": ("datasets", "mot15", "TUD-Campus")}
#: The toolbox model whose score scale paper mode's threshold of 40 is on.
PAPER_REFERENCE = ("models", "toolbox", "AcfInriaDetector.mat")


def register(groups: dict[str, argparse._SubParsersAction]) -> None:
    """Add ``pdnav train verifier``, ``pdnav eval verifier`` and ``pdnav export verifier``."""
    p = groups["train"].add_parser(
        "verifier", help="train the CNN verifier (INRIA positives + mined ACF negatives)",
        description="Train the CNN verifier: positives = the INRIA crops, negatives = proposals of an early ACF "
                    "detector on person-free images (cached as a training set); then write the int8 ONNX export "
                    "and fit the fused-mode rule on a MOT sequence. With --refit-fusion, only refit that rule.")
    p.add_argument("--backbone", choices=("lite0", "vgg16"), default="lite0",
                   help="lite0: EfficientNet-Lite0 (fast); vgg16: the paper's VGG-16")
    p.add_argument("--num-blocks", type=int, default=None,
                   help="lite0 only: blocks kept of 16; None = 8, the shipped model (see README for 8 vs 11 vs 16)")
    p.add_argument("--freeze", type=int, default=None,
                   help="backbone stages kept frozen and cached; None = lite0 6 (stem + 5 blocks), vgg16 5 (all conv)")
    p.add_argument("--init-std", type=float, default=0.1,
                   help="vgg16: std of the Gaussian init of the new FC layers (0.1 = variance 0.01, the paper's)")
    p.add_argument("--epochs", type=int, default=10, help="epochs (the paper's 10)")
    p.add_argument("--batch", type=int, default=100, help="minibatch (the paper's 100)")
    p.add_argument("--lr", type=float, default=1e-3, help="SGD learning rate (the paper's 0.001)")
    p.add_argument("--momentum", type=float, default=0.9, help="SGD momentum (the paper's 0.9)")
    p.add_argument("--weight-decay", type=float, default=0.0, help="SGD weight decay")
    p.add_argument("--seed", type=int, default=0, help="seed of sampling, split, init and batches")
    p.add_argument("--train-subset", type=int, default=0,
                   help="train on this many random training samples, 0 = all")
    add_acf_model(p, "ACF model that mines the negatives and that the fused-mode rule is fitted with: 'default' "
                     "(shipped), a pdnav .npz or a toolbox .mat")
    p.add_argument("--mine-trees", type=int, default=32,
                   help="mine with the first N trees of that model, a not fully trained detector; 0 = all")
    p.add_argument("--min-score", type=float, default=-1.0, help="lowest ACF score mined")
    p.add_argument("--per-image", type=int, default=200, help="most negatives per image and per mirror")
    p.add_argument("--num-negatives", type=int, default=12500, help="negatives kept (the paper: 12552)")
    p.add_argument("--positives", choices=("scenes", "crops"), default="scenes",
                   help="scenes: boxed people of --scene-dir with mislocated-box negatives (the shipped recipe); "
                        "crops: the INRIA 96x160 crops of --pos-dir and person-free negatives only")
    p.add_argument("--scene-dir", default=shared_default(*SCENE_DIR),
                   help="full scenes with VOC person boxes (the default is under $PDNAV_SHARED)")
    p.add_argument("--scene-acf-model", default="default",
                   help="scenes: the ACF detector whose mislocated proposals on the scenes become negatives; "
                        "the same choices as --acf-model")
    p.add_argument("--scene-proposals", type=int, default=None,
                   help="scenes: mislocated ACF proposals kept per scene (best scores; each also mirrored); "
                        "None = the shipped recipe's (SceneConfig in pdnav_core/verifier/scene_set.py)")
    p.add_argument("--jitter-negatives", type=int, default=None,
                   help="scenes: mislocated jittered boxes per boxed person (each also mirrored); None = the recipe's")
    p.add_argument("--deform-copies", type=int, default=None,
                   help="scenes: randomly deformed copies of each positive (each also mirrored); None = the recipe's")
    p.add_argument("--min-height", type=float, default=None,
                   help="scenes: smallest boxed person (px) used as a positive; None = the recipe's")
    p.add_argument("--crop-context", type=_context, default=None, metavar="H,W",
                   help="the CNN's crop window as factors of the ACF box's height and width, about its centre "
                        "(stored with the weights); None = the ACF models' padded window, 128/100 x 64/41")
    p.add_argument("--pos-dir", default=shared_default(*POS_DIR),
                   help="crops: positive crops (the default is under $PDNAV_SHARED)")
    p.add_argument("--neg-dir", default=shared_default(*NEG_DIR),
                   help="person-free images (the default is under $PDNAV_SHARED)")
    p.add_argument("--cache", default=str(DEFAULT_CACHE), help="training-set cache folder")
    p.add_argument("--out", default=None, help="checkpoint folder; None = <cache>/runs/<backbone>-<time>")
    p.add_argument("--save", default=None,
                   help="final weights file; None = <out>/verifier.pt (with --refit-fusion: WEIGHTS itself)")
    p.add_argument("--fusion-seq", action="append", default=None,
                   help="MOT sequence or VOC scene folder to fit the fused-mode rule and paper mode's threshold on "
                        "(repeatable); None = Penn-Fudan and ETH-Bahnhof-first11 under $PDNAV_SHARED")
    p.add_argument("--paper-reference", default=shared_default(*PAPER_REFERENCE),
                   help="ACF model whose score scale paper mode's threshold of 40 is on (the paper's: the toolbox "
                        "INRIA model, under $PDNAV_SHARED); the threshold is moved to --acf-model's scale")
    p.add_argument("--no-fusion", action="store_true", help="do not fit the fused-mode rule")
    p.add_argument("--fusion-form", choices=("veto", "two-sided"), default="veto",
                   help="veto: the CNN can only lower ACF scores; two-sided: it can also raise them (see README)")
    p.add_argument("--default-mode", choices=("paper", "fused"), default="fused",
                   help="verifier mode stored as the weights' default (see README for paper vs fused)")
    p.add_argument("--refit-fusion", default=None, metavar="WEIGHTS",
                   help="no training: refit the fused-mode rule of WEIGHTS with --acf-model, write it to --save")
    p.add_argument("--threads", type=int, default=2, help="torch threads")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_train)

    e = groups["eval"].add_parser(
        "verifier", help="accuracy / ROC AUC of verifier weights on a cached validation split",
        description="Accuracy and ROC AUC of verifier weights on the validation split of a cached training set; "
                    "with --sequence instead, how well the ACF score and the CNN logit separate the ACF "
                    "proposals on people from the rest on a MOT sequence.")
    add_verifier_model(e)
    e.add_argument("--trainset", default=None,
                   help="cached training-set folder; None = the one the weights were trained on, under --cache")
    e.add_argument("--cache", default=str(DEFAULT_CACHE), help="training-set cache")
    e.add_argument("--threads", type=int, default=2, help="torch threads")
    e.add_argument("--backend", choices=("torch", "int8"), default="torch",
                   help="torch: the .pt network; int8: its .int8.onnx export")
    e.add_argument("--sequence", default=None, metavar="SEQ",
                   help="instead: ROC AUC of the ACF score and of the CNN logit among the ACF proposals of SEQ "
                        "(pedestrian = IoU >= 0.5 with a ground-truth person): a MOT sequence, a folder of scenes "
                        "with VOC boxes (only proposals touching a box count) or one of "
                        + ", ".join(SEQUENCE_NAMES) + " (under $PDNAV_SHARED)")
    add_acf_model(e, "with --sequence: the " + ACF_MODEL_HELP)
    e.set_defaults(func=cmd_eval)

    x = groups["export"].add_parser(
        "verifier", help="write the int8 ONNX export next to verifier weights",
        description="Write the int8 ONNX export (static quantisation) next to verifier weights, calibrated on "
                    "random crops of a cached training set.")
    add_verifier_model(x)
    x.add_argument("--trainset", default=None,
                   help="cached training set whose crops calibrate the quantisation; None = the weights' own")
    x.add_argument("--cache", default=str(DEFAULT_CACHE), help="training-set cache")
    x.add_argument("--calibration-crops", type=int, default=CALIBRATION_CROPS,
                   help="training crops that calibrate the quantisation")
    x.set_defaults(func=cmd_export)


def _context(text: str) -> tuple[float, float]:
    """``--crop-context H,W``: two positive factors."""
    values = comma_numbers(text)
    if len(values) != 2 or not (values[0] > 0 and values[1] > 0):
        raise argparse.ArgumentTypeError(f"expected H,W (two positive factors), got {text!r}")
    return values[0], values[1]


def cmd_train(args: argparse.Namespace) -> int:
    import numpy as np
    import torch
    from tqdm import tqdm

    from pdnav_core.acf.detector import detector_sha256
    from pdnav_core.verifier.network import NetConfig, save_checkpoint
    from pdnav_core.verifier.train import TrainConfig, evaluate, train_verifier

    torch.set_num_threads(args.threads)
    if args.refit_fusion:
        return _refit_fusion(args)
    t_start = time.perf_counter()
    blocks, freeze = BACKBONE_DEFAULTS[args.backbone]
    net_cfg = NetConfig(backbone=args.backbone, num_blocks=args.num_blocks or blocks, init_std=args.init_std)
    cfg = TrainConfig(epochs=args.epochs, batch=args.batch, lr=args.lr, momentum=args.momentum,
                      weight_decay=args.weight_decay, freeze=freeze if args.freeze is None else args.freeze,
                      seed=args.seed, train_subset=args.train_subset)
    neg_dir = Path(args.neg_dir)
    cache = Path(args.cache).expanduser()
    t0 = time.perf_counter()
    data, det_desc = _training_set(args, cache)
    t_data = time.perf_counter() - t0
    c = data.manifest["counts"]
    log.info("training set %s: %d positives, %d negatives (%d proposals found), train %d / val %d (%.1f s)",
             data.manifest["key"], c["positives"], c["negatives"], c["negative_proposals_found"], c["train"],
             c["val"], t_data)
    out = Path(args.out) if args.out else cache / "runs" / f"{args.backbone}-{time.strftime('%Y%m%d-%H%M%S')}"
    out.mkdir(parents=True, exist_ok=True)
    meta: dict[str, Any] = {"trainset_key": data.manifest["key"], "trainset_counts": c, "positives": args.positives,
                            "context": _trainset_context(data.manifest),
                            "mining_detector": det_desc, "command": " ".join(["pdnav"] + sys.argv[1:])}
    t0 = time.perf_counter()
    net, history = train_verifier(data, net_cfg, cfg, out, meta, progress=not args.no_progress)
    t_train = time.perf_counter() - t0
    best = max(history, key=lambda r: r["auc"])
    meta.update(train_config=asdict(cfg), history=history, best_epoch=best["epoch"],
                val_accuracy=best["accuracy"], val_auc=best["auc"], train_s=round(t_train, 1),
                trainset_s=round(t_data, 1), torch=str(torch.__version__), machine=platform.processor() or platform.machine())
    save = Path(args.save) if args.save else out / "verifier.pt"
    onnx_file = _export(net, data, save, CALIBRATION_CROPS, args.seed)
    if not args.no_fusion:
        meta["fusion"] = _fit_fusion(args, net, onnx_file, data.manifest, neg_dir)
        meta["paper_threshold"] = _paper_threshold(args)
        meta["fusion_acf_sha256"] = detector_sha256(args.acf_model)
    meta["default_mode"] = args.default_mode if meta.get("fusion") else "paper"
    save_checkpoint(save, net, meta)
    record = dict(meta)
    record.update(weights=str(save), int8=str(onnx_file), total_s=round(time.perf_counter() - t_start, 1), manifest=data.manifest)
    _log_path(save).write_text(json.dumps(record, indent=2, default=str))
    final = evaluate(_val_logits(net, data), data.split(val=True)[1])
    print(f"verifier {args.backbone}: best epoch {best['epoch']}, val accuracy {final['accuracy']:.4f}, "
          f"AUC {final['auc']:.4f}, training {t_train:.0f} s; weights {save}")
    print(json.dumps({"backbone": args.backbone, "val_accuracy": final["accuracy"], "val_auc": final["auc"],
                      "train_s": round(t_train, 1), "weights": str(save)}))
    return 0


def _training_set(args: argparse.Namespace, cache: Path) -> tuple[Any, Any]:
    """The cached (or newly built) training set of ``--positives`` and a description of its mining detector(s)."""
    from tqdm import tqdm

    from pdnav_core.io.frames import images_under
    from pdnav_core.verifier.dataset import BuildConfig, build_training_set, early_acf_detector
    from pdnav_core.verifier.scene_set import SceneConfig, build_scene_training_set, full_detector

    neg_dir = Path(args.neg_dir)
    build = BuildConfig(seed=args.seed, num_negatives=args.num_negatives, per_image=args.per_image,
                        min_score=args.min_score, **({"context": args.crop_context} if args.crop_context else {}))
    detector, det_sha, det_desc = early_acf_detector(args.acf_model, args.mine_trees)
    if args.positives == "crops":
        with tqdm(total=len(images_under(neg_dir)), desc="mining negatives", disable=args.no_progress,
                  leave=False) as bar:
            data = build_training_set(Path(args.pos_dir), neg_dir, detector, det_sha, build, cache, det_desc,
                                      progress=bar.update)
        return data, det_desc
    given = {k: getattr(args, k) for k in ("min_height", "deform_copies", "scene_proposals", "jitter_negatives")}
    cfg = SceneConfig(free=build, **{k: v for k, v in given.items() if v is not None})
    scene_det, scene_sha, scene_desc = full_detector(args.scene_acf_model)
    scene_dir = Path(args.scene_dir)
    total = len(images_under(neg_dir)) + len(images_under(scene_dir)) // 2
    with tqdm(total=total, desc="scenes and negatives", disable=args.no_progress, leave=False) as bar:
        data = build_scene_training_set(scene_dir, neg_dir, detector, scene_det, (det_sha, scene_sha), cfg, cache,
                                        (det_desc, scene_desc), progress=bar.update)
    return data, {"person_free": det_desc, "scenes": scene_desc}


def _fit_fusion(args: argparse.Namespace, net: Any, int8_file: Path, manifest: dict[str, Any],
                neg_dir: Path) -> dict[str, Any]:
    """Fit the fused-mode rule with the full ACF model (the one ``pdnav detect`` uses) on the fitting sequence
    and the validation split's person-free images, on the logits of the int8 export that inference runs."""
    from pdnav_core.verifier.calibrate import fit_fusion_on_sequences
    from pdnav_core.verifier.runtime import OnnxRunner
    from pdnav_core.verifier.scene_set import full_detector
    from pdnav_core.verifier.verifier import Verifier

    full_acf = full_detector(args.acf_model)[0]
    images = [neg_dir / name for name in manifest.get("val_negative_images", [])]
    verifier = Verifier(net, {"context": _trainset_context(manifest)}, runner=OnnxRunner(int8_file, threads=args.threads))
    rule = fit_fusion_on_sequences(full_acf, verifier.logits, _fusion_sets(args), images,
                                   veto=args.fusion_form == "veto")
    log.info("fusion rule (fitted on %s, %d pos / %d neg, leave-one-out log-loss ACF %.4f / ACF+CNN %.4f): "
             "fused = acf + %.3f * %s", rule.source, rule.n_pos, rule.n_neg, *(rule.loo_logloss or (0, 0)),
             rule.cnn_weight, "min(logit, 0)" if rule.veto else "logit")
    return rule.to_dict()


def _trainset_context(manifest: dict[str, Any]) -> list[float]:
    """The crop context a cached training set was cut with (the scene recipe keeps it in its ``free`` part)."""
    config = manifest["config"]
    return list(config.get("free", config)["context"])


def _fusion_sets(args: argparse.Namespace) -> list[Path]:
    return [Path(p) for p in (args.fusion_seq or [shared_default(*parts) for parts in FUSION_SETS])]


def _paper_threshold(args: argparse.Namespace) -> dict[str, Any]:
    """Paper mode's threshold on --acf-model's scale: the one that keeps the share of matched proposals (people
    >= 100 px, the toolbox model's smallest) that a score of 40 keeps with the reference model, on the fitting data."""
    from pdnav_core.acf import load_detector
    from pdnav_core.verifier.calibrate import equivalent_threshold, matched_scores
    from pdnav_core.verifier.verifier import PAPER_THRESHOLD

    sets = _fusion_sets(args)
    ref = matched_scores(load_detector(args.paper_reference), sets, 100.0)
    own = matched_scores(load_detector(args.acf_model), sets, 100.0)
    value, share = equivalent_threshold(ref, own, PAPER_THRESHOLD)
    log.info("paper-mode threshold: %.2f on %s keeps %.1f%% of the matched proposals, as %.0f on %s",
             value, args.acf_model, 100 * share, PAPER_THRESHOLD, args.paper_reference)
    return {"value": value, "reference": str(args.paper_reference), "reference_threshold": PAPER_THRESHOLD,
            "kept_share": share, "matched": [int(len(ref)), int(len(own))], "acf_model": str(args.acf_model),
            "source": " + ".join(p.name for p in sets)}


def _refit_fusion(args: argparse.Namespace) -> int:
    from pdnav_core.acf.detector import detector_sha256
    from pdnav_core.verifier.dataset import load_cached
    from pdnav_core.verifier.network import load_checkpoint, save_checkpoint

    src = Path(args.refit_fusion)
    net, meta = load_checkpoint(src)
    data = load_cached(Path(args.cache).expanduser() / meta["trainset_key"])
    neg_dir = Path(args.neg_dir)
    save = Path(args.save) if args.save else src
    onnx_file = _export(net, data, save, CALIBRATION_CROPS, args.seed)  # (re)made: the fit uses its logits
    meta["fusion"] = _fit_fusion(args, net, onnx_file, data.manifest, neg_dir)
    meta["paper_threshold"] = _paper_threshold(args)
    meta["fusion_acf_model"] = str(args.acf_model)
    meta["fusion_acf_sha256"] = detector_sha256(args.acf_model)
    meta["default_mode"] = args.default_mode
    save_checkpoint(save, net, meta)
    src_log = _log_path(src)
    record = json.loads(src_log.read_text()) if src_log.is_file() else {}
    record.update(fusion=meta["fusion"], paper_threshold=meta["paper_threshold"], fusion_acf_model=meta["fusion_acf_model"],
                  fusion_acf_sha256=meta["fusion_acf_sha256"], default_mode=args.default_mode,
                  weights=str(save), int8=str(onnx_file), refit_command=" ".join(["pdnav"] + sys.argv[1:]))
    _log_path(save).write_text(json.dumps(record, indent=2, default=str))
    print(json.dumps({"weights": str(save), "fusion": meta["fusion"]}))
    return 0


def _log_path(weights: Path) -> Path:
    """The training record next to weights: ``v.pt`` -> ``v_train.log.json``."""
    return weights.with_name(weights.stem + "_train.log.json")


def _export(net: Any, data: Any, weights: Path, n: int, seed: int = 0) -> Path:
    """The int8 export of ``net`` next to ``weights``, calibrated on ``n`` random training-split crops."""
    import numpy as np

    from pdnav_core.verifier.runtime import export_int8, int8_path

    x_tr, _ = data.split(val=False)
    pick = np.sort(np.random.default_rng(seed).choice(len(x_tr), min(n, len(x_tr)), replace=False))
    out = export_int8(net, x_tr[pick], int8_path(weights))
    log.info("int8 export %s (calibrated on %d training crops)", out, len(pick))
    return out


def _model_trainset(args: argparse.Namespace, meta: dict[str, Any]) -> Any:
    from pdnav_core.errors import InputError
    from pdnav_core.verifier.dataset import load_cached

    if args.trainset:
        return load_cached(Path(args.trainset))
    if meta.get("trainset_key"):
        return load_cached(Path(args.cache).expanduser() / meta["trainset_key"])
    raise InputError("the model names no training set; pass --trainset FOLDER")


def cmd_export(args: argparse.Namespace) -> int:
    from pdnav_core.verifier.network import load_checkpoint
    from pdnav_core.verifier.verifier import resolve_weights

    weights = resolve_weights(args.verifier_model)
    net, meta = load_checkpoint(weights)
    out = _export(net, _model_trainset(args, meta), weights, args.calibration_crops)
    print(json.dumps({"weights": str(weights), "int8": str(out), "bytes": out.stat().st_size}))
    return 0


def _val_logits(net: Any, data: Any) -> Any:
    from pdnav_core.verifier.train import batched_features, batched_logits

    x_va, _ = data.split(val=True)
    return batched_logits(net, batched_features(net, x_va, 0), 0)


def cmd_eval(args: argparse.Namespace) -> int:
    import numpy as np
    import torch

    from pdnav_core.verifier.network import load_checkpoint
    from pdnav_core.verifier.runtime import OnnxRunner, int8_path
    from pdnav_core.verifier.train import evaluate
    from pdnav_core.verifier.verifier import resolve_weights

    torch.set_num_threads(args.threads)
    if args.sequence:
        return _eval_on_sequence(args)
    weights = resolve_weights(args.verifier_model)
    net, meta = load_checkpoint(weights)
    data = _model_trainset(args, meta)
    t0 = time.perf_counter()
    if args.backend == "int8":
        x_va = data.split(val=True)[0]
        runner = OnnxRunner(int8_path(weights), threads=args.threads)
        logits = np.concatenate([runner(x_va[i:i + 100].transpose(0, 3, 1, 2)) for i in range(0, len(x_va), 100)])
    else:
        logits = _val_logits(net, data)
    ms = (time.perf_counter() - t0) * 1000 / max(len(logits), 1)
    res = evaluate(logits, data.split(val=True)[1])
    res.update(samples=len(logits), ms_per_crop=round(ms, 3), backbone=net.config.backbone,
               trainset=data.manifest.get("key", ""), backend=args.backend)
    print(json.dumps(res))
    return 0


def _eval_on_sequence(args: argparse.Namespace) -> int:
    """How well each score separates well-placed proposals from the rest on a real sequence."""
    from pdnav_core.acf import load_detector
    from pdnav_core.verifier.calibrate import labelled_proposals
    from pdnav_core.verifier.train import roc_auc
    from pdnav_core.verifier.verifier import load_verifier

    seq = Path(shared_default(*SEQUENCE_NAMES[args.sequence])) if args.sequence in SEQUENCE_NAMES else Path(args.sequence)
    verifier = load_verifier(args.verifier_model, mode="paper", backend=args.backend)
    acf, logits, labels = labelled_proposals(load_detector(args.acf_model), verifier.logits, seq)
    res = {"sequence": str(seq), "proposals": int(len(labels)), "pedestrians": int(labels.sum()),
           "auc_acf_score": roc_auc(acf, labels), "auc_cnn_logit": roc_auc(logits, labels), "backend": verifier.backend}
    print(json.dumps(res))
    return 0
