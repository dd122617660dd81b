"""The verifier's training set (the paper's Sec. III-A recipe), built once and cached to disk.

* Positives: the INRIA 96x160 training crops. Each holds the person's 64x128 window with a 16-px margin; the
  folder already contains every crop's mirror image (the paper's horizontal flips), so no extra flip is made.
  Each window is used as is and once more with every edge moved by a random 0..``deform`` px, inward or outward
  (the paper's random deformations): 2416 crops -> 4832 positives.
* Negatives: "hard" proposals of an ACF detector on the person-free photos (and their mirror images), at a low
  score threshold, at most ``per_image`` per image, randomly thinned to ``num_negatives``. The paper used a not
  fully trained detector for more varied negatives; any ACF model can be given.
* Split: 90/10 train/validation by *group*, so a window, its mirror and its deformed copies (or all proposals of
  one photo) never sit on both sides, which would make the validation accuracy optimistic.

The cache (``<cache>/<key>/data.npz`` + ``manifest.json``) is keyed by everything that changes the result: the
source file lists, the seed, the parameters, the detector model's sha256 and ``TRAINSET_VERSION`` (the crop code).
"""

from __future__ import annotations

import hashlib
import json
import logging
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Protocol

import cv2
import numpy as np

from pdnav_core.errors import DataNotFoundError, InputError, ModelFormatError
from pdnav_core.io.digest import file_sha256
from pdnav_core.io.frames import images_under
from pdnav_core.verifier.crops import DEFAULT_CONTEXT, crop_proposals, crop_windows

log = logging.getLogger(__name__)

TRAINSET_FORMAT = "pdnav-verifier-trainset"
TRAINSET_VERSION = 2  # 2: crops resampled by the halving pyramid (crops.py)
#: The person window inside an INRIA 96x160 crop: x0, y0, w, h (16-px margin around 64x128).
INRIA_WINDOW = (16, 16, 64, 128)


class Detector(Protocol):
    def detect(self, rgb: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class BuildConfig:
    """Parameters of the training set; every field is part of the cache key."""

    seed: int = 0
    deform: int = 5  # max px each window edge moves in the deformed copy of a positive
    num_negatives: int = 12500
    per_image: int = 200  # most proposals kept per negative image (and again per mirror image)
    min_score: float = -1.0  # proposals scoring below this are not used (ACF cascThr is -1)
    val_fraction: float = 0.1
    size: int = 64
    context: tuple[float, float] = DEFAULT_CONTEXT


@dataclass
class TrainingSet:
    """Crops (n, size, size, 3) uint8 RGB, labels (n,) uint8 (1 = pedestrian), is_val (n,) bool, and the manifest."""

    crops: np.ndarray
    labels: np.ndarray
    is_val: np.ndarray
    manifest: dict[str, Any] = field(default_factory=dict)

    def split(self, val: bool) -> tuple[np.ndarray, np.ndarray]:
        m = self.is_val if val else ~self.is_val
        return self.crops[m], self.labels[m]


def read_rgb(path: Path) -> np.ndarray:
    """An image file as HxWx3 uint8 RGB; DataNotFoundError naming the file if it cannot be decoded."""
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise DataNotFoundError(f"cannot read image {path}")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def inria_group(name: str) -> str:
    """Group id of an INRIA crop: the window and its mirror (letters a/b, c/d, ...) share one."""
    m = re.fullmatch(r"(.*?)([a-z])", Path(name).stem)
    if not m:
        return Path(name).stem
    return f"{m.group(1)}#{(ord(m.group(2)) - ord('a')) // 2}"


def positive_crops(files: list[Path], cfg: BuildConfig, rng: np.random.Generator) -> tuple[np.ndarray, list[str]]:
    """Each crop's person window, then a deformed copy; returns crops and their group ids."""
    x0, y0, w, h = INRIA_WINDOW
    crops, groups = [], []
    for path in files:
        img = read_rgb(path)
        if img.shape[0] < y0 + h or img.shape[1] < x0 + w:
            raise InputError(f"{path}: {img.shape[1]}x{img.shape[0]} is smaller than a 96x160 INRIA crop")
        d = rng.integers(-cfg.deform, cfg.deform + 1, size=4)  # left, top, right, bottom edge shifts
        windows = np.array([[x0, y0, w, h], [x0 + d[0], y0 + d[1], w - d[0] + d[2], h - d[1] + d[3]]], float)
        crops.append(crop_windows(img, windows, cfg.size))
        groups += [inria_group(path.name)] * 2
    return np.concatenate(crops), groups


def mine_negatives(
    detector: Detector, files: list[Path], cfg: BuildConfig, rng: np.random.Generator,
    progress: Callable[[int], None] | None = None,
) -> tuple[np.ndarray, np.ndarray, list[str], int]:
    """ACF proposals on person-free images and their mirrors; returns crops, ACF scores, groups and the number
    of proposals found before thinning."""
    crops, scores, groups = [], [], []
    found = 0
    for path in files:
        img = read_rgb(path)
        for view in (img, np.ascontiguousarray(img[:, ::-1])):
            det = np.asarray(detector.detect(view), dtype=np.float64).reshape(-1, 5)
            det = det[det[:, 4] >= cfg.min_score]
            found += len(det)
            det = det[np.argsort(-det[:, 4], kind="stable")[: cfg.per_image]]
            if len(det):
                crops.append(crop_proposals(view, det, cfg.size, cfg.context))
                scores.append(det[:, 4])
                groups += [path.name] * len(det)
        if progress:
            progress(1)
    if not crops:
        raise InputError("the detector found no proposal on any negative image (lower min_score?)")
    all_crops, all_scores = np.concatenate(crops), np.concatenate(scores)
    if len(all_crops) > cfg.num_negatives:
        keep = np.sort(rng.choice(len(all_crops), cfg.num_negatives, replace=False))
        all_crops, all_scores = all_crops[keep], all_scores[keep]
        groups = [groups[i] for i in keep]
    return all_crops, all_scores, groups, found


def group_split(groups: list[str], fraction: float, rng: np.random.Generator) -> np.ndarray:
    """is_val mask: a random ``fraction`` of the distinct groups (at least one) goes to validation."""
    uniq = sorted(set(groups))
    n_val = max(1, int(round(fraction * len(uniq))))
    val = set(rng.choice(uniq, n_val, replace=False).tolist()) if len(uniq) > 1 else set()
    return np.array([g in val for g in groups], dtype=bool)


def listing_digest(files: list[Path], root: Path) -> str:
    """Digest of relative names and sizes (cheap; changes when the folder's content list changes)."""
    h = hashlib.sha256()
    for p in files:
        h.update(f"{p.relative_to(root)}\t{p.stat().st_size}\n".encode())
    return h.hexdigest()


def cache_key(pos_dir: Path, neg_dir: Path, cfg: BuildConfig, detector_sha: str) -> tuple[str, dict[str, Any]]:
    """Cache key (16 hex) and the description it hashes."""
    desc = {
        "format": TRAINSET_FORMAT, "version": TRAINSET_VERSION, "config": asdict(cfg),
        "positives": {"source": str(pos_dir), "listing": listing_digest(images_under(pos_dir), pos_dir)},
        "negatives": {"source": str(neg_dir), "listing": listing_digest(images_under(neg_dir), neg_dir)},
        "detector_sha256": detector_sha,
    }
    return hashlib.sha256(json.dumps(desc, sort_keys=True).encode()).hexdigest()[:16], desc


def load_cached(folder: Path) -> TrainingSet:
    """Read a cached training set; ModelFormatError if it is damaged."""
    try:
        manifest = json.loads((folder / "manifest.json").read_text())
        with np.load(folder / "data.npz") as z:
            data = TrainingSet(z["crops"], z["labels"], z["is_val"].astype(bool), manifest)
    except (OSError, ValueError, KeyError) as exc:
        raise ModelFormatError(f"damaged verifier training-set cache {folder}: {exc}") from exc
    if manifest.get("format") != TRAINSET_FORMAT or len(data.crops) != manifest.get("counts", {}).get("total"):
        raise ModelFormatError(f"verifier training-set cache {folder} does not match its manifest")
    return data


def build_training_set(
    pos_dir: Path, neg_dir: Path, detector: Detector | None, detector_sha: str, cfg: BuildConfig,
    cache_root: Path | None = None, detector_desc: str = "", progress: Callable[[int], None] | None = None,
) -> TrainingSet:
    """Build (or read from ``cache_root``) the training set. ``detector`` may be None when the cache is warm."""
    key, desc = cache_key(pos_dir, neg_dir, cfg, detector_sha)
    folder = cache_root / key if cache_root else None
    if folder and (folder / "manifest.json").is_file():
        log.info("verifier training set: cache hit %s", folder)
        return load_cached(folder)
    if detector is None:
        raise InputError("verifier training set not cached and no ACF detector given to mine negatives")
    rng = np.random.default_rng(cfg.seed)
    pos_files = images_under(pos_dir)
    neg_files = images_under(neg_dir)
    pos, pos_groups = positive_crops(pos_files, cfg, rng)
    neg, neg_scores, neg_groups, found = mine_negatives(detector, neg_files, cfg, rng, progress)
    crops = np.concatenate([pos, neg])
    labels = np.concatenate([np.ones(len(pos), np.uint8), np.zeros(len(neg), np.uint8)])
    neg_val = group_split(neg_groups, cfg.val_fraction, rng)  # (this draw order is part of the seeded result)
    pos_val = group_split(pos_groups, cfg.val_fraction, rng)
    is_val = np.concatenate([pos_val, neg_val])
    val_images = {g for g, v in zip(neg_groups, neg_val) if v}
    manifest = {
        **desc, "key": key, "seed": cfg.seed, "detector": detector_desc,
        "counts": {
            "total": int(len(crops)), "positives": int(len(pos)), "negatives": int(len(neg)),
            "negative_proposals_found": int(found), "negative_images": len(neg_files),
            "positive_files": len(pos_files),
            "train": int((~is_val).sum()), "val": int(is_val.sum()),
            "val_positives": int((is_val & (labels == 1)).sum()), "val_negatives": int((is_val & (labels == 0)).sum()),
        },
        "val_negative_images": [str(p.relative_to(neg_dir)) for p in neg_files if p.name in val_images],
        "negative_scores": {"min": float(neg_scores.min()), "median": float(np.median(neg_scores)),
                            "max": float(neg_scores.max())},
    }
    data = TrainingSet(crops, labels, is_val, manifest)
    if folder:
        save_cached(folder, data)
    return data


def save_cached(folder: Path, data: TrainingSet) -> None:
    """Write ``data`` as ``folder/data.npz`` (atomically) + ``manifest.json``, the layout :func:`load_cached` reads."""
    folder.mkdir(parents=True, exist_ok=True)
    tmp = folder / "data.tmp.npz"
    np.savez(tmp, crops=data.crops, labels=data.labels, is_val=data.is_val)
    tmp.replace(folder / "data.npz")
    (folder / "manifest.json").write_text(json.dumps(data.manifest, indent=2, sort_keys=True))
    log.info("verifier training set cached in %s", folder)


def early_acf_detector(spec: str | Path, n_trees: int) -> tuple[Detector, str, str]:
    """An ACF detector made of the first ``n_trees`` boosted trees of the model ``spec`` ("default", .npz, .mat):
    a "not fully trained" detector, whose many false positives are varied hard negatives (the paper's choice).
    ``n_trees`` <= 0 keeps the whole model. Returns the detector, the model file's sha256 and a description."""
    import dataclasses

    from pdnav_core.acf import AcfDetector, load_model_any
    from pdnav_core.acf.detector import DEFAULT_MODEL

    path = DEFAULT_MODEL if str(spec) == "default" else Path(spec)
    model = load_model_any(spec)
    total = model.n_trees
    if 0 < n_trees < total:
        cols = {k: getattr(model, k)[:, :n_trees] for k in ("fids", "thrs", "child", "hs", "weights", "depth")}
        trees = {k: getattr(model, k)[:n_trees] for k in ("errs", "losses") if getattr(model, k).size}
        model = dataclasses.replace(model, **cols, **trees)
    used = model.n_trees
    sha = file_sha256(Path(path))
    return AcfDetector(model), f"{sha}:{used}", f"{path} (first {used} of {total} trees)"
