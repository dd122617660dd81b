"""The default detector: a 100-px model and a 50-px model on one channel pyramid (a multi-resolution pair).

The INRIA-geometry model (``modelDs`` 100 x 41) scans every pyramid level, as alone; a model trained for the
toolbox's small window (``modelDs`` 50 x 20.5 in ``modelDsPad`` 64 x 32, same channels) scans only the levels
where the big one cannot see the person: scales above ``small_h / large_h`` (0.5), i.e. people from 50 to
100 px at the image's own resolution and below it. Nothing is upsampled, so the extra cost is one more cascade
over the first octave (the pyramid is computed once), where upsampling by 2 (``nOctUp = 1``) computes channels
of a 4x larger image and scans 4x the windows. Windows of both models go through one NMS.

Small people are scored by their own model: both models are trained with the same recipe and their scores
are used as they are (no calibration between them).
"""

from __future__ import annotations

import numpy as np

from pdnav_core.acf.detector import AcfDetector
from pdnav_core.acf.image import as_rgb_image
from pdnav_core.acf.model import AcfModel
from pdnav_core.acf.nms import bb_nms
from pdnav_core.errors import ModelFormatError


def check_pair(large: AcfModel, small: AcfModel) -> None:
    """Raise ModelFormatError unless ``small`` can scan ``large``'s pyramid: same channels, pyramid smoothing and
    approximation, plain ACF (no LDCF filters), and a smaller object."""
    lo, so = large.opts, small.opts
    lp, sp = lo.pyramid, so.pyramid
    problems = []
    if lp.chns != sp.chns:
        problems.append(f"channels differ ({lp.chns} vs {sp.chns})")
    if (lp.smooth, lp.lambdas, lp.n_per_oct, lp.n_approx) != (sp.smooth, sp.lambdas, sp.n_per_oct, sp.n_approx):
        problems.append("pyramid smoothing, lambdas, n_per_oct or n_approx differ")
    if lo.n_filters or so.n_filters:
        problems.append("LDCF models cannot share a pyramid here")
    if not so.model_ds[0] < lo.model_ds[0]:
        problems.append(f"the small model's object height {so.model_ds[0]} is not below {lo.model_ds[0]}")
    if lo.stride != so.stride:
        problems.append(f"strides differ ({lo.stride} vs {so.stride})")
    if problems:
        raise ModelFormatError("ACF models cannot be paired: " + "; ".join(problems))


class AcfPairDetector:
    """``detect(rgb)`` of a large and a small ACF model sharing the large model's channel pyramid.

    The small model scans the levels with scale > ``small_h / large_h``; its boxes span
    ``[small_h, large_h)`` pixels in height (and up to ``small_h / scale`` in an upsampled pyramid).
    """

    def __init__(self, large: AcfModel, small: AcfModel, fast: bool = True) -> None:
        small.validate()
        check_pair(large, small)
        self.large = AcfDetector(large, fast=fast)
        self.small = AcfDetector(small, fast=fast)
        self.fast = fast
        self.min_scale = small.opts.model_ds[0] / large.opts.model_ds[0]

    @property
    def model(self) -> AcfModel:
        """The large model (its options set the pyramid and the NMS)."""
        return self.large.model

    def detect_raw(self, image: np.ndarray) -> np.ndarray:
        """Pre-NMS windows of both models ``(m, 6)`` ``[scale_index, x, y, w, h, score]``: the large model's in
        scan order, then the small model's."""
        rgb = as_rgb_image(image)
        if rgb.shape[0] == 0 or rgb.shape[1] == 0:
            return np.zeros((0, 6))
        pyr = self.large.pyramid(rgb)
        pad = self.model.opts.pyramid.pad
        out = [self.large.level_boxes(pyr, i) for i in range(pyr.n_scales)]
        out += [self.small.level_boxes(pyr, i, pad) for i in range(pyr.n_scales) if pyr.scales[i] > self.min_scale]
        return np.concatenate(out) if out else np.zeros((0, 6))

    def detect(self, image: np.ndarray) -> np.ndarray:
        """``(n, 5)`` ``[x, y, w, h, score]`` after one NMS over both models' windows, by decreasing score."""
        raw = self.detect_raw(image)
        return bb_nms(raw[:, 1:], self.model.opts.nms)
