"""ACF detector training (the toolbox's ``acfTrain``, ACF_SPEC §14), seeded and deterministic.

Stages ``s = 0..len(n_weak)-1`` each train a fresh discrete-AdaBoost classifier (``boost.py``) on the
positives and the accumulated negatives:

* stage 0 negatives: a grid of ``n_per_neg`` modelDs boxes per negative image (images in random order,
  until ``n_neg`` windows exist, then a random subset of ``n_neg``);
* later stages (hard-negative mining): the previous stage's full detector (pyramid, cascade, NMS) runs on
  every negative image (random order), its top ``n_per_neg`` boxes become windows, until ``n_neg`` exist
  (random subset); the previous negatives are randomly subsampled to ``max(n_neg, n_acc_neg) - n_new``
  and kept in front of the new ones.

Deviations from the toolbox, both options (documented defaults = toolbox behaviour): ``neg_flip`` and
``neg_scales`` add mirrored and resized copies of the negative images to the mining pool (our 306
negatives are a quarter of INRIA's 1218, so later stages otherwise find few hard negatives), and the
positives come from the INRIA 96x160 crops (geometry in ``windows.py``).

All randomness comes from one ``numpy.random.Generator(PCG64(seed))``: the same seed and data give the
identical model. Features per window follow §14.3 (the toolbox's ``chnsCompute1``): ``chnsCompute`` on the
192 x 128 window, ``convTri(., 1)``, for LDCF the filters and (unless ``ldcf_halve`` is False) the 2x halving,
as in detection, then a centre crop to the scanned window (``modelDsPad`` / the cascade's shrink: 32 x 16 cells
for shrink 4 or for halved LDCF, 64 x 32 for shrink 2), flattened in the detector's feature order.

Channel and tree options beyond the INRIA defaults (those of the toolbox's Caltech models, ACF_SPEC_CALTECH §C1.2):
``shrink`` 2 (the windows stay 192 x 128: ``modelDsBig`` is the same for shrink 2 and 4), ``soft_bin`` 1,
``color_smooth`` 0, deeper trees (``tree.max_depth``) with real AdaBoost (``discrete=False``), and LDCF
(``ldcf=(width, count)``): at stage 0 the filters are learned from the positives' channels as the toolbox's
``chnsCorrelation`` does (LDCF paper: the top eigenvectors of each channel's local covariance,
:func:`pdnav_core.acf.ldcf.decorrelation_filters`); ``ldcf_halve=False`` keeps the filtered channels at the
shrink (no halving), so that a shrink-4 LDCF model scans the pyramid of a plain shrink-4 model (the pair). The
pyramid pad follows acfTrain's rule ``ceil((modelDsPad - modelDs)/shrink/2)*shrink`` ([16 12] for shrink 4,
[14 12] for shrink 2); the lambdas stay the INRIA model's (acfTrain would fit them with chnsScaling when left
empty).

Window geometry: ``model_ds`` / ``model_ds_pad`` default to the INRIA model's 100 x 41 in 128 x 64; the small
model of the default detector (:mod:`pdnav_core.acf.pair`) is the toolbox Caltech geometry 50 x 20.5 in 64 x 32,
trained on the same window regions resampled to 96 x 64 (``windows.train_window_hw``), negatives cut at 50 px and
mined by the small model itself over every scale.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np

from pdnav_core.acf import windows as W
from pdnav_core.acf.boost import Clf, TreeParams, train_boosted
from pdnav_core.acf.options import ChnsOptions, DetectorOptions, PyramidOptions
from pdnav_core.errors import ConfigError, DataNotFoundError
from pdnav_core.io.frames import images_under, read_image

#: Channel shrinks training supports: both give the 192 x 128 training windows of windows.py.
TRAIN_SHRINKS = (2, 4)


@dataclass(frozen=True)
class TrainConfig:
    """Training options; defaults are the toolbox's ``acfDemoInria`` settings (ACF_SPEC §1.2, §14)."""

    pos_dir: str = ""  # folder of 96x160 INRIA crops ("" = shared datasets/inria/train_pos_96x160)
    neg_dir: str = ""  # folder of person-free images ("" = shared datasets/negatives)
    seed: int = 0
    n_weak: tuple[int, ...] = (32, 128, 512, 2048)
    n_neg: int = 5000  # negatives sampled per stage
    n_acc_neg: int = 10000  # most negatives kept across stages
    n_per_neg: int = 25  # windows per negative image and stage
    n_pos: int | None = None  # None = all positives
    n_neg_images: int | None = None  # None = all negative images
    n_oct_up: int = 0  # pyramid option stored in the model (0 = no upsampled octave)
    pos_dy: float = W.INRIA_CROP_DY  # person centre offset (px) from the INRIA crop centre, see windows.py
    pos_n_trn: int = 1  # positive jitter: translations per axis (toolbox pJitter.nTrn; 1 = none)
    pos_m_trn: float = 0.0  # positive jitter: largest translation in crop pixels (pJitter.mTrn)
    part_negatives: bool = False  # add head/torso and leg windows of every positive crop as negatives
    big_negatives: bool = False  # add a window 1.45 x the person of every positive crop as a negative
    neg_flip: bool = False  # also use the mirror image of every negative image (not in the toolbox)
    neg_scales: tuple[float, ...] = (1.0,)  # negative images are also used resized by these factors
    casc_thr: float = -1.0
    casc_cal: float = 0.005
    shrink: int = 4  # channel cell size in pixels (pChns.shrink, also the histogram's binSize): 4 or 2
    soft_bin: int = 0  # pGradHist.softBin: 0, or 1 = bilinear spatial histogram binning (Caltech models)
    color_smooth: float = 1.0  # pColor.smooth: convTri radius on the LUV image before the gradients (Caltech: 0)
    discrete: bool = True  # discrete AdaBoost (toolbox default); False = real AdaBoost (Caltech models)
    ldcf: tuple[int, int] | None = None  # LDCF filters (width, count) learned at stage 0, e.g. (5, 4); None = ACF
    ldcf_halve: bool = True  # LDCF: halve the filtered channels (toolbox, shrink 2); False = keep the shrink (4)
    tree: TreeParams = field(default_factory=TreeParams)  # tree options (max_depth 2; Caltech models: 5)
    model_ds: tuple[float, float] = W.MODEL_DS  # object size (h, w) in the window; small model: (50, 20.5)
    model_ds_pad: tuple[int, int] = (128, 64)  # scanned window (h, w); small model: (64, 32)
    scene_dir: str = ""  # full scenes with VOC person boxes ("" = shared datasets/inria/train_pos_full)
    scene_positives: bool = False  # add every boxed person of the scenes (>= scene_min_height px) and its mirror
    scene_negatives: bool = False  # from stage 1 on, add the detector's mislocated boxes on the scenes' people
    scene_min_height: float = 50.0  # smallest person (px) taken as a scene positive

    def __post_init__(self) -> None:
        if not self.n_weak or any(n < 1 for n in self.n_weak):
            raise ConfigError(f"n_weak must be positive tree counts, got {self.n_weak}")
        if self.n_neg < 1 or self.n_per_neg < 1:
            raise ConfigError("n_neg and n_per_neg must be >= 1")
        if self.pos_n_trn < 1 or self.pos_m_trn < 0:
            raise ConfigError(f"pos_n_trn must be >= 1 and pos_m_trn >= 0, got {self.pos_n_trn}, {self.pos_m_trn}")
        if not self.neg_scales or any(not (0 < v <= 4) for v in self.neg_scales):
            raise ConfigError(f"neg_scales must be factors in (0, 4], got {self.neg_scales}")
        if self.shrink not in TRAIN_SHRINKS or self.soft_bin not in (0, 1) or self.color_smooth < 0:
            raise ConfigError(f"shrink must be one of {TRAIN_SHRINKS}, soft_bin 0 or 1 and color_smooth >= 0, got "
                              f"{self.shrink}, {self.soft_bin}, {self.color_smooth}")
        if abs(self.model_ds[0] / self.model_ds_pad[0] - W.MODEL_DS[0] / 128) > 1e-9 or \
                abs(self.model_ds[1] / self.model_ds_pad[1] - W.MODEL_DS[1] / 64) > 1e-9:
            raise ConfigError(f"model_ds {self.model_ds} must sit in model_ds_pad {self.model_ds_pad} as 100 x 41 "
                              "sits in 128 x 64 (the training windows are the INRIA model's, resampled)")
        try:
            W.train_window_hw(self.model_ds_pad)
        except Exception as exc:
            raise ConfigError(str(exc)) from None
        if self.ldcf is not None:
            width, count = self.ldcf
            if width < 1 or width % 2 == 0 or count < 1:
                raise ConfigError(f"ldcf must be (odd width >= 1, count >= 1), got {self.ldcf}")
            if self.ldcf_halve and self.shrink != 2:
                raise ConfigError("ldcf needs shrink 2 (the halving after the filters doubles the cascade's cell "
                                  "to 4 px, and the stride of 4 px must be a whole number of cells), or no halving "
                                  "(ldcf_halve False: the filtered channels scanned at the shrink)")

    def detector_options(self) -> DetectorOptions:
        """The detection options the trained model is saved with (toolbox option completion, spec §14.1)."""
        pad = tuple(int(math.ceil((p - d) / self.shrink / 2) * self.shrink)
                    for p, d in zip(self.model_ds_pad, self.model_ds))
        chns = ChnsOptions(shrink=self.shrink, bin_size=self.shrink, soft_bin=self.soft_bin,
                           color_smooth=float(self.color_smooth))
        pyramid = PyramidOptions(chns=chns, pad=pad, n_oct_up=self.n_oct_up,
                                 min_ds=tuple(float(v) for v in self.model_ds))
        return DetectorOptions(pyramid=pyramid, casc_thr=self.casc_thr, casc_cal=self.casc_cal,
                               n_filters=self.ldcf[1] if self.ldcf else 0, ldcf_halve=self.ldcf_halve,
                               model_ds=tuple(float(v) for v in self.model_ds), model_ds_pad=tuple(self.model_ds_pad))

    @property
    def window_hw(self) -> tuple[int, int]:
        """Training window size (rows, cols): 192 x 128 for the INRIA geometry, 96 x 64 for the small model."""
        return W.train_window_hw(self.model_ds_pad)


class TrainLog:
    """Collects timestamped log lines (written next to the model) and echoes them to a callback."""

    def __init__(self, echo: Callable[[str], None] | None = None) -> None:
        self.lines: list[str] = []
        self._t0 = time.perf_counter()
        self._echo = echo

    def __call__(self, msg: str) -> None:
        line = f"[{time.perf_counter() - self._t0:8.1f}s] {msg}"
        self.lines.append(line)
        if self._echo is not None:
            self._echo(line)

    def text(self) -> str:
        return "\n".join(self.lines) + "\n"


def _progress(total: int, desc: str):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="it", leave=False, mininterval=1.0)


def window_channels(wins: np.ndarray, opts: DetectorOptions = DetectorOptions(),
                    filters: np.ndarray | None = None) -> np.ndarray:
    """N x 192 x 128 x 3 uint8 windows -> ``(N, C, rows, cols)`` float32 channels of the scanned window
    (``chnsCompute1``: channels, convTri, LDCF filters and halving (if ``opts.ldcf_halve``) if ``filters``, centre
    crop)."""
    from pdnav_core.acf import fast
    from pdnav_core.acf.color import input_nrm

    halve = filters is not None and opts.ldcf_halve
    shrink = opts.pyramid.chns.shrink * (2 if halve else 1)
    rows, cols = opts.model_ds_pad[0] // shrink, opts.model_ds_pad[1] // shrink
    n_chn = opts.pyramid.chns.n_channels * (filters.shape[3] if filters is not None else 1)
    out = np.empty((wins.shape[0], n_chn, rows, cols), dtype=np.float32)
    for i in range(wins.shape[0]):
        planes = fast.chns_compute_planes(fast.rgb_to_luv_planes(wins[i], input_nrm(wins.dtype)), opts.pyramid.chns)
        planes = fast.conv_tri_planes(planes, opts.pyramid.smooth)
        if filters is not None:
            planes = fast.ldcf_planes(planes, filters, halve)
        h, w = planes.shape[1:]
        r0, c0 = (h - rows) // 2, (w - cols) // 2
        out[i] = planes[:, r0:r0 + rows, c0:c0 + cols]
    return out


def window_features(wins: np.ndarray, opts: DetectorOptions = DetectorOptions(),
                    filters: np.ndarray | None = None) -> np.ndarray:
    """N x 192 x 128 x 3 uint8 windows -> N x F float32 features in the detector's order (ACF_SPEC §14.3):
    ``f = chan*rows*cols + col*rows + row`` (column-major cells); F = 5120 for the INRIA options."""
    chns = window_channels(wins, opts, filters)
    return np.ascontiguousarray(chns.transpose(0, 1, 3, 2)).reshape(chns.shape[0], -1)


def _subset(rng: np.random.Generator, n: int, k: int) -> np.ndarray:
    """``k`` of ``n`` indices at random, in increasing order (all if k >= n)."""
    if k >= n:
        return np.arange(n)
    return np.sort(rng.choice(n, size=k, replace=False))


def _crop_windows(img: np.ndarray, boxes: np.ndarray, cfg: TrainConfig) -> np.ndarray:
    """Object boxes (modelDs-shaped) of ``img`` as training windows of ``cfg.window_hw``."""
    hw = cfg.window_hw
    return np.stack([W.crop_window(img, b, hw) for b in W.window_boxes(boxes, cfg.model_ds, hw)])


def _grid_windows(img: np.ndarray, cfg: TrainConfig) -> np.ndarray | None:
    boxes = W.negative_grid_boxes(img.shape[0], img.shape[1], cfg.n_per_neg, cfg.model_ds)
    return _crop_windows(img, boxes, cfg) if len(boxes) else None


def _mined_windows(img: np.ndarray, detector, cfg: TrainConfig) -> np.ndarray | None:
    bbs = detector.detect(img)
    if bbs.shape[0] == 0:
        return None
    return _crop_windows(img, bbs[np.argsort(-bbs[:, 4], kind="stable")[:cfg.n_per_neg], :4], cfg)


NegSource = tuple[Path, float, bool]  # (image file, resize factor, mirrored)


def negative_sources(files: list[Path], cfg: TrainConfig) -> list[NegSource]:
    """Every negative image in every configured variant (resize factor x optional mirror)."""
    flips = (False, True) if cfg.neg_flip else (False,)
    return [(f, s, fl) for f in files for s in cfg.neg_scales for fl in flips]


def load_negative(src: NegSource) -> np.ndarray:
    """One negative image variant as H x W x 3 uint8 (resized with the toolbox's imResample)."""
    from pdnav_core.acf.channels import im_resample

    path, scale, flip = src
    img = read_image(path)
    if scale != 1.0:
        h, w = (max(1, int(W.matlab_round(d * scale))) for d in img.shape[:2])
        img = im_resample(img, h, w, fast=True)
    return np.ascontiguousarray(img[:, ::-1]) if flip else img


def sample_negatives(neg_files: list[NegSource], rng: np.random.Generator, cfg: TrainConfig,
                     detector=None) -> np.ndarray:
    """Negative windows of one stage (grid at stage 0, hard negatives when ``detector`` is given)."""
    order = rng.permutation(len(neg_files))
    chunks: list[np.ndarray] = []
    n = 0
    desc = "negatives (grid)" if detector is None else "mining"
    with _progress(len(order), desc) as bar:
        for i in order:
            img = load_negative(neg_files[i])
            wins = _grid_windows(img, cfg) if detector is None else _mined_windows(img, detector, cfg)
            bar.update(1)
            if wins is not None:
                chunks.append(wins)
                n += wins.shape[0]
            if n >= cfg.n_neg:
                break
    if n == 0:
        return np.zeros((0, *cfg.window_hw, 3), dtype=np.uint8)
    allw = np.concatenate(chunks)
    return allw[_subset(rng, allw.shape[0], cfg.n_neg)]


def make_model(clf: Clf, cfg: TrainConfig, info: dict, filters: np.ndarray | None = None):
    """Wrap a trained classifier (and LDCF filters) as the engine's :class:`AcfModel` with the config's
    detection options."""
    from pdnav_core.acf.model import AcfModel

    return AcfModel.from_clf(clf, n_oct_up=cfg.n_oct_up, casc_thr=cfg.casc_thr, info=info,
                             opts=cfg.detector_options(), filters=filters)


def learn_filters(pos: np.ndarray, cfg: TrainConfig) -> np.ndarray:
    """LDCF filters from the positive windows' (unfiltered) channels, as acfTrain's stage 0 (``chnsCorrelation``)."""
    from pdnav_core.acf.ldcf import decorrelation_filters

    plain = replace(cfg.detector_options(), n_filters=0)
    return decorrelation_filters(window_channels(pos, plain), *cfg.ldcf)


def make_detector(model):
    """The engine's detector (numba kernels, bit-identical to the numpy reference) for hard-negative mining."""
    from pdnav_core.acf.detector import AcfDetector

    return AcfDetector(model, fast=True)


def _resolve(path: str, *shared_parts: str) -> Path:
    from pdnav_core.paths import shared_path

    p = Path(path) if path else shared_path(*shared_parts)
    if not p.is_dir():
        raise DataNotFoundError(f"training folder not found: {p}")
    return p


def train_acf(cfg: TrainConfig, log: TrainLog | None = None):
    """Train an ACF pedestrian detector; returns the engine's model object (``AcfModel``)."""
    log = log or TrainLog()
    t_start = time.perf_counter()
    pos_dir = _resolve(cfg.pos_dir, "datasets", "inria", "train_pos_96x160")
    neg_dir = _resolve(cfg.neg_dir, "datasets", "negatives")
    rng = np.random.Generator(np.random.PCG64(cfg.seed))
    neg_files = images_under(neg_dir)
    if cfg.n_neg_images is not None:
        neg_files = neg_files[: cfg.n_neg_images]
    neg_files = negative_sources(neg_files, cfg)
    log(f"config: {asdict(cfg)}")
    t = time.perf_counter()
    hw = cfg.window_hw
    pos = W.inria_positive_windows(pos_dir, cfg.n_pos, cfg.pos_dy, W.jitter_shifts(cfg.pos_n_trn, cfg.pos_m_trn), hw)
    opts, filters = cfg.detector_options(), None
    if cfg.ldcf is not None:
        filters = learn_filters(pos if cfg.pos_n_trn == 1 else
                                W.inria_positive_windows(pos_dir, cfg.n_pos, cfg.pos_dy, out_hw=hw), cfg)
        log(f"LDCF: {filters.shape[3]} filters of {filters.shape[0]}x{filters.shape[1]} per channel learned from "
            f"the positives' local covariance")

    def features(wins: np.ndarray) -> np.ndarray:
        return window_features(wins, opts, filters)

    x1 = features(pos)
    log(f"positives: {x1.shape[0]} windows from {pos_dir} (mirrors already in the set, no extra flip; "
        f"{cfg.pos_n_trn ** 2} jitter shifts per crop), "
        f"features {x1.shape[1]}, {time.perf_counter() - t:.1f}s")
    scenes = None
    if cfg.scene_positives or cfg.scene_negatives:
        from pdnav_core.acf import scenes as S

        scene_dir = _resolve(cfg.scene_dir, "datasets", "inria", "train_pos_full")
        scenes = S.annotated_scenes(scene_dir)
    if cfg.scene_positives:
        x_scene = features(S.scene_positive_windows(scenes, hw, cfg.model_ds, cfg.scene_min_height))
        x1 = np.concatenate([x1, x_scene])
        log(f"scene positives: {x_scene.shape[0]} windows (people >= {cfg.scene_min_height:g} px and mirrors) from "
            f"{len(scenes)} annotated scenes of {scene_dir}")
    x0 = np.zeros((0, x1.shape[1]), dtype=np.float32)
    x_fixed = np.zeros((0, x1.shape[1]), dtype=np.float32)  # negatives cut from the positive crops
    if cfg.part_negatives:
        x_fixed = features(W.inria_part_windows(pos_dir, cfg.n_pos, cfg.pos_dy, out_hw=hw))
        log(f"part-of-person negatives: {x_fixed.shape[0]} windows (kept in every stage)")
    if cfg.big_negatives:
        x_big = features(W.inria_big_windows(pos_dir, cfg.n_pos, cfg.pos_dy, out_hw=hw))
        x_fixed = np.concatenate([x_fixed, x_big])
        log(f"too-big negatives: {x_big.shape[0]} windows (kept in every stage)")
    detector = None
    clf = None
    for stage, n_weak in enumerate(cfg.n_weak):
        t = time.perf_counter()
        wins = sample_negatives(neg_files, rng, cfg, detector)
        x_new = features(wins)
        if cfg.scene_negatives and detector is not None:
            x_people = features(S.scene_hard_negatives(scenes, detector, hw, cfg.model_ds, cfg.n_per_neg))
            x_new = np.concatenate([x_new, x_people])
            log(f"stage {stage}: {x_people.shape[0]} mislocated boxes on the scenes' people as negatives")
        if stage > 0:
            keep = _subset(rng, x0.shape[0], max(cfg.n_neg, cfg.n_acc_neg) - x_new.shape[0])
            x0 = np.concatenate([x0[keep], x_new])
        else:
            x0 = x_new
        log(f"stage {stage}: {x_new.shape[0]} new negatives "
            f"({'grid' if stage == 0 else 'hard, mined with the stage-%d detector' % (stage - 1)}), "
            f"{x0.shape[0]} in total, {time.perf_counter() - t:.1f}s")
        if x0.shape[0] == 0:
            raise DataNotFoundError(f"no negative windows in {neg_dir}")
        t = time.perf_counter()
        with _progress(n_weak, f"stage {stage} boosting") as bar:
            clf = train_boosted(np.concatenate([x_fixed, x0]), x1, n_weak, rng, cfg.tree, cfg.casc_cal, progress=bar,
                                discrete=cfg.discrete)
        log(f"stage {stage}: {clf.n_weak} trees, first/last tree error {clf.errs[0]:.4f}/{clf.errs[-1]:.4f}, "
            f"final loss {clf.losses[-1]:.3e}, {time.perf_counter() - t:.1f}s")
        detector = make_detector(make_model(clf, cfg, {"stage": stage}, filters))
    total = time.perf_counter() - t_start
    log(f"done: {clf.n_weak} trees, total training time {total:.1f}s")
    info = {"trained_by": "pdnav train acf", "seed": cfg.seed, "train_seconds": round(total, 1),
            "n_pos": int(x1.shape[0]), "n_neg_final": int(x0.shape[0]), "n_weak": list(cfg.n_weak)}
    return make_model(clf, cfg, info, filters)
