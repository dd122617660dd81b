"""ACF detector models: the :class:`AcfModel` dataclass, toolbox ``.mat`` loading and pdnav's native format.

Native format (``.npz``, written by :func:`save_model`): the classifier arrays ``fids, thrs, child, hs, weights,
depth`` (toolbox layout: nodes x trees), ``errs, losses`` (per tree), for LDCF models ``filters`` (float32
``w x w x channels x n_filters``, the toolbox's ``opts.filters``), and ``meta``, a JSON string::

    {"format": "pdnav-acf", "format_version": 2, "opts": DetectorOptions.to_dict(), "tree_depth": 2,
     "n_features": 5120, "info": {... free-form, e.g. training log summary ...}}

Version 2 added ``opts.pyramid.chns.soft_bin``, ``opts.n_filters`` and the ``filters`` array (and fractional
``model_ds``/``min_ds``); version-1 files (plain ACF) are read with those at their defaults. ``opts.ldcf_halve``
(False: an LDCF model scanned at the pyramid's shrink, pdnav's own) is read as True (the toolbox) where absent.
:func:`load_model` validates everything (format tag, version, array presence, dtypes and shapes, feature indices
in range, the tree layout, the filters) and raises :class:`~pdnav_core.errors.ModelFormatError` naming the problem.
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from pdnav_core.acf.options import ChnsOptions, DetectorOptions, NmsOptions, PyramidOptions
from pdnav_core.errors import DataNotFoundError, ModelFormatError

FORMAT_NAME = "pdnav-acf"
FORMAT_VERSION = 2
READABLE_VERSIONS = (1, 2)
_NODE_ARRAYS = {"fids": np.uint32, "thrs": np.float32, "child": np.uint32, "hs": np.float32,
                "weights": np.float32, "depth": np.uint32}
_TREE_ARRAYS = {"errs": np.float64, "losses": np.float64}


@dataclass
class AcfModel:
    """One ACF (or LDCF) detector: options plus boosted trees in the toolbox ``clf`` layout.

    Node arrays have shape ``(n_nodes, n_trees)`` (one column per tree, nodes breadth first):
    ``fids`` uint32 feature index (0-based) tested at each node, ``thrs`` float32 threshold ("left" means
    feature < threshold), ``child`` uint32 1-based left child (right = left + 1, 0 at leaves), ``hs`` float32
    node output (leaf values are summed by the cascade), ``weights`` float32 training weight per node,
    ``depth`` uint32 node depth. ``errs``/``losses`` (n_trees,) float64 are informational.
    ``tree_depth`` is 2 when every leaf is at depth 2 (fast path), else 0 (general tree walk, trees of any
    depth; unused node slots are never reached). The number of trees is the number of columns of ``fids``.
    ``filters`` (LDCF only, else None) is the toolbox's ``opts.filters``: float32 ``w x w x C x n_filters``
    convolution kernels applied to every pyramid level before the cascade (spec §C9).
    Features index the ``opts.window_cells x opts.cascade_channels`` window in column-major order.
    """

    opts: DetectorOptions
    fids: np.ndarray
    thrs: np.ndarray
    child: np.ndarray
    hs: np.ndarray
    weights: np.ndarray
    depth: np.ndarray
    errs: np.ndarray = field(default_factory=lambda: np.zeros(0))
    losses: np.ndarray = field(default_factory=lambda: np.zeros(0))
    tree_depth: int = 2
    info: dict[str, Any] = field(default_factory=dict)
    filters: np.ndarray | None = None

    @property
    def n_trees(self) -> int:
        return int(self.fids.shape[1])

    @property
    def n_features(self) -> int:
        rows, cols = self.opts.window_cells
        return rows * cols * self.opts.cascade_channels

    @classmethod
    def from_clf(cls, clf: Any, n_oct_up: int = 0, casc_thr: float = -1.0, info: dict | None = None,
                 opts: DetectorOptions | None = None, filters: np.ndarray | None = None) -> "AcfModel":
        """Wrap a trained classifier (any object with the toolbox ``clf`` fields) with detection options.

        ``opts`` defaults to the toolbox INRIA options; ``n_oct_up`` and ``casc_thr`` override them.
        ``filters`` are LDCF filters (``opts.n_filters`` must match their last axis).
        """
        opts = opts or DetectorOptions()
        opts = replace(opts, casc_thr=float(casc_thr), pyramid=replace(opts.pyramid, n_oct_up=int(n_oct_up)))
        model = cls(
            opts=opts, fids=np.asarray(clf.fids), thrs=np.asarray(clf.thrs), child=np.asarray(clf.child),
            hs=np.asarray(clf.hs), weights=np.asarray(clf.weights), depth=np.asarray(clf.depth),
            errs=np.asarray(getattr(clf, "errs", np.zeros(0))), losses=np.asarray(getattr(clf, "losses", np.zeros(0))),
            info=dict(info or {}), filters=filters,
        )
        model.tree_depth = complete_tree_depth(model.child, model.depth)
        model.validate()
        return model

    def validate(self) -> None:
        """Check dtypes, shapes, feature indices and the tree layout; raises ModelFormatError."""
        self.opts.validate()
        shape = None
        for name, dtype in _NODE_ARRAYS.items():
            a = getattr(self, name)
            if not isinstance(a, np.ndarray) or a.ndim != 2:
                raise ModelFormatError(f"ACF model array {name} must be 2-D (nodes x trees), got {getattr(a, 'shape', a)}")
            if a.dtype != dtype:
                raise ModelFormatError(f"ACF model array {name} has dtype {a.dtype}, expected {np.dtype(dtype)}")
            if shape is not None and a.shape != shape:
                raise ModelFormatError(f"ACF model array {name} has shape {a.shape}, expected {shape}")
            shape = a.shape
        n_nodes, n_trees = shape
        if n_trees < 1 or n_nodes < 1:
            raise ModelFormatError(f"ACF model has no trees (shape {shape})")
        for name in _TREE_ARRAYS:
            a = getattr(self, name)
            if a.size not in (0, n_trees):
                raise ModelFormatError(f"ACF model array {name} has {a.size} entries for {n_trees} trees")
        if int(self.fids.max()) >= self.n_features:
            raise ModelFormatError(f"ACF model feature index {int(self.fids.max())} >= {self.n_features} features")
        if not (np.isfinite(self.thrs).all() and np.isfinite(self.hs).all()):
            raise ModelFormatError("ACF model thresholds or outputs contain NaN/inf")
        internal = self.child > 0
        if (self.child[internal] >= n_nodes).any() or (self.child[internal] <= np.nonzero(internal)[0]).any():
            raise ModelFormatError("ACF model child indices are out of range or do not point forward")
        if self.tree_depth not in (0, 2) or (self.tree_depth == 2 and complete_tree_depth(self.child, self.depth) != 2):
            raise ModelFormatError(f"ACF model tree_depth {self.tree_depth} does not match its trees")
        self._validate_filters()

    def _validate_filters(self) -> None:
        """``filters`` must be present exactly for LDCF options, float32 ``w x w x C x n_filters`` and finite."""
        n, f = self.opts.n_filters, self.filters
        if f is None:
            if n:
                raise ModelFormatError(f"ACF model options have n_filters {n} but the model has no filters")
            return
        want = f"float32 w x w x {self.opts.pyramid.chns.n_channels} x {n}"
        if not isinstance(f, np.ndarray) or f.dtype != np.float32 or f.ndim != 4:
            raise ModelFormatError(f"ACF model filters must be {want}, got {getattr(f, 'dtype', type(f))} "
                                   f"{getattr(f, 'shape', '')}")
        if n == 0 or f.shape[0] != f.shape[1] or f.shape[0] < 1 or f.shape[2:] != (self.opts.pyramid.chns.n_channels, n):
            raise ModelFormatError(f"ACF model filters have shape {f.shape}, expected {want}")
        if not np.isfinite(f).all():
            raise ModelFormatError("ACF model filters contain NaN/inf")

    def cascade_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``fids, thrs, hs, child`` transposed to contiguous ``(n_trees, n_nodes)`` for the cascade kernel."""
        return tuple(np.ascontiguousarray(a.T) for a in (self.fids, self.thrs, self.hs, self.child))


def complete_tree_depth(child: np.ndarray, depth: np.ndarray) -> int:
    """2 if every tree is the complete depth-2 tree ``child = [2 4 6 0 0 0 0]`` (toolbox ``treeDepth``), else 0."""
    if child.shape[0] == 7 and (child == np.array([2, 4, 6, 0, 0, 0, 0], child.dtype)[:, None]).all():
        return 2
    return 0


# ---------------------------------------------------------------------------------------------- toolbox .mat

def _opts_from_mat(o: Any) -> DetectorOptions:
    """DetectorOptions from a toolbox ``detector.opts`` struct (loaded with mat_dtype=True)."""
    p = o.pPyramid
    pc = p.pChns
    unsupported = []
    if str(pc.pColor.colorSpace).lower() != "luv" or not pc.pColor.enabled:
        unsupported.append(f"colour space {pc.pColor.colorSpace!r} (only enabled 'luv')")
    if not (pc.pGradMag.enabled and pc.pGradHist.enabled):
        unsupported.append("disabled gradient channels")
    if int(pc.pGradMag.colorChn) != 0 or int(pc.pGradMag.full) != 0:
        unsupported.append("pGradMag.colorChn/full other than 0")
    if int(pc.pGradHist.softBin) not in (0, 1):
        unsupported.append(f"pGradHist.softBin {int(pc.pGradHist.softBin)} (only 0 and 1)")
    if int(pc.pGradHist.useHog) != 0:
        unsupported.append("pGradHist.useHog other than 0")
    if np.size(pc.pCustom) > 0:
        unsupported.append("custom channels")
    if unsupported:
        raise ModelFormatError("toolbox model uses options this port does not implement: " + "; ".join(unsupported))
    shrink = int(pc.shrink)
    bin_size = int(pc.pGradHist.binSize) if np.size(pc.pGradHist.binSize) else shrink
    chns = ChnsOptions(shrink=shrink, color_smooth=float(pc.pColor.smooth), norm_rad=int(pc.pGradMag.normRad),
                       norm_const=float(pc.pGradMag.normConst), n_orients=int(pc.pGradHist.nOrients),
                       bin_size=bin_size, soft_bin=int(pc.pGradHist.softBin))
    lambdas = np.atleast_1d(np.asarray(p.lambdas, float))
    if lambdas.size != 3:
        raise ModelFormatError(f"toolbox model lambdas must have 3 values, got {lambdas}")
    pyr = PyramidOptions(chns=chns, n_per_oct=int(p.nPerOct), n_oct_up=int(p.nOctUp), n_approx=int(p.nApprox),
                         lambdas=tuple(float(v) for v in lambdas), pad=tuple(int(v) for v in np.ravel(p.pad)),
                         min_ds=tuple(float(v) for v in np.ravel(p.minDs)), smooth=float(p.smooth))
    nms = NmsOptions(type=str(o.pNms.type), overlap=float(o.pNms.overlap), ovr_dnm=str(o.pNms.ovrDnm))
    return DetectorOptions(pyramid=pyr, nms=nms, model_ds=tuple(float(v) for v in np.ravel(o.modelDs)),
                           model_ds_pad=tuple(int(v) for v in np.ravel(o.modelDsPad)), stride=int(o.stride),
                           casc_thr=float(o.cascThr), casc_cal=float(o.cascCal),
                           n_filters=_toolbox_filters(o, chns.n_channels).shape[3] if np.size(o.filters) else 0)


def _toolbox_filters(o: Any, n_channels: int) -> np.ndarray:
    """``opts.filters`` as float32 ``w x w x n_channels x n_filters`` (squeeze_me drops a trailing 1)."""
    f = np.asarray(o.filters)
    if f.dtype != np.float32 or f.ndim not in (3, 4) or f.shape[2] != n_channels or f.shape[0] != f.shape[1]:
        raise ModelFormatError(f"toolbox opts.filters must be single w x w x {n_channels} x n, got {f.dtype} {f.shape}")
    return f.reshape(f.shape[0], f.shape[1], n_channels, -1)


def load_toolbox_model(path: str | Path) -> AcfModel:
    """Load a toolbox ``*Detector.mat``: ``AcfInriaDetector``, ``AcfCaltech+Detector``, ``LdcfInriaDetector``,
    ``LdcfCaltechDetector``.

    Uses ``mat_dtype=True``: MATLAB stores integer-valued doubles as uint8/uint16, and without it
    ``(modelDsPad-modelDs)/2-pad`` would wrap around in uint8 (spec §1.1). The tree count is the number of
    columns of ``clf.fids`` (LdcfCaltech: 4028, its boosting stopped early); ``errs``/``losses`` keep the
    planned ``nWeak`` entries there (zero after the last tree) and are cut to the trees (spec §C1.3).
    """
    import scipy.io

    path = Path(path)
    if not path.is_file():
        raise DataNotFoundError(f"ACF model file not found: {path}")
    try:
        mat = scipy.io.loadmat(str(path), squeeze_me=True, struct_as_record=False, mat_dtype=True)
    except Exception as exc:  # scipy raises ValueError, TypeError, OSError, zlib errors... for corrupt files
        raise ModelFormatError(f"cannot read toolbox model {path}: {exc}") from exc
    if "detector" not in mat:
        raise ModelFormatError(f"{path} has no 'detector' variable (keys: {sorted(k for k in mat if not k.startswith('__'))})")
    det = mat["detector"]
    try:
        opts = _opts_from_mat(det.opts)
        c = det.clf
        arrays = {name: np.atleast_2d(np.asarray(getattr(c, name))).astype(dtype, copy=False)
                  for name, dtype in _NODE_ARRAYS.items()}
        n_trees = arrays["fids"].shape[1]
        model = AcfModel(opts=opts, **arrays, errs=np.ravel(np.asarray(c.errs, np.float64))[:n_trees],
                         losses=np.ravel(np.asarray(c.losses, np.float64))[:n_trees],
                         info={"source": str(path), "name": str(getattr(det.opts, "name", ""))},
                         filters=_toolbox_filters(det.opts, opts.pyramid.chns.n_channels) if opts.n_filters else None)
    except AttributeError as exc:
        raise ModelFormatError(f"{path} is not an ACF detector: missing field ({exc})") from exc
    model.tree_depth = 2 if int(np.asarray(c.treeDepth)) == 2 else 0
    model.validate()
    return model


# ---------------------------------------------------------------------------------------------- native .npz

def save_model(path: str | Path, model: AcfModel) -> Path:
    """Write ``model`` in the native versioned format (compressed npz with JSON metadata); returns the path."""
    model.validate()
    path = Path(path)
    meta = {"format": FORMAT_NAME, "format_version": FORMAT_VERSION, "opts": model.opts.to_dict(),
            "tree_depth": model.tree_depth, "n_features": model.n_features, "info": model.info}
    arrays = {name: getattr(model, name) for name in (*_NODE_ARRAYS, *_TREE_ARRAYS)}
    if model.filters is not None:
        arrays["filters"] = model.filters
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("wb") as f:
        np.savez_compressed(f, meta=np.array(json.dumps(meta, sort_keys=True)), **arrays)
    return path


def load_model(path: str | Path) -> AcfModel:
    """Load a native ``.npz`` model written by :func:`save_model` (validated; ModelFormatError if bad)."""
    path = Path(path)
    if not path.is_file():
        raise DataNotFoundError(f"ACF model file not found: {path}")
    try:
        with np.load(path, allow_pickle=False) as z:
            contents = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise ModelFormatError(f"cannot read ACF model {path}: {exc}") from exc
    if "meta" not in contents:
        raise ModelFormatError(f"{path} is not a pdnav ACF model (no 'meta' entry)")
    try:
        meta = json.loads(str(contents["meta"]))
    except json.JSONDecodeError as exc:
        raise ModelFormatError(f"{path}: metadata is not valid JSON: {exc}") from exc
    if not isinstance(meta, dict) or meta.get("format") != FORMAT_NAME:
        raise ModelFormatError(f"{path}: not a {FORMAT_NAME} model (format {meta.get('format') if isinstance(meta, dict) else meta!r})")
    if meta.get("format_version") not in READABLE_VERSIONS:
        raise ModelFormatError(f"{path}: format version {meta.get('format_version')!r} is not supported "
                               f"(this pdnav reads versions {', '.join(map(str, READABLE_VERSIONS))})")
    missing = [k for k in (*_NODE_ARRAYS, *_TREE_ARRAYS) if k not in contents]
    if missing:
        raise ModelFormatError(f"{path}: missing arrays {missing}")
    if "opts" not in meta or "tree_depth" not in meta:
        raise ModelFormatError(f"{path}: metadata lacks 'opts' or 'tree_depth'")
    model = AcfModel(opts=DetectorOptions.from_dict(meta["opts"]),
                     **{k: contents[k] for k in (*_NODE_ARRAYS, *_TREE_ARRAYS)},
                     tree_depth=int(meta["tree_depth"]), info=dict(meta.get("info") or {}),
                     filters=contents.get("filters"))
    model.validate()
    if meta.get("n_features") != model.n_features:
        raise ModelFormatError(f"{path}: n_features {meta.get('n_features')} does not match the options ({model.n_features})")
    return model
