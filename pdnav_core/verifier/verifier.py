"""The verifier at inference time: one frame's proposals in, verified detections out.

Modes (``verify``):

* ``paper``: proposals with an ACF score below ``threshold`` are dropped without running the CNN; the rest are
  kept only if the CNN says pedestrian (p > 0.5), with their ACF score unchanged. The default threshold is the
  paper's 40 moved to the ACF model's score scale, as stored with the weights (``paper_threshold``, fitted by
  ``pdnav train verifier``: :func:`pdnav_core.verifier.calibrate.equivalent_threshold`), else 40.
* ``fused``: the CNN scores every proposal and each gets the fused score of :mod:`pdnav_core.verifier.fusion`
  (ACF units); proposals below ``threshold`` are dropped (default: none, the full ranking is kept, as ACF alone
  keeps everything above its cascade threshold).

All crops of a frame go through the network in batches of at most ``MAX_BATCH`` (one batch for a usual frame;
the cap bounds the network's activation memory whatever the number of proposals), on one of two backends:

* ``int8``: the weights' ``.int8.onnx`` export in ONNX Runtime (:mod:`pdnav_core.verifier.runtime`), the fastest;
* ``torch``: the network traced with TorchScript and frozen (``torch.jit.freeze`` folds batch-norm into the
  convolutions), channels-last, executed without the profiling executor (see :meth:`Verifier.logits`); faster
  than eager PyTorch (``pdnav bench verifier --no-compile`` times that).

``load_verifier(backend="auto")`` takes ``int8`` when a matching export sits next to the weights and runs fast
here (7-bit weights, the exports made now; an older 8-bit one only where
:func:`pdnav_core.verifier.runtime.int8_is_fast`), else ``torch``.
"""

from __future__ import annotations

import logging
import warnings
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from pdnav_core.errors import ConfigError, DataNotFoundError, InputError, ModelFormatError
from pdnav_core.paths import model_path
from pdnav_core.verifier.crops import DEFAULT_CONTEXT, crop_proposals
from pdnav_core.verifier.fusion import FusionRule
from pdnav_core.verifier.network import INPUT_SIZE, VerifierNet, load_checkpoint
from pdnav_core.verifier.runtime import OnnxRunner, int8_is_fast, int8_path, weights_digest

log = logging.getLogger(__name__)

MODES = ("paper", "fused")
BACKENDS = ("auto", "int8", "torch")
PAPER_THRESHOLD = 40.0
DEFAULT_WEIGHTS = "verifier_default.pt"
MAX_BATCH = 64
"""Most crops per network call (a real frame has fewer proposals; more go through in several calls)."""


class Verifier:
    """A trained verifier network with its crop geometry, fusion rule and decision mode."""

    def __init__(
        self, net: VerifierNet, meta: dict[str, Any] | None = None, mode: str | None = None,
        threshold: float | None = None, compile: bool = True, runner: Callable[[np.ndarray], np.ndarray] | None = None,
    ) -> None:
        """``runner`` (e.g. an :class:`OnnxRunner` of this network) replaces the torch network at inference."""
        self.meta = meta or {}
        self.mode = mode or self.meta.get("default_mode", "paper")
        if self.mode not in MODES:
            raise ConfigError(f"verifier mode must be one of {', '.join(MODES)}, got {self.mode!r}")
        self.threshold = threshold
        self.paper_threshold = float(self.meta.get("paper_threshold", {}).get("value", PAPER_THRESHOLD))
        self.fusion = FusionRule.from_dict(self.meta["fusion"]) if self.meta.get("fusion") else None
        if self.mode == "fused" and self.fusion is None:
            raise ModelFormatError("this verifier checkpoint has no fusion rule, so mode 'fused' is unavailable")
        context = self.meta.get("context", DEFAULT_CONTEXT)
        self.context = (float(context[0]), float(context[1]))
        self.net = net.eval()
        self.calls = 0  # network invocations, for tests and statistics
        self.backend = "int8" if runner is not None else "torch"
        self._runner = runner
        self._run = None
        if runner is None:
            self._run = self._compile(net) if compile else net

    @staticmethod
    def _compile(net: VerifierNet) -> torch.nn.Module:
        """TorchScript trace + freeze, channels-last (same outputs as the eager network, within float error)."""
        net = net.to(memory_format=torch.channels_last)
        example = torch.zeros(2, 3, INPUT_SIZE, INPUT_SIZE).to(memory_format=torch.channels_last)
        with warnings.catch_warnings(), torch.inference_mode():
            warnings.simplefilter("ignore", torch.jit.TracerWarning)  # padding sizes are constant at 64x64
            return torch.jit.freeze(torch.jit.trace(net, example))

    def logits(self, rgb: np.ndarray, boxes: np.ndarray) -> np.ndarray:
        """CNN pedestrian logit of each box ``[x y w h ...]`` (1-based); no network call for zero boxes."""
        boxes = _check_boxes(boxes)
        if len(boxes) == 0:
            return np.empty(0, np.float32)
        crops = crop_proposals(rgb, boxes, INPUT_SIZE, self.context)
        return np.concatenate([self._batch_logits(crops[i:i + MAX_BATCH]) for i in range(0, len(crops), MAX_BATCH)])

    def _batch_logits(self, crops: np.ndarray) -> np.ndarray:
        """Logits of (n, 64, 64, 3) uint8 crops in one network call."""
        self.calls += 1
        if self._runner is not None:
            return self._runner(crops.transpose(0, 3, 1, 2))  # the runner makes it contiguous float32
        x = torch.from_numpy(crops).permute(0, 3, 1, 2).float().contiguous(memory_format=torch.channels_last)
        # The frozen graph runs in the plain interpreter: the profiling executor would re-specialise (and the
        # fuser recompile) for every new batch size, i.e. every new proposal count, costing up to ~1 s per frame.
        with torch.inference_mode(), torch.jit.optimized_execution(False):
            out = self._run(x)
        return out.numpy().astype(np.float32).reshape(-1)

    def probabilities(self, rgb: np.ndarray, boxes: np.ndarray) -> np.ndarray:
        return 1.0 / (1.0 + np.exp(-self.logits(rgb, boxes).astype(np.float64)))

    def cnn_candidates(self, boxes: np.ndarray) -> np.ndarray:
        """The proposals whose fate the CNN decides. Paper mode and the veto rule (the CNN can only lower a
        score) drop every proposal under the threshold whatever the CNN says, so those need no crop, and a
        frame with none above it needs no decode; the two-sided rule, or no threshold: all of them."""
        boxes = _check_boxes(boxes)
        veto = self.fusion is not None and self.fusion.veto and self.fusion.cnn_weight >= 0
        thr = self.decision_threshold(self.mode) if self.mode == "paper" or veto else None
        return boxes if thr is None else boxes[boxes[:, 4] >= thr]

    def decision_threshold(self, mode: str, threshold: float | None = None) -> float | None:
        """The score a kept detection reaches in ``mode``: ``threshold``, else the verifier's own, else in paper
        mode the ACF threshold stored with the weights."""
        thr = self.threshold if threshold is None else threshold
        return self.paper_threshold if mode == "paper" and thr is None else thr

    def verify(self, rgb: np.ndarray, boxes: np.ndarray, mode: str | None = None,
               threshold: float | None = None) -> np.ndarray:
        """Verified detections (m, 5) ``[x y w h score]``, sorted by decreasing score."""
        mode = mode or self.mode
        thr = self.decision_threshold(mode, threshold)
        boxes = _check_boxes(boxes)
        if mode == "paper":
            cand = boxes[boxes[:, 4] >= thr]
            out = cand[self.logits(rgb, cand) > 0.0] if len(cand) else cand
        elif mode == "fused":
            if self.fusion is None:
                raise ModelFormatError("this verifier checkpoint has no fusion rule, so mode 'fused' is unavailable")
            out = boxes.copy()
            out[:, 4] = self.fusion.score(boxes[:, 4], self.logits(rgb, boxes))
            if thr is not None:
                out = out[out[:, 4] >= thr]
        else:
            raise ConfigError(f"verifier mode must be one of {', '.join(MODES)}, got {mode!r}")
        return out[np.argsort(-out[:, 4], kind="stable")][:, :5]


def _check_boxes(boxes: np.ndarray) -> np.ndarray:
    b = np.asarray(boxes, dtype=np.float64)
    if b.size == 0:
        return np.empty((0, 5))
    if b.ndim != 2 or b.shape[1] < 5:
        raise InputError(f"proposals must be an (n, 5) array [x y w h score], got shape {b.shape}")
    if not np.all(np.isfinite(b[:, :5])):
        raise InputError("proposals contain NaN or inf")
    if np.any(b[:, 2:4] <= 0):
        raise InputError("proposals must have positive width and height")
    return b[:, :5]


def resolve_weights(spec: str | Path) -> Path:
    """``"default"`` -> the shipped weights; anything else is a path."""
    return model_path(DEFAULT_WEIGHTS) if str(spec) == "default" else Path(spec)


def load_verifier(spec: str | Path = "default", mode: str | None = None, threshold: float | None = None,
                  compile: bool = True, backend: str = "auto") -> Verifier:
    """Load a verifier: ``"default"`` (shipped with pdnav) or a checkpoint path written by ``pdnav train verifier``.

    ``mode`` None = the checkpoint's measured default mode. ``backend``: ``int8`` (the ``.int8.onnx`` next to the
    weights, required), ``torch``, or ``auto`` (int8 when present, made from these weights and fast on this CPU,
    else torch, with a warning for a stale export). ONNX Runtime gets as many threads as torch. Raises ModelFormatError for a corrupt
    or mismatched file, DataNotFoundError for a missing one.
    """
    if backend not in BACKENDS:
        raise ConfigError(f"verifier backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    weights = resolve_weights(spec)
    net, meta = load_checkpoint(weights)
    runner = None
    onnx_file = int8_path(weights)
    if backend == "int8" or (backend == "auto" and onnx_file.is_file()):
        if not onnx_file.is_file():
            raise DataNotFoundError(f"no int8 export {onnx_file} next to {weights}: make it with `pdnav export verifier`")
        runner = OnnxRunner(onnx_file, threads=torch.get_num_threads())
        if runner.digest != weights_digest(net):
            msg = f"{onnx_file} was not exported from {weights} (weights digest differs): re-run `pdnav export verifier`"
            if backend == "int8":
                raise ModelFormatError(msg)
            log.warning("%s; using the torch backend", msg)
            runner = None
        elif backend == "auto" and runner.weight_bits == 8 and not int8_is_fast():
            log.info("this CPU has no VNNI and %s has 8-bit weights: it would not be faster, using the torch "
                     "backend (`pdnav export verifier` remakes it with 7-bit weights)", onnx_file)
            runner = None
    return Verifier(net, meta, mode=mode, threshold=threshold, compile=compile, runner=runner)
