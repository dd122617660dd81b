"""acfDetect: pyramid, LDCF filters (if any), soft cascade at every scale, box geometry and NMS (spec §2, §10,
§C2), and load_detector."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from pdnav_core.acf.cascade import Cascade
from pdnav_core.acf.channels import to_planes
from pdnav_core.acf.color import input_nrm, rgb_planes_to_luv
from pdnav_core.acf.image import as_rgb_image
from pdnav_core.acf.ldcf import ldcf_planes
from pdnav_core.acf.model import AcfModel, load_model, load_toolbox_model
from pdnav_core.acf.nms import bb_nms
from pdnav_core.acf.options import DetectorOptions
from pdnav_core.acf.pyramid import Pyramid, chns_pyramid_luv
from pdnav_core.acf.scan import Scan, scan_windows, thread_pool
from pdnav_core.errors import DataNotFoundError, InputError
from pdnav_core.io.digest import file_sha256
from pdnav_core.paths import MODELS_DIR

if TYPE_CHECKING:
    from pdnav_core.acf.pair import AcfPairDetector

DEFAULT_MODEL = MODELS_DIR / "acf_default.npz"  # the 100-px model (the default detector's large model)
SMALL_MODEL = MODELS_DIR / "acf_small.npz"  # the 50-px model of the default detector
#: Shipped single models by name (``"default"`` as a single model means the large one).
SHIPPED = {"large": DEFAULT_MODEL, "small": SMALL_MODEL}
#: Detector names :func:`load_detector` knows besides model files.
DETECTOR_NAMES = ("default", "large", "upsampled", "small")
TRAIN_COMMAND = "pdnav train acf"


def spec_models(spec: str | Path) -> list[str]:
    """The model(s) a detector spec is made of, as :func:`load_model_any` names them: ``default`` is the shipped
    ``large`` and ``small``, ``upsampled`` the ``large`` one, ``LARGE+SMALL`` the two (unless a file is named so,
    as the toolbox's AcfCaltech+Detector.mat), anything else one model."""
    text = str(spec)
    if text in ("default", "upsampled"):
        return ["large", "small"] if text == "default" else ["large"]
    if "+" in text and not Path(text).exists():
        return text.split("+", 1)
    return [text]


def detector_sha256(spec: str) -> str:
    """The sha256 of the model file(s) of ACF spec ``spec`` joined by ``+``: what ``default`` means changes when a
    shipped model is retrained or replaced, and this names the files themselves."""
    return "+".join(file_sha256(SHIPPED[n] if n in SHIPPED else Path(n)) for n in spec_models(spec))


class AcfDetector:
    """An ACF (or LDCF) pedestrian detector: ``detect(rgb)`` returns boxes exactly as the toolbox's acfDetect.

    ``fast=True`` runs the numba kernels (bit-identical to the numpy reference, several times faster);
    ``fast=False`` runs the numpy reference of the toolbox's "exact" build (for parity checks). ``threads > 1``
    computes the pyramid and the cascades of one image on a pool of that many threads (same windows).
    """

    def __init__(self, model: AcfModel, fast: bool = True, threads: int = 1) -> None:
        model.validate()
        self.model = model
        self.fast = fast
        self._pool = thread_pool(threads)
        o = model.opts
        fids, thrs, hs, child = model.cascade_arrays()
        self._cascade = Cascade(fids, thrs, hs, child, model.tree_depth, o.cascade_shrink,
                                o.model_ds_pad[0], o.model_ds_pad[1], o.stride, o.casc_thr)

    def luv(self, image: np.ndarray) -> np.ndarray:
        """``(3, H, W)`` float32 LUV planes of a validated image (what the pyramid is computed from)."""
        rgb = as_rgb_image(image)
        if self.fast:
            from pdnav_core.acf import fast as kernels

            return kernels.rgb_to_luv_planes(rgb, input_nrm(rgb.dtype))
        return rgb_planes_to_luv(to_planes(rgb), input_nrm(rgb.dtype))

    def pyramid(self, image: np.ndarray) -> Pyramid:
        """The channel pyramid of a validated image (chnsPyramid)."""
        return chns_pyramid_luv(self.luv(image), self.model.opts.pyramid, self.fast)

    def scanned(self, level: np.ndarray) -> np.ndarray:
        """What the cascade scans of one pyramid level: the level itself, or for LDCF its filtered, halved
        ``(C*n_filters, h/2, w/2)`` version (spec §C9; not halved for ``ldcf_halve`` False)."""
        if self.model.filters is None:
            return level
        halve = self.model.opts.ldcf_halve
        if self.fast:
            from pdnav_core.acf import fast as kernels

            return kernels.ldcf_planes(level, self.model.filters, halve)
        return ldcf_planes(level, self.model.filters, halve)

    def scans(self, scales: np.ndarray) -> list[Scan]:
        """This model's cascade on every level of a pyramid of ``scales``."""
        return [(self, i, None) for i in range(scales.size)]

    def detect_raw(self, image: np.ndarray) -> np.ndarray:
        """Pre-NMS windows as ``(m, 6)`` float64 ``[scale_index (1-based), x, y, w, h, score]``, in scan order."""
        return scan_windows(self, image, self.scans, self._pool)

    def level_boxes(self, pyr: Pyramid, i: int, pad: tuple[int, int] | None = None) -> np.ndarray:
        """The windows this model's cascade keeps on level ``i`` of ``pyr`` (see :func:`level_windows`); ``pad``
        is the pyramid's padding when another model built it (default: this model's own)."""
        return level_windows(self._cascade.scan(self.scanned(pyr.data[i])), self.model.opts, pyr, i, pad)

    def detect(self, image: np.ndarray) -> np.ndarray:
        """``(n, 5)`` float64 ``[x, y, w, h, score]`` after NMS, sorted by decreasing score (toolbox coordinates).

        Images smaller than the model (where the toolbox raises an index error) and empty images give ``(0, 5)``.
        """
        raw = self.detect_raw(image)
        return bb_nms(raw[:, 1:], self.model.opts.nms)


def level_windows(bb: np.ndarray, opts: DetectorOptions, pyr: Pyramid, i: int,
                  pad: tuple[int, int] | None = None) -> np.ndarray:
    """Cascade output ``bb`` of pyramid level ``i`` (``Cascade.scan``) as image windows ``(m, 6)`` float64
    ``[scale_index (1-based), x, y, w, h, score]`` of a model with options ``opts``; ``pad`` is the pyramid's
    padding in pixels (default: the model's own)."""
    pad = opts.pyramid.pad if pad is None else pad
    shift_r = (opts.model_ds_pad[0] - opts.model_ds[0]) / 2 - pad[0]
    shift_c = (opts.model_ds_pad[1] - opts.model_ds[1]) / 2 - pad[1]
    raw = np.empty((bb.shape[0], 6))
    raw[:, 0] = i + 1
    raw[:, 1] = (bb[:, 0] + shift_c) / pyr.scaleshw[i, 1]
    raw[:, 2] = (bb[:, 1] + shift_r) / pyr.scaleshw[i, 0]
    raw[:, 3] = opts.model_ds[1] / pyr.scales[i]
    raw[:, 4] = opts.model_ds[0] / pyr.scales[i]
    raw[:, 5] = bb[:, 4]
    return raw


def detect(image: np.ndarray, model: AcfModel, fast: bool = True) -> np.ndarray:
    """One-shot ``acfDetect(image, model)``; prefer an :class:`AcfDetector` for many images."""
    return AcfDetector(model, fast=fast).detect(image)


def load_model_any(spec: str | Path = "default") -> AcfModel:
    """One model: ``"default"`` or ``"large"`` (the shipped 100-px model, the large model of the default
    detector), ``"small"`` (the default detector's 50-px model), a native ``.npz`` or a toolbox ``.mat`` path."""
    name = "large" if str(spec) == "default" else str(spec)
    if name in SHIPPED:
        path = SHIPPED[name]
        if not path.exists():
            raise DataNotFoundError(f"the shipped ACF model {path} does not exist yet: train it with "
                                    f"`{TRAIN_COMMAND}` (see the README) or pass a model path (.npz or toolbox .mat)")
        return load_model(path)
    path = Path(spec)
    suffix = path.suffix.lower()
    if suffix == ".npz":
        return load_model(path)
    if suffix == ".mat":
        return load_toolbox_model(path)
    raise InputError(f"unknown ACF model {spec!r}: expected one of {', '.join(DETECTOR_NAMES)}, a .npz (pdnav) or a "
                     f".mat (toolbox) file, or LARGE.npz+SMALL.npz (a pair)")


def load_detector(spec: str | Path = "default", fast: bool = True,
                  threads: int = 1) -> AcfDetector | AcfPairDetector:
    """The detector of a model spec: ``"default"`` (the 100-px and 50-px pair, :mod:`pdnav_core.acf.pair`: people
    from 50 px), ``"large"`` (the 100-px model alone, finds people from 100 px), ``"upsampled"`` (the 100-px model with one
    upsampled octave, from 50 px at ~4x the time), ``"small"`` (the 50-px model alone, every scale),
    ``LARGE+SMALL`` (a pair of model files), or one ``.npz`` / ``.mat`` file. Returns an :class:`AcfDetector`
    or an ``AcfPairDetector``; both have ``detect(rgb)``, on ``threads`` threads per image."""
    from pdnav_core.acf.pair import AcfPairDetector

    if str(spec) == "upsampled":
        from pdnav_core.eval.small_people import with_n_oct_up

        return AcfDetector(with_n_oct_up(load_model_any("large"), 1), fast=fast, threads=threads)
    models = spec_models(spec)
    if len(models) == 2:  # the shipped pair, or a pair of files
        return AcfPairDetector(load_model_any(models[0]), load_model_any(models[1]), fast=fast, threads=threads)
    return AcfDetector(load_model_any(spec), fast=fast, threads=threads)
