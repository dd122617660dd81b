"""The detector options this port supports, with the toolbox defaults of ``AcfInriaDetector.mat`` (spec §1.2).

Field names follow the toolbox (``opts.pPyramid.pChns.*``, ``opts.pPyramid.*``, ``opts.*``) in snake case.
The Caltech models' options (ACF_SPEC_CALTECH.md: shrink 2, ``pColor.smooth`` 0, ``pGradHist.softBin`` 1, pad
[8 6], fractional ``modelDs``/``minDs``) are plain values here; LDCF's ``opts.filters`` are an array of the model
(:class:`pdnav_core.acf.model.AcfModel`), described by ``n_filters``. Settings the toolbox offers but this port
does not implement (custom channels, HOG normalisation, softBin other than 0 and 1, full orientations, a single
colour channel for the gradient, other colour spaces) are rejected when a model is loaded, so a model never runs
with options that are silently ignored.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

from pdnav_core.errors import ModelFormatError


@dataclass(frozen=True)
class ChnsOptions:
    """``pChns``: the 10 ACF channels (LUV, normalised gradient magnitude, 6 orientation bins)."""

    shrink: int = 4  # cell size in pixels; every channel is aggregated over shrink x shrink cells
    color_smooth: float = 1.0  # pColor.smooth: convTri radius applied to the LUV image before the gradients
    norm_rad: int = 5  # pGradMag.normRad: convTri radius of the magnitude normalisation (0 = none)
    norm_const: float = 0.005  # pGradMag.normConst: added to the smoothed magnitude before dividing
    n_orients: int = 6  # pGradHist.nOrients: orientation bins over [0, pi)
    bin_size: int = 4  # pGradHist.binSize: histogram cell size (toolbox default: = shrink)
    soft_bin: int = 0  # pGradHist.softBin: 0 = a pixel votes into its own cell only; 1 = also bilinearly into
    #                    the 4 nearest cells (trilinear with the orientation interpolation; spec §C5.1)

    @property
    def n_channels(self) -> int:
        """Number of output channels: 3 colour + 1 magnitude + n_orients histogram bins."""
        return 4 + self.n_orients


@dataclass(frozen=True)
class PyramidOptions:
    """``pPyramid``: scales, approximation and padding of the channel pyramid."""

    chns: ChnsOptions = field(default_factory=ChnsOptions)
    n_per_oct: int = 8  # scales per octave
    n_oct_up: int = 0  # octaves above the original size (1 = start at 2x, finds objects half the model height)
    n_approx: int = 7  # approximated scales between two computed ones (power law with ``lambdas``)
    lambdas: tuple[float, float, float] = (0.0, 0.11579, 0.11579)  # power-law exponents: colour, magnitude, histogram
    pad: tuple[int, int] = (16, 12)  # pixels added (rows top+bottom, cols left+right) at every scale
    min_ds: tuple[float, float] = (100.0, 41.0)  # smallest image size (h, w) considered (Caltech: 50 x 20.5)
    smooth: float = 1.0  # convTri radius applied to every channel at every scale


@dataclass(frozen=True)
class NmsOptions:
    """``pNms``: non-maximum suppression of the detections."""

    type: str = "maxg"  # 'maxg' (greedy), 'max' or 'none'
    overlap: float = 0.65  # suppress a box overlapping a better one by more than this
    ovr_dnm: str = "min"  # overlap denominator: 'min' (smaller area) or 'union'


@dataclass(frozen=True)
class DetectorOptions:
    """``opts``: window geometry and the soft cascade of one detector."""

    pyramid: PyramidOptions = field(default_factory=PyramidOptions)
    nms: NmsOptions = field(default_factory=NmsOptions)
    model_ds: tuple[float, float] = (100.0, 41.0)  # object size (h, w) in pixels (Caltech: 50 x 20.5)
    model_ds_pad: tuple[int, int] = (128, 64)  # window size (h, w) in pixels, object plus context
    stride: int = 4  # window step in pixels (a multiple of the cascade's shrink)
    casc_thr: float = -1.0  # soft-cascade rejection threshold (a window is dropped once its score <= casc_thr)
    casc_cal: float = 0.005  # constant added to all tree outputs at training time (already in the model's hs)
    n_filters: int = 0  # LDCF filter banks (opts.filters is w x w x channels x n_filters); 0 = plain ACF
    ldcf_halve: bool = True  # LDCF: halve the filtered level (the toolbox); False = scan it at the pyramid's shrink

    @property
    def cascade_shrink(self) -> int:
        """Cell size of what the cascade scans: shrink, doubled by LDCF's halving after the filters (§C2) unless
        the model scans the filtered level at the pyramid's own shrink (``ldcf_halve`` False)."""
        return self.pyramid.chns.shrink * (2 if self.n_filters and self.ldcf_halve else 1)

    @property
    def cascade_channels(self) -> int:
        """Channels the cascade scans: the pyramid's, times the filter banks for LDCF (§C9.1)."""
        return self.pyramid.chns.n_channels * max(1, self.n_filters)

    @property
    def window_cells(self) -> tuple[int, int]:
        """The scanned window ``model_ds_pad`` in cascade cells (rows, cols)."""
        s = self.cascade_shrink
        return self.model_ds_pad[0] // s, self.model_ds_pad[1] // s

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able dict (tuples become lists)."""
        return asdict(self)

    @staticmethod
    def from_dict(d: dict[str, Any]) -> "DetectorOptions":
        """Inverse of :meth:`to_dict`; raises ModelFormatError for unknown or missing fields."""
        try:
            p = dict(d["pyramid"])
            chns = ChnsOptions(**p.pop("chns"))
            p["lambdas"] = tuple(float(v) for v in p["lambdas"])
            p["pad"] = tuple(int(v) for v in p["pad"])
            p["min_ds"] = tuple(float(v) for v in p["min_ds"])
            pyr = PyramidOptions(chns=chns, **p)
            rest = {k: v for k, v in d.items() if k not in ("pyramid", "nms")}
            rest["model_ds"] = tuple(float(v) for v in rest["model_ds"])
            rest["model_ds_pad"] = tuple(int(v) for v in rest["model_ds_pad"])
            opts = DetectorOptions(pyramid=pyr, nms=NmsOptions(**d["nms"]), **rest)
        except (KeyError, TypeError, ValueError) as exc:
            raise ModelFormatError(f"invalid ACF detector options: {exc!r}") from exc
        opts.validate()
        return opts

    def validate(self) -> None:
        """Raise ModelFormatError if the options are outside what this port implements."""
        c, p = self.pyramid.chns, self.pyramid
        problems = []
        if c.shrink < 1 or c.bin_size < 1 or c.n_orients < 1:
            problems.append("shrink, bin_size and n_orients must be >= 1")
        if c.bin_size != c.shrink:
            problems.append(f"bin_size {c.bin_size} != shrink {c.shrink} (histogram would need resampling)")
        if c.soft_bin not in (0, 1):
            problems.append(f"soft_bin {c.soft_bin} (only 0 and 1 are implemented)")
        if self.n_filters < 0:
            problems.append(f"n_filters {self.n_filters} < 0")
        if not isinstance(self.ldcf_halve, bool):
            problems.append(f"ldcf_halve must be true or false, got {self.ldcf_halve!r}")
        cs = self.cascade_shrink
        if self.stride % cs:
            problems.append(f"stride {self.stride} is not a multiple of the cascade's shrink {cs}")
        if any(v % cs for v in self.model_ds_pad):
            problems.append(f"model_ds_pad {self.model_ds_pad} is not a multiple of the cascade's shrink {cs}")
        if any(v <= 0 for v in (*self.model_ds, *p.min_ds)):
            problems.append(f"model_ds {self.model_ds} and min_ds {p.min_ds} must be positive")
        if any(v % c.shrink for v in p.pad):
            problems.append(f"pad {p.pad} is not a multiple of shrink {c.shrink}")
        if p.n_per_oct < 1 or p.n_approx < 0 or p.n_oct_up < 0:
            problems.append("n_per_oct must be >= 1, n_approx and n_oct_up >= 0")
        if self.nms.type not in ("maxg", "max", "none") or self.nms.ovr_dnm not in ("min", "union"):
            problems.append(f"unsupported NMS {self.nms}")
        if problems:
            raise ModelFormatError("unsupported ACF options: " + "; ".join(problems))
