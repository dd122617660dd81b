"""Pedestrian detection evaluation with the Caltech / Dollár protocol (toolbox ``bbGt`` + ``dbEval``).

Per frame, detections are matched greedily, highest score first, to ground truth at overlap >= 0.5
(``bbGt.evalRes``): a detection takes the best-overlapping unmatched non-ignored box; only if none
qualifies may it fall on an *ignore* box, and then it is neither a true nor a false positive.
Ground truth is "ignore" when its height is outside the setting's range or its MOTChallenge ``conf``
("consider" flag) is 0. Ignore boxes may absorb any number of detections. Overlap with a non-ignored
box is IoU; with an ignore box it is ``intersection / area(detection)`` (``bbGt.compOas`` with its
``ignore`` flag), as in the toolbox. Detections whose height is outside ``[hmin/1.25, hmax*1.25)`` are
dropped before matching. Across frames, the miss rate (1 - recall) is traced against false positives
per image (FPPI), and the log-average miss rate (LAMR) averages, in log space, the miss rate at the
nine reference FPPI points ``logspace(-2, 0, 9)``, each read at the largest FPPI <= the reference
(``bbGt.compRoc`` + ``exp(mean(log(max(1e-10, mr))))``).

Boxes are ``[x, y, w, h]`` in any consistent pixel convention (the protocol only uses overlaps).

Aspect-ratio standardisation (:func:`standardize_aspect`, the Caltech evaluation's ``aspectRatio = .41``):
every detection and every counted ground-truth box gets the width ``ar * h`` about its centre (``bbApply
resize(bb, 1, 0, ar)``), so only position and height are scored; ignore boxes keep their shape.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable, Mapping, Sequence

import numpy as np

from pdnav_core.errors import InputError

#: FPPI reference points of the log-average miss rate (toolbox ``ref = 10.^(-2:.25:0)``).
REF_FPPI = np.logspace(-2.0, 0.0, 9)
#: Minimum overlap for a match (toolbox ``thr = 0.5``).
MATCH_THRESHOLD = 0.5
#: Detections are kept if ``hmin/R <= h < hmax*R`` (toolbox dbEval ``r = 1.25``).
HEIGHT_MARGIN = 1.25


@dataclass(frozen=True)
class Setting:
    """An evaluation setting: the ground-truth height range that counts (others are ignore)."""

    name: str
    hmin: float
    hmax: float = float("inf")


#: The two standard settings: ``near`` (>= 100 px) and ``reasonable`` (>= 50 px), both unbounded above.
SETTINGS: dict[str, Setting] = {
    "near": Setting("near", 100.0),
    "reasonable": Setting("reasonable", 50.0),
}


@dataclass
class Frame:
    """Ground truth and detections of one image.

    ``gt`` is (n, 4) ``[x, y, w, h]``; ``gt_ignore`` (n,) bool marks boxes that are always ignore
    (e.g. MOT conf == 0), on top of the height rule. ``dt`` is (m, 4) and ``scores`` (m,).
    """

    gt: np.ndarray
    dt: np.ndarray
    scores: np.ndarray
    gt_ignore: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        self.gt = _as_boxes(self.gt, "gt")
        self.dt = _as_boxes(self.dt, "dt")
        self.scores = np.asarray(self.scores, dtype=np.float64).reshape(-1)
        if self.scores.shape[0] != self.dt.shape[0]:
            raise InputError(f"{self.dt.shape[0]} detections but {self.scores.shape[0]} scores")
        if not np.all(np.isfinite(self.scores)):
            raise InputError("detection scores contain NaN or infinity")
        if self.gt_ignore is None:
            self.gt_ignore = np.zeros(self.gt.shape[0], dtype=bool)
        self.gt_ignore = np.asarray(self.gt_ignore, dtype=bool).reshape(-1)
        if self.gt_ignore.shape[0] != self.gt.shape[0]:
            raise InputError(f"{self.gt.shape[0]} gt boxes but {self.gt_ignore.shape[0]} ignore flags")


def _as_boxes(a: np.ndarray, what: str) -> np.ndarray:
    b = np.asarray(a, dtype=np.float64)
    if b.size == 0:
        return np.zeros((0, 4), dtype=np.float64)
    if b.ndim != 2 or b.shape[1] != 4:
        raise InputError(f"{what} boxes must have shape (n, 4) [x, y, w, h], got {b.shape}")
    if not np.all(np.isfinite(b)):
        raise InputError(f"{what} boxes contain NaN or infinity")
    return b


def overlaps(dt: np.ndarray, gt: np.ndarray, gt_ignore: np.ndarray) -> np.ndarray:
    """(m, n) overlaps: IoU for normal gt, ``intersection / area(dt)`` for ignore gt (``bbGt.compOas``)."""
    if dt.shape[0] == 0 or gt.shape[0] == 0:
        return np.zeros((dt.shape[0], gt.shape[0]))
    dx0, dy0 = dt[:, 0:1], dt[:, 1:2]
    dx1, dy1 = dx0 + dt[:, 2:3], dy0 + dt[:, 3:4]
    gx0, gy0 = gt[None, :, 0], gt[None, :, 1]
    gx1, gy1 = gx0 + gt[None, :, 2], gy0 + gt[None, :, 3]
    iw = np.clip(np.minimum(dx1, gx1) - np.maximum(dx0, gx0), 0.0, None)
    ih = np.clip(np.minimum(dy1, gy1) - np.maximum(dy0, gy0), 0.0, None)
    inter = iw * ih
    da = dt[:, 2:3] * dt[:, 3:4]
    ga = gt[None, :, 2] * gt[None, :, 3]
    union = np.where(gt_ignore[None, :], da, da + ga - inter)
    with np.errstate(divide="ignore", invalid="ignore"):
        o = np.where(union > 0, inter / union, 0.0)
    return o


@dataclass
class FrameResult:
    """Per-frame matching result: detection scores with labels 1 (TP), 0 (FP); ignored ones removed."""

    scores: np.ndarray
    tp: np.ndarray
    n_gt: int


def match_frame(frame: Frame, setting: Setting, threshold: float = MATCH_THRESHOLD) -> FrameResult:
    """Greedy Caltech matching of one frame (``bbGt.evalRes`` with ``mul = 0``)."""
    h_gt = frame.gt[:, 3]
    ign = frame.gt_ignore | (h_gt < setting.hmin) | (h_gt > setting.hmax)
    h_dt = frame.dt[:, 3]
    keep = (h_dt >= setting.hmin / HEIGHT_MARGIN) & (h_dt < setting.hmax * HEIGHT_MARGIN)
    dt, sc = frame.dt[keep], frame.scores[keep]
    d_ord = np.argsort(-sc, kind="stable")
    g_ord = np.argsort(ign, kind="stable")  # non-ignored gt first
    dt, sc = dt[d_ord], sc[d_ord]
    gt, ign = frame.gt[g_ord], ign[g_ord]
    oa = overlaps(dt, gt, ign)
    gt_matched = np.zeros(gt.shape[0], dtype=bool)
    label = np.zeros(dt.shape[0], dtype=np.int8)  # 1 TP, 0 FP, -1 ignored
    for d in range(dt.shape[0]):
        best_oa, best_g, best_m = threshold, -1, 0
        for g in range(gt.shape[0]):
            if gt_matched[g]:
                continue
            if best_m != 0 and ign[g]:
                break  # already matched a real gt; ignore gt (sorted last) cannot beat it
            if oa[d, g] < best_oa:
                continue
            best_oa, best_g, best_m = oa[d, g], g, (-1 if ign[g] else 1)
        if best_m == 1:
            gt_matched[best_g] = True
        label[d] = best_m
    kept = label != -1
    return FrameResult(scores=sc[kept], tp=label[kept].astype(np.float64), n_gt=int(np.count_nonzero(~ign)))


@dataclass
class Curve:
    """Miss rate against FPPI over all frames of a data set, with the summary figures."""

    setting: str
    fppi: np.ndarray
    miss_rate: np.ndarray
    n_gt: int
    n_frames: int
    lamr: float
    recall_at: dict[float, float]

    def summary(self) -> dict[str, float | int | str]:
        """The figures as a flat, JSON-friendly dict."""
        return {
            "setting": self.setting,
            "lamr": self.lamr,
            "recall_fppi_0.1": self.recall_at[0.1],
            "recall_fppi_1": self.recall_at[1.0],
            "n_gt": self.n_gt,
            "n_frames": self.n_frames,
            "n_dt_kept": int(self.fppi.shape[0]),
        }


def _recall_at(fppi: np.ndarray, recall: np.ndarray, refs: np.ndarray) -> np.ndarray:
    """Recall at each reference FPPI: the value at the largest FPPI <= ref (0 if none), as compRoc."""
    xs1 = np.concatenate([[-np.inf], fppi])
    ys1 = np.concatenate([[0.0], recall])
    idx = np.searchsorted(xs1, refs, side="right") - 1
    return ys1[idx]


def evaluate(frames: Sequence[Frame], setting: Setting | str) -> Curve:
    """Evaluate a data set (one :class:`Frame` per image, empty frames included) in one setting."""
    if isinstance(setting, str):
        if setting not in SETTINGS:
            raise InputError(f"unknown setting {setting!r}; choose from {sorted(SETTINGS)}")
        setting = SETTINGS[setting]
    if len(frames) == 0:
        raise InputError("no frames to evaluate")
    results = [match_frame(f, setting) for f in frames]
    n_gt = sum(r.n_gt for r in results)
    if n_gt == 0:
        raise InputError(f"no ground truth counts in setting {setting.name!r} (all boxes ignored)")
    scores = np.concatenate([r.scores for r in results])
    tp = np.concatenate([r.tp for r in results])
    order = np.argsort(-scores, kind="stable")
    tp = tp[order]
    fppi = np.cumsum(1.0 - tp) / len(frames)
    recall = np.cumsum(tp) / n_gt
    miss_rate = 1.0 - recall
    ref_recall = _recall_at(fppi, recall, REF_FPPI)
    lamr = float(np.exp(np.mean(np.log(np.maximum(1e-10, 1.0 - ref_recall)))))
    at = _recall_at(fppi, recall, np.array([0.1, 1.0]))
    return Curve(
        setting=setting.name,
        fppi=fppi,
        miss_rate=miss_rate,
        n_gt=n_gt,
        n_frames=len(frames),
        lamr=lamr,
        recall_at={0.1: float(at[0]), 1.0: float(at[1])},
    )


def perfect_rerank(frames: Sequence[Frame], setting: Setting | str) -> list[Frame]:
    """The same detections, rescored so that every one overlapping a counted person (not ignore, in the
    setting's height range) at IoU >= 0.5 ranks above all the others, order kept within each group.

    Evaluating the result gives the best LAMR that any rescoring of these boxes (a perfect verifier) can reach.
    """
    st = SETTINGS[setting] if isinstance(setting, str) else setting
    scores = np.concatenate([f.scores for f in frames]) if frames else np.zeros(0)
    lift = float(np.ptp(scores)) + 1.0 if scores.size else 0.0  # a hit outranks every miss of every frame
    out = []
    for f in frames:
        counted = ~f.gt_ignore & (f.gt[:, 3] >= st.hmin) & (f.gt[:, 3] < st.hmax)
        ov = overlaps(f.dt, f.gt[counted], np.zeros(int(counted.sum()), dtype=bool))
        hit = ov.max(axis=1) >= MATCH_THRESHOLD if ov.size else np.zeros(f.dt.shape[0], dtype=bool)
        out.append(Frame(f.gt, f.dt, f.scores + lift * hit, f.gt_ignore))
    return out


def standardize_aspect(frames: Sequence[Frame], setting: Setting | str, ar: float) -> list[Frame]:
    """The frames with detections and counted gt (not ignore in ``setting``) resized to width ``ar * h`` about
    their centres, heights kept (dbEval's ``aspectRatio``: ``loadGt`` resizes non-ignored gt, ``loadDt`` all)."""
    if not ar > 0:
        raise InputError(f"aspect ratio must be > 0, got {ar}")
    st = SETTINGS[setting] if isinstance(setting, str) else setting

    def resized(boxes: np.ndarray, which: np.ndarray) -> np.ndarray:
        out = boxes.copy()
        w = ar * boxes[which, 3]
        out[which, 0] -= (w - boxes[which, 2]) / 2
        out[which, 2] = w
        return out

    out = []
    for f in frames:
        counted = ~f.gt_ignore & (f.gt[:, 3] >= st.hmin) & (f.gt[:, 3] <= st.hmax)
        out.append(Frame(resized(f.gt, counted), resized(f.dt, np.ones(f.dt.shape[0], bool)), f.scores, f.gt_ignore))
    return out


def frames_from_tables(
    gt: Mapping[int, tuple[np.ndarray, np.ndarray]],
    det: Mapping[int, tuple[np.ndarray, np.ndarray]],
    frame_ids: Iterable[int],
) -> list[Frame]:
    """Build frames from per-frame-id dicts: ``gt[f] = (boxes, ignore)``, ``det[f] = (boxes, scores)``.

    Detections on frame ids outside ``frame_ids`` are an error (they would be silently lost).
    """
    ids = list(frame_ids)
    unknown = sorted(set(det) - set(ids))
    if unknown:
        raise InputError(f"detections on frames not in the ground truth's frame range: {unknown[:5]}")
    empty = (np.zeros((0, 4)), np.zeros(0))
    out = []
    for f in ids:
        g, gi = gt.get(f, (np.zeros((0, 4)), np.zeros(0, dtype=bool)))
        d, s = det.get(f, empty)
        out.append(Frame(gt=g, gt_ignore=gi, dt=d, scores=s))
    return out


def plot_curves(curves: Sequence[Curve], path: str, title: str = "") -> None:
    """Write a log-log miss-rate / FPPI plot (PNG, matplotlib Agg) with LAMR in the legend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 4.5), dpi=100)
    for c in curves:
        x = np.concatenate([[1e-4], c.fppi]) if c.fppi.size else np.array([1e-4, 10.0])
        y = np.concatenate([[1.0], c.miss_rate]) if c.fppi.size else np.array([1.0, 1.0])
        ax.step(x, y, where="post", label=f"{c.setting}: LAMR {100 * c.lamr:.1f}%")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlim(1e-3, 1e1)
    ax.set_ylim(0.05, 1.0)
    ax.set_xlabel("false positives per image")
    ax.set_ylabel("miss rate")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="lower left")
    if title:
        ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
