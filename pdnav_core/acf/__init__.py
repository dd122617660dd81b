"""ACF (Aggregate Channel Features) pedestrian detector: a bit-faithful port of Dollár's toolbox v3.50.

Detection::

    from pdnav_core.acf import load_detector
    det = load_detector("default" | "large" | "upsampled" | "model.npz" | "AcfInriaDetector.mat", fast=True)
    boxes = det.detect(rgb)   # (n, 5) float64 [x, y, w, h, score], toolbox coordinates, by decreasing score

``"default"`` is the pair of the shipped 100-px and 50-px models on one channel pyramid
(:class:`AcfPairDetector`, people from 50 px; the 50-px model is LDCF with 3x3 filters at the pyramid's shrink);
``"large"`` the 100-px model alone.

Every toolbox model loads: ``AcfInriaDetector``, the small-people ``AcfCaltech+Detector`` (softBin 1, shrink 2,
depth-5 trees) and the LDCF models (``LdcfCaltechDetector``, ``LdcfInriaDetector``: decorrelating filters on
every pyramid level, :mod:`pdnav_core.acf.ldcf`); see ``shared/docs/ACF_SPEC_CALTECH.md``.

Channel functions (``H x W x C`` arrays, float32 unless stated): :func:`rgb_to_luv`, :func:`conv_tri`,
:func:`im_resample`, :func:`chns_compute`. Models: :class:`AcfModel`, :func:`save_model`, :func:`load_model`
(native npz), :func:`load_toolbox_model` (.mat). See ``shared/docs/ACF_SPEC.md`` for the algorithm.
"""

from pdnav_core.acf.channels import chns_compute, conv_tri, im_resample, rgb_to_luv
from pdnav_core.acf.detector import AcfDetector, detect, load_detector, load_model_any
from pdnav_core.acf.model import AcfModel, load_model, load_toolbox_model, save_model
from pdnav_core.acf.nms import bb_nms
from pdnav_core.acf.options import ChnsOptions, DetectorOptions, NmsOptions, PyramidOptions
from pdnav_core.acf.pair import AcfPairDetector
from pdnav_core.acf.pyramid import Pyramid, chns_pyramid_luv, pyramid_scales

__all__ = [
    "AcfDetector",
    "AcfModel",
    "AcfPairDetector",
    "ChnsOptions",
    "DetectorOptions",
    "NmsOptions",
    "Pyramid",
    "PyramidOptions",
    "bb_nms",
    "chns_compute",
    "chns_pyramid_luv",
    "conv_tri",
    "detect",
    "im_resample",
    "load_detector",
    "load_model",
    "load_model_any",
    "load_toolbox_model",
    "pyramid_scales",
    "rgb_to_luv",
    "save_model",
]
