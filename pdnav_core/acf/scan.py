"""Pre-NMS windows of one or more cascades on one channel pyramid, on the calling thread or on a thread pool.

A detection is a list of scans (a model's cascade on one pyramid level) over the pyramid of the image. With a
pool, the pyramid's groups (a computed scale and the scales approximated from it, :func:`level_group`) run as
tasks, and each level's scans start as soon as its group is done: the numba kernels release the GIL, so two
threads overlap the full-size group with the smaller ones and with the cascades. Every task is the sequential
path's own computation, and the windows are concatenated in the scans' order, so the result is bit-identical.
"""

from __future__ import annotations

from concurrent.futures import Future, ThreadPoolExecutor, as_completed
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np

from pdnav_core.acf.image import as_rgb_image
from pdnav_core.acf.options import PyramidOptions
from pdnav_core.acf.pyramid import chns_pyramid_luv, empty_pyramid, level_group, pyramid_plan, real_inputs
from pdnav_core.errors import ConfigError

if TYPE_CHECKING:
    from pdnav_core.acf.detector import AcfDetector

Scan = tuple["AcfDetector", int, "tuple[int, int] | None"]
"""One model's cascade on one level: (detector, level index, the pyramid's pad or None for the model's own)."""
ScansOf = Callable[[np.ndarray], Sequence[Scan]]
"""The scans of a detection, given the pyramid's scales."""


def thread_pool(threads: int) -> ThreadPoolExecutor | None:
    """A pool of ``threads`` workers for :func:`scan_windows`, or None (the calling thread) for 1."""
    if not isinstance(threads, int) or threads < 1:
        raise ConfigError(f"ACF threads must be a whole number >= 1, got {threads!r}")
    return ThreadPoolExecutor(threads, thread_name_prefix="acf") if threads > 1 else None


def scan_windows(base: "AcfDetector", image: np.ndarray, scans_of: ScansOf, pool: ThreadPoolExecutor | None = None,
                 opts: PyramidOptions | None = None) -> np.ndarray:
    """``(m, 6)`` ``[scale_index, x, y, w, h, score]``: the windows of ``scans_of(scales)`` on ``base``'s channel
    pyramid of ``image`` (with pyramid options ``opts``, default ``base``'s own), in scan order."""
    rgb = as_rgb_image(image)
    if rgb.shape[0] == 0 or rgb.shape[1] == 0:
        return np.zeros((0, 6))
    luv = base.luv(rgb)
    opts = base.model.opts.pyramid if opts is None else opts
    if pool is None:
        pyr = chns_pyramid_luv(luv, opts, base.fast)
        out = [det.level_boxes(pyr, i, pad) for det, i, pad in scans_of(pyr.scales)]
    else:
        out = [f.result() for f in _submit_all(pool, luv, base.fast, opts, scans_of)]
    return np.concatenate(out) if out else np.zeros((0, 6))


def _submit_all(pool: ThreadPoolExecutor, luv: np.ndarray, fast: bool, opts: PyramidOptions,
                scans_of: ScansOf) -> list[Future]:
    """Submit the pyramid's groups (largest first), then each level's scans as its group completes; the scans'
    futures in scan order."""
    plan = pyramid_plan(*luv.shape[1:], opts)
    pyr = empty_pyramid(plan)
    scans = scans_of(plan.scales)
    by_level: dict[int, list[int]] = {}
    for t, (_, i, _) in enumerate(scans):
        by_level.setdefault(i, []).append(t)
    groups = [pool.submit(level_group, img, k, plan, opts, fast)
              for k, img in enumerate(real_inputs(luv, plan, opts, fast))]
    futures: list[Future | None] = [None] * len(scans)
    for group in as_completed(groups):
        for i, level in group.result().items():
            pyr.data[i] = level
            for t in by_level.get(i, ()):
                det, _, pad = scans[t]
                futures[t] = pool.submit(det.level_boxes, pyr, i, pad)
    return futures
