"""Foot-row refinement: a small CNN that moves a detector box's bottom edge onto the person's feet.

Why: from a low camera a foot row a few pixels off moves a person by metres in range, and ACF's box bottom errs by
~4% of the box height with errors that last seconds (the box sits on a wrong pyramid scale), so a floor tracker
cannot average it down. The image holds the evidence (where the feet and the floor meet); this regressor reads it.

Model. For a box ``(x, y, w, h)`` with bottom ``b = y + h`` and centre column ``u``, the crop is the region
``u ± CROP_HALF_WIDTH·h`` × ``[b - CROP_ABOVE·h, b + CROP_BELOW·h]`` (border pixels repeated outside the image),
resampled (area) to ``CROP_ROWS × CROP_COLS`` RGB. The network predicts ``t = (b* - b) / h``, the true bottom ``b*``
relative to the box, so it is independent of the person's size; ``refine`` returns the boxes with ``b* `` as their
bottom and their top unchanged. Trained on people with annotated boxes (Pascal VOC XML: INRIA full scenes,
Penn-Fudan; never a tracking evaluation sequence) from jittered copies of each box, whose bottom, height and centre
are perturbed as a detector's are (``Jitter``); loss: Huber on ``t``.

Files: ``save``/``load`` a torch file holding the weights and a versioned JSON-compatible header (crop geometry,
training recipe, validation error); a file of another version or geometry is a ``ModelFormatError``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from pdnav_core.errors import InputError, ModelFormatError

FORMAT_VERSION = 1
CROP_ROWS, CROP_COLS = 48, 32
CROP_HALF_WIDTH = 0.3
CROP_ABOVE, CROP_BELOW = 0.45, 0.15
"""Crop geometry, in box heights about the bottom-middle point."""
CROP_GEOMETRY = [CROP_ROWS, CROP_COLS, CROP_HALF_WIDTH, CROP_ABOVE, CROP_BELOW]
"""The crop geometry as a model file's header records it (a file made for another one does not load)."""
MAX_SHIFT = 0.15
"""Largest bottom move the model may predict (box heights): the crop sees at most this far below the box."""
DEFAULT_MODEL = "foot_refine.pt"
"""The shipped model (``pdnav_core/models``), trained by ``pdnav train foot`` on the INRIA full scenes."""


@dataclass(frozen=True)
class Jitter:
    """How training boxes are perturbed from an annotated box (stds, in box heights, or log for scale)."""

    log_scale_std: float = 0.06
    bottom_std: float = 0.04
    centre_std: float = 0.05
    aspect: float = 0.41
    """Training boxes take the detector's aspect w / h (ACF's 41/100) about the annotated box's centre."""
    copies: int = 12
    """Jittered copies per annotated box."""


def foot_crops(rgb: np.ndarray, boxes_xywh: np.ndarray) -> np.ndarray:
    """The crops (n, CROP_ROWS, CROP_COLS, 3) uint8 of boxes ``(n, 4)`` (px, top-left corner) in ``rgb`` (H, W, 3)."""
    import cv2

    b = np.asarray(boxes_xywh, dtype=np.float64).reshape(-1, 4)
    out = np.zeros((len(b), CROP_ROWS, CROP_COLS, 3), dtype=np.uint8)
    hgt, wid = rgb.shape[:2]
    for i, (x, y, w, h) in enumerate(b):
        if not (np.isfinite(x) and np.isfinite(y) and np.isfinite(w) and np.isfinite(h) and 0 < h < 1e5):
            continue  # left black: the tracker counts such a box (non_finite_box, non_positive_size)
        u, bot = x + 0.5 * w, y + h
        c0, c1 = int(round(u - CROP_HALF_WIDTH * h)), int(round(u + CROP_HALF_WIDTH * h))
        r0, r1 = int(round(bot - CROP_ABOVE * h)), int(round(bot + CROP_BELOW * h))
        if c1 <= c0 or r1 <= r0:
            continue
        pad = (max(0, -r0), max(0, r1 - hgt), max(0, -c0), max(0, c1 - wid))
        patch = rgb[max(r0, 0):min(r1, hgt), max(c0, 0):min(c1, wid)]
        if patch.size == 0:
            continue
        if any(pad):
            patch = cv2.copyMakeBorder(patch, *pad, cv2.BORDER_REPLICATE)
        out[i] = cv2.resize(patch, (CROP_COLS, CROP_ROWS), interpolation=cv2.INTER_AREA)
    return out


def _network():
    import torch.nn as nn

    def block(cin: int, cout: int) -> list:
        return [nn.Conv2d(cin, cout, 3, padding=1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True)]

    return nn.Sequential(*block(3, 16), nn.MaxPool2d(2), *block(16, 32), nn.MaxPool2d(2), *block(32, 48),
                         nn.MaxPool2d(2), *block(48, 64), nn.Flatten(), nn.Linear(64 * (CROP_ROWS // 8) * (CROP_COLS // 8), 64),
                         nn.ReLU(inplace=True), nn.Linear(64, 1))


def _tensor(crops: np.ndarray):
    import torch

    return torch.from_numpy(crops).permute(0, 3, 1, 2).float().div_(255.0).sub_(0.5)


class FootRefiner:
    """A trained foot-row regressor; ``refine(rgb, boxes)`` moves the boxes' bottoms (module docstring)."""

    def __init__(self, net, header: dict) -> None:
        self.net = net.eval()
        self.header = header

    def offsets(self, rgb: np.ndarray, boxes_xywh: np.ndarray) -> np.ndarray:
        """Predicted ``(b* - b) / h`` (n,) of boxes ``(n, 4+)``, clipped to ±MAX_SHIFT."""
        b = np.atleast_2d(np.asarray(boxes_xywh, dtype=np.float64))[:, :4]
        if len(b) == 0:
            return np.zeros(0)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise InputError(f"foot refinement needs an H×W×3 uint8 image, got {rgb.shape} {rgb.dtype}")
        return self.crop_offsets(foot_crops(rgb, b))

    def crop_offsets(self, crops: np.ndarray) -> np.ndarray:
        """Predicted ``(b* - b) / h`` (n,) of foot crops (n, CROP_ROWS, CROP_COLS, 3), clipped to ±MAX_SHIFT."""
        import torch

        with torch.inference_mode():
            t = self.net(_tensor(crops))[:, 0].numpy().astype(np.float64)
        return np.clip(t, -MAX_SHIFT, MAX_SHIFT)

    def refine(self, rgb: np.ndarray, boxes: np.ndarray, convention: float = 0.0) -> np.ndarray:
        """A copy of ``boxes`` (n, 4+) with each bottom moved to the predicted foot row plus ``convention`` box
        heights (where a dataset's annotators put the box bottom relative to the lowest foot point, which is what
        VOC-style training boxes mark); top and columns kept."""
        out = np.atleast_2d(np.array(boxes, dtype=np.float64, copy=True))
        ok = np.all(np.isfinite(out[:, :4]), axis=1) & (out[:, 3] > 0) if len(out) else np.zeros(0, bool)
        if ok.any():  # other boxes pass unchanged, for the tracker to count
            out[ok, 3] = np.maximum(out[ok, 3] * (1.0 + self.offsets(rgb, out[ok]) + convention), 1.0)
        return out

    def save(self, path: str | Path) -> None:
        import torch

        torch.save({"header": self.header, "state": self.net.state_dict()}, str(path))

    @classmethod
    def load(cls, path: str | Path) -> "FootRefiner":
        import pickle

        import torch

        try:
            blob = torch.load(str(path), map_location="cpu", weights_only=True)
            header = dict(blob["header"])
        except (OSError, RuntimeError, KeyError, TypeError, ValueError, pickle.UnpicklingError) as exc:
            raise ModelFormatError(f"{path}: not a pdnav foot-refinement model ({exc})") from None
        want = {"version": FORMAT_VERSION, "crop": CROP_GEOMETRY}
        got = {k: header.get(k) for k in want}
        if got != want:
            raise ModelFormatError(f"{path}: foot-refinement model {got} does not match this code's {want}")
        net = _network()
        try:
            net.load_state_dict(blob["state"])
        except (RuntimeError, KeyError) as exc:
            raise ModelFormatError(f"{path}: foot-refinement weights do not fit the network ({exc})") from None
        return cls(net, header)


def jittered_boxes(boxes_xywh: np.ndarray, jitter: Jitter, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``jitter.copies`` perturbed detector-shaped boxes per annotated box ``(n, 4)`` and their targets
    ``(b* - b) / h``: returns boxes (n·copies, 4) and targets (n·copies,)."""
    g = np.repeat(np.asarray(boxes_xywh, dtype=np.float64).reshape(-1, 4), jitter.copies, axis=0)
    m = len(g)
    gh, gbot, gu = g[:, 3], g[:, 1] + g[:, 3], g[:, 0] + 0.5 * g[:, 2]
    h = gh * np.exp(rng.normal(0.0, jitter.log_scale_std, m))
    bot = gbot + gh * np.clip(rng.normal(0.0, jitter.bottom_std, m), -0.8 * MAX_SHIFT, 0.8 * MAX_SHIFT)
    u = gu + gh * rng.normal(0.0, jitter.centre_std, m)
    w = jitter.aspect * h
    boxes = np.column_stack([u - 0.5 * w, bot - h, w, h])
    return boxes, (gbot - bot) / h


def scene_samples(scenes: Sequence[tuple[Path, Path]], jitter: Jitter, seed: int,
                  min_height: float = 40.0) -> tuple[np.ndarray, np.ndarray]:
    """Training crops (N, CROP_ROWS, CROP_COLS, 3) and targets (N,) from ``(image, VOC xml)`` pairs: every
    untruncated person box at least ``min_height`` px tall, jittered (``jittered_boxes``), plus mirror images."""
    from pdnav_core.acf.scenes import read_voc_boxes
    from pdnav_core.io.frames import read_image

    rng = np.random.default_rng(seed)
    crops, targets = [], []
    for img_path, xml in scenes:
        people, truncated = read_voc_boxes(xml)
        people = people[~truncated & (people[:, 3] >= min_height)]
        if not len(people):
            continue
        rgb = read_image(img_path)
        boxes, t = jittered_boxes(people, jitter, rng)
        c = foot_crops(rgb, boxes)
        crops += [c, c[:, :, ::-1]]
        targets += [t, t]
    if not crops:
        raise InputError("no usable person boxes in the training scenes")
    return np.concatenate(crops), np.concatenate(targets)


@dataclass(frozen=True)
class TrainConfig:
    """Training recipe of the foot refiner."""

    epochs: int = 8
    batch: int = 128
    lr: float = 2e-3
    weight_decay: float = 1e-4
    huber: float = 0.03
    seed: int = 0
    jitter: Jitter = Jitter()


def train(crops: np.ndarray, targets: np.ndarray, cfg: TrainConfig = TrainConfig(), log=print) -> FootRefiner:
    """Train a refiner on crops (N, CROP_ROWS, CROP_COLS, 3) and targets (N,) (AdamW, one-cycle schedule, Huber
    loss), on one thread so that a run repeats bit for bit."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return _train(crops, targets, cfg, log)
    finally:
        torch.set_num_threads(threads)


def _train(crops: np.ndarray, targets: np.ndarray, cfg: TrainConfig, log) -> FootRefiner:
    import torch

    torch.manual_seed(cfg.seed)
    net = _network()
    x, y = _tensor(crops), torch.from_numpy(np.asarray(targets, dtype=np.float32))
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    steps = cfg.epochs * ((len(x) + cfg.batch - 1) // cfg.batch)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=cfg.lr, total_steps=steps)
    loss_fn = torch.nn.HuberLoss(delta=cfg.huber)
    gen = torch.Generator().manual_seed(cfg.seed)
    for epoch in range(cfg.epochs):
        net.train()
        order = torch.randperm(len(x), generator=gen)
        total = 0.0
        for i in range(0, len(x), cfg.batch):
            idx = order[i:i + cfg.batch]
            xb = x[idx] * (1.0 + 0.2 * (torch.rand(len(idx), 1, 1, 1, generator=gen) - 0.5))  # contrast jitter
            loss = loss_fn(net(xb)[:, 0], y[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            total += float(loss.detach()) * len(idx)
        log(f"epoch {epoch + 1}/{cfg.epochs}: loss {total / len(x):.5f}")
    header = {"version": FORMAT_VERSION, "crop": list(CROP_GEOMETRY),
              "config": asdict(cfg), "samples": int(len(x))}
    return FootRefiner(net, header)


def load_foot_refiner(name: str | Path = "default") -> FootRefiner:
    """``'default'`` (the shipped model) or a path written by ``FootRefiner.save``."""
    from pdnav_core.paths import model_path

    return FootRefiner.load(model_path(DEFAULT_MODEL) if str(name) == "default" else Path(name))


def foot_refiner_of(name: str | Path) -> FootRefiner | None:
    """The refiner an option names, as ``pdnav track --foot-model`` and the verifier service's take it: ``'none'``
    (no refinement: None), ``'default'`` or a model file."""
    return None if str(name) == "none" else load_foot_refiner(name)


def scene_errors(refiner: FootRefiner, scenes: Sequence[tuple[Path, Path]], jitter: Jitter = Jitter(),
                 seed: int = 1) -> dict[str, float]:
    """Bottom-row error (box heights) of jittered annotated boxes before and after refinement: the std and mean of
    ``(b* - b) / h`` and of the residual, and the number of boxes (one jitter draw per box)."""
    crops, t = scene_samples(scenes, Jitter(**{**asdict(jitter), "copies": 1}), seed)
    crops, t = crops[::2], t[::2]  # without the mirror images
    res = t - refiner.crop_offsets(crops)
    return {"boxes": int(len(t)), "before_std": float(np.std(t)), "before_mean": float(np.mean(t)),
            "after_std": float(np.std(res)), "after_mean": float(np.mean(res))}
