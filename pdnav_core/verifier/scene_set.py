"""The verifier's training set from full scenes with boxed people (``shared/datasets/inria/train_pos_full``).

The paper's recipe on real scenes, plus negatives that teach box placement:

* **Positives**: every boxed, untruncated person at least ``min_height`` px tall, as the box ACF would put on
  it (the annotation's height and centre, width 0.41 x height: the model's aspect), cropped exactly as
  inference crops a proposal; plus its mirror image and ``deform_copies`` copies whose four edges move by a
  random fraction of the box (up to ``deform``: the paper's random deformations), each mirrored too.
* **Person-free negatives**: proposals of a not fully trained ACF on the person-free photos (the paper's
  negatives, :func:`pdnav_core.verifier.dataset.mine_negatives`).
* **Mislocated-box negatives** (beyond the paper): boxes on people that would not count as a detection,
  i.e. whose IoU with every boxed person is below 0.45 but at least 0.1 with one
  (:func:`pdnav_core.acf.scenes.mislocated_boxes`): the ACF detector's own proposals on the scenes (the
  ``scene_proposals`` best per scene) and jittered boxes around each person (``jitter_negatives`` per person:
  random shifts and scalings), each with its mirror. Windows far from every box are never used: the annotation
  is not exhaustive (MANIFEST §5), so such a window may hold an unboxed person; the 42 scenes without XML are
  never read.
* **Split**: 90/10 by group (a scene with all its windows, or a person-free photo), as the crops recipe.
"""

from __future__ import annotations

import hashlib
import json
import logging
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from pdnav_core.acf.scenes import NEG_IOU_MAX, NEG_IOU_MIN, annotated_scenes, mislocated_boxes, read_voc_boxes
from pdnav_core.acf.windows import squarify
from pdnav_core.errors import InputError
from pdnav_core.io.frames import images_under
from pdnav_core.verifier.crops import crop_proposals
from pdnav_core.verifier.dataset import (
    TRAINSET_FORMAT, BuildConfig, Detector, TrainingSet, group_split, listing_digest, load_cached,
    mine_negatives, read_rgb, save_cached,
)

log = logging.getLogger(__name__)

SCENESET_VERSION = 1
#: Width / height of an ACF box (the 100 x 41 model window).
ACF_ASPECT = 41.0 / 100.0
#: Random draws per person from which the jittered negatives are taken (the first that qualify).
JITTER_DRAWS = 64


@dataclass(frozen=True)
class SceneConfig:
    """Parameters of the scene training set; every field is part of the cache key. ``free`` holds the
    person-free negatives' settings (and the seed, split fraction, crop size and context)."""

    free: BuildConfig = field(default_factory=BuildConfig)
    min_height: float = 50.0  # smallest boxed person used as a positive (px)
    deform: tuple[float, float] = (0.08, 0.04)  # most each x / y edge moves in a deformed copy (fraction of w / h)
    deform_copies: int = 2
    scene_proposals: int = 10  # mislocated ACF proposals kept per scene (best scores)
    jitter_negatives: int = 4  # mislocated jittered boxes per boxed person
    jitter_scale: tuple[float, float] = (0.6, 1.8)  # height factor range of a jittered box (log-uniform)
    jitter_shift: tuple[float, float] = (0.6, 0.4)  # most centre shift across / down (fraction of w / h)


def acf_boxes(people: np.ndarray) -> np.ndarray:
    """Annotated person boxes ``[x y w h]`` as ACF would box them: same height and centre, width 0.41 h."""
    return squarify(people, ACF_ASPECT)


def deformed(boxes: np.ndarray, frac: tuple[float, float], rng: np.random.Generator) -> np.ndarray:
    """Each box with its left/right edges moved by up to ``frac[0] * w`` and top/bottom by ``frac[1] * h``."""
    b = np.asarray(boxes, np.float64).reshape(-1, 4)
    d = rng.uniform(-1.0, 1.0, size=(len(b), 4)) * np.array([frac[0], frac[1], frac[0], frac[1]])
    dl, dt, dr, db = (d[:, i] * b[:, 2 + i % 2] for i in range(4))
    return np.stack([b[:, 0] + dl, b[:, 1] + dt, b[:, 2] - dl + dr, b[:, 3] - dt + db], 1)


def jittered_negatives(people: np.ndarray, keep: np.ndarray, cfg: SceneConfig,
                       rng: np.random.Generator) -> np.ndarray:
    """Up to ``cfg.jitter_negatives`` ACF-shaped boxes per person ``keep``-ed, shifted and scaled so that
    their IoU with every annotated person is below 0.45 but at least 0.1 with one."""
    if cfg.jitter_negatives <= 0 or not keep.any():
        return np.zeros((0, 4))
    base = acf_boxes(people[keep])
    n = len(base)
    s = np.exp(rng.uniform(*np.log(cfg.jitter_scale), size=(n, JITTER_DRAWS)))
    dx = rng.uniform(-1, 1, size=(n, JITTER_DRAWS)) * cfg.jitter_shift[0] * base[:, 2:3]
    dy = rng.uniform(-1, 1, size=(n, JITTER_DRAWS)) * cfg.jitter_shift[1] * base[:, 3:4]
    cx = base[:, 0:1] + base[:, 2:3] / 2 + dx
    cy = base[:, 1:2] + base[:, 3:4] / 2 + dy
    h = base[:, 3:4] * s
    w = h * ACF_ASPECT
    cand = np.stack([cx - w / 2, cy - h / 2, w, h], -1)  # (n, draws, 4)
    out = []
    for row in cand:
        bad = mislocated_boxes(row, people)
        out.append(bad[: cfg.jitter_negatives])
    return np.concatenate(out)


def _crops_and_mirrors(rgb: np.ndarray, boxes: np.ndarray, cfg: SceneConfig) -> np.ndarray:
    """Crops of ``boxes`` (1-based ``[x y w h]``) as inference cuts them, each followed by its mirror image."""
    if len(boxes) == 0:
        return np.zeros((0, cfg.free.size, cfg.free.size, 3), np.uint8)
    c = crop_proposals(rgb, np.asarray(boxes, np.float64)[:, :4], cfg.free.size, cfg.free.context)
    return np.stack([c, c[:, :, ::-1]], 1).reshape(-1, *c.shape[1:])


def scene_samples(
    scenes: list[tuple[Path, Path]], detector: Detector, cfg: SceneConfig, rng: np.random.Generator,
    progress: Callable[[int], None] | None = None,
) -> tuple[dict[str, list[np.ndarray]], dict[str, list[str]]]:
    """Per kind (``positive``, ``proposal``, ``jitter``), the crops of every scene and their groups (scene names)."""
    crops: dict[str, list[np.ndarray]] = {"positive": [], "proposal": [], "jitter": []}
    groups: dict[str, list[str]] = {k: [] for k in crops}
    for img_path, xml in scenes:
        people, trunc = read_voc_boxes(xml)
        rgb = read_rgb(img_path)
        keep = ~trunc & (people[:, 3] >= cfg.min_height)
        pos = acf_boxes(people[keep])
        pos = np.concatenate([pos] + [deformed(pos, cfg.deform, rng) for _ in range(cfg.deform_copies)])
        det = np.asarray(detector.detect(rgb), np.float64).reshape(-1, 5)
        bad = mislocated_boxes(det, people)
        bad = bad[np.argsort(-bad[:, 4], kind="stable")[: cfg.scene_proposals]]
        for kind, boxes in (("positive", pos), ("proposal", bad), ("jitter", jittered_negatives(people, keep, cfg, rng))):
            c = _crops_and_mirrors(rgb, boxes, cfg)
            crops[kind].append(c)
            groups[kind] += [img_path.name] * len(c)
        if progress:
            progress(1)
    return crops, groups


def scene_cache_key(scene_dir: Path, neg_dir: Path, cfg: SceneConfig, detector_shas: tuple[str, str]
                    ) -> tuple[str, dict]:
    """Cache key (16 hex) and the description it hashes."""
    desc = {
        "format": TRAINSET_FORMAT, "recipe": "scenes", "version": SCENESET_VERSION, "config": asdict(cfg),
        "scenes": {"source": str(scene_dir), "listing": listing_digest(images_under(scene_dir), scene_dir)},
        "negatives": {"source": str(neg_dir), "listing": listing_digest(images_under(neg_dir), neg_dir)},
        "detector_sha256": {"person_free": detector_shas[0], "scenes": detector_shas[1]},
    }
    return hashlib.sha256(json.dumps(desc, sort_keys=True).encode()).hexdigest()[:16], desc


def build_scene_training_set(
    scene_dir: Path, neg_dir: Path, free_detector: Detector | None, scene_detector: Detector | None,
    detector_shas: tuple[str, str], cfg: SceneConfig, cache_root: Path | None = None,
    detector_desc: tuple[str, str] = ("", ""), progress: Callable[[int], None] | None = None,
) -> TrainingSet:
    """Build (or read from ``cache_root``) the scene training set. ``free_detector`` mines the person-free photos,
    ``scene_detector`` proposes the mislocated boxes on the scenes; both may be None when the cache is warm."""
    key, desc = scene_cache_key(scene_dir, neg_dir, cfg, detector_shas)
    folder = cache_root / key if cache_root else None
    if folder and (folder / "manifest.json").is_file():
        log.info("verifier scene training set: cache hit %s", folder)
        return load_cached(folder)
    if free_detector is None or scene_detector is None:
        raise InputError("verifier scene training set not cached and no ACF detectors given to mine negatives")
    rng = np.random.default_rng(cfg.free.seed)
    scenes = annotated_scenes(scene_dir)
    neg_files = images_under(neg_dir)
    parts, groups = scene_samples(scenes, scene_detector, cfg, rng, progress)
    free, free_scores, free_groups, found = mine_negatives(free_detector, neg_files, cfg.free, rng, progress)
    kinds = ["positive", "proposal", "jitter"]
    chunks = [np.concatenate(parts[k]) for k in kinds] + [free]
    crops = np.concatenate(chunks)
    labels = np.concatenate([np.full(len(c), int(k == "positive"), np.uint8) for c, k in zip(chunks, kinds + ["free"])])
    scene_groups = [g for k in kinds for g in groups[k]]
    is_val = np.concatenate([group_split(scene_groups, cfg.free.val_fraction, rng),
                             group_split(free_groups, cfg.free.val_fraction, rng)])
    val_free = {g for g, v in zip(free_groups, is_val[len(scene_groups):]) if v}
    counts = {k: int(len(c)) for k, c in zip(kinds + ["person_free"], chunks)}
    manifest = {
        **desc, "key": key, "seed": cfg.free.seed, "detector": {"person_free": detector_desc[0],
                                                                "scenes": detector_desc[1]},
        "counts": {
            "total": int(len(crops)), "positives": int(labels.sum()), "negatives": int(len(labels) - labels.sum()),
            "by_kind": counts, "negative_proposals_found": int(found), "negative_images": len(neg_files),
            "scenes": len(scenes), "train": int((~is_val).sum()), "val": int(is_val.sum()),
            "val_positives": int((is_val & (labels == 1)).sum()), "val_negatives": int((is_val & (labels == 0)).sum()),
        },
        "kind_ranges": {k: [int(a), int(b)] for k, a, b in zip(kinds + ["person_free"],
                                                              np.cumsum([0] + list(counts.values()))[:-1],
                                                              np.cumsum(list(counts.values())))},
        "val_scenes": sorted({g for g, v in zip(scene_groups, is_val) if v}),
        "val_negative_images": [str(p.relative_to(neg_dir)) for p in neg_files if p.name in val_free],
        "negative_scores": {"min": float(free_scores.min()), "median": float(np.median(free_scores)),
                            "max": float(free_scores.max())},
        "mislocated_iou": [NEG_IOU_MIN, NEG_IOU_MAX],
    }
    data = TrainingSet(crops, labels, is_val, manifest)
    if folder:
        save_cached(folder, data)
    return data


def full_detector(spec: str) -> tuple[Detector, str, str]:
    """The detector of ACF spec ``spec`` as ``pdnav detect`` loads it, :func:`detector_sha256` of it (so a
    retrained shipped model changes the cache key), and a description."""
    from pdnav_core.acf import load_detector
    from pdnav_core.acf.detector import detector_sha256

    return load_detector(spec), detector_sha256(spec), str(spec)
