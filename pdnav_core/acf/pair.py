"""The default detector: a 100-px model and a 50-px model on one channel pyramid (a multi-resolution pair).

The INRIA-geometry model (``modelDs`` 100 x 41) scans every pyramid level, as alone; a model trained for the
toolbox's small window (``modelDs`` 50 x 20.5 in ``modelDsPad`` 64 x 32, same channels) scans only the levels
where the big one cannot see the person: scales above ``small_h / large_h`` (0.5), i.e. people from 50 to
100 px at the image's own resolution and below it. Nothing is upsampled, so the extra cost is one more cascade
over the first octave (the pyramid is computed once), where upsampling by 2 (``nOctUp = 1``) computes channels
of a 4x larger image and scans 4x the windows. Windows of both models go through one NMS.

The small model may be LDCF scanned at the pyramid's shrink (``ldcf_halve`` False, as the shipped one): its
decorrelating filters then run on the first octave's levels only, before its cascade. Small people are scored
by their own model; a score offset baked into the small model (:mod:`pdnav_core.acf.calibrate`, fitted on the
INRIA training scenes) puts its scores on the large model's scale.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from pdnav_core.acf.detector import AcfDetector
from pdnav_core.acf.model import AcfModel
from pdnav_core.acf.nms import bb_nms
from pdnav_core.acf.options import PyramidOptions
from pdnav_core.acf.pyramid import pyramid_plan
from pdnav_core.acf.scan import Scan, scan_windows, thread_pool
from pdnav_core.errors import ModelFormatError


def check_pair(large: AcfModel, small: AcfModel) -> None:
    """Raise ModelFormatError unless ``small`` can scan ``large``'s pyramid: same channels, pyramid smoothing and
    approximation, a plain ACF large model, a small model that is plain ACF or LDCF scanned at the pyramid's
    shrink (``ldcf_halve`` False: its filters run on the levels it scans), and a smaller object."""
    lo, so = large.opts, small.opts
    lp, sp = lo.pyramid, so.pyramid
    problems = []
    if lp.chns != sp.chns:
        problems.append(f"channels differ ({lp.chns} vs {sp.chns})")
    if (lp.smooth, lp.lambdas, lp.n_per_oct, lp.n_approx) != (sp.smooth, sp.lambdas, sp.n_per_oct, sp.n_approx):
        problems.append("pyramid smoothing, lambdas, n_per_oct or n_approx differ")
    if lo.n_filters:
        problems.append("the large model must be plain ACF (its levels are scanned unfiltered)")
    if so.n_filters and so.ldcf_halve:
        problems.append("an LDCF small model must scan at the pyramid's shrink (trained with --no-ldcf-halve)")
    if not so.model_ds[0] < lo.model_ds[0]:
        problems.append(f"the small model's object height {so.model_ds[0]} is not below {lo.model_ds[0]}")
    if lo.stride != so.stride:
        problems.append(f"strides differ ({lo.stride} vs {so.stride})")
    if problems:
        raise ModelFormatError("ACF models cannot be paired: " + "; ".join(problems))


class AcfPairDetector:
    """``detect(rgb)`` of a large and a small ACF model sharing the large model's channel pyramid (``threads > 1``:
    one image's pyramid and cascades on a pool of that many threads, same windows).

    The small model scans the levels with scale > ``small_h / large_h``; its boxes span
    ``[small_h, large_h)`` pixels in height (and up to ``small_h / scale`` in an upsampled pyramid).
    """

    def __init__(self, large: AcfModel, small: AcfModel, fast: bool = True, threads: int = 1) -> None:
        small.validate()
        check_pair(large, small)
        self.large = AcfDetector(large, fast=fast)
        self.small = AcfDetector(small, fast=fast)
        self.fast = fast
        self.min_scale = small.opts.model_ds[0] / large.opts.model_ds[0]
        self._pool = thread_pool(threads)

    @property
    def model(self) -> AcfModel:
        """The large model (its options set the pyramid and the NMS)."""
        return self.large.model

    def scans(self, scales: np.ndarray) -> list[Scan]:
        """The large model on every level of a pyramid of ``scales``, then the small one on those above
        ``min_scale`` (with the large model's pad, whose pyramid it scans)."""
        pad = self.model.opts.pyramid.pad
        return self.large.scans(scales) + [(self.small, i, pad) for i in range(scales.size) if scales[i] > self.min_scale]

    def pyramid_options(self, h: int, w: int) -> PyramidOptions:
        """The large model's pyramid options for an ``h x w`` image; where its pyramid stops above ``min_scale``
        (an image under twice the large model's size), they reach down to the small model's size, so that the
        small model gets every level above ``min_scale`` it fits in."""
        opts = self.model.opts.pyramid
        scales = pyramid_plan(h, w, opts).scales
        if scales.size and scales[-1] <= self.min_scale:
            return opts
        return replace(opts, min_ds=self.small.model.opts.pyramid.min_ds)

    def detect_raw(self, image: np.ndarray) -> np.ndarray:
        """Pre-NMS windows of both models ``(m, 6)`` ``[scale_index, x, y, w, h, score]``: the large model's in
        scan order, then the small model's."""
        h, w = np.shape(image)[:2]
        return scan_windows(self.large, image, self.scans, self._pool, self.pyramid_options(h, w))

    def detect(self, image: np.ndarray) -> np.ndarray:
        """``(n, 5)`` ``[x, y, w, h, score]`` after one NMS over both models' windows, by decreasing score."""
        raw = self.detect_raw(image)
        return bb_nms(raw[:, 1:], self.model.opts.nms)
