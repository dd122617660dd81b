"""Tracker parameters, every one documented with its default.

``TrackerParams`` holds what both trackers share (association, gating, track life cycle).
``WorldTrackerParams`` adds the floor-plane motion and measurement model (metres, seconds), the two orderings
of a live stream (each camera's sequence order, then all cameras' stamp order) and the time policy;
``ImageTrackerParams`` adds the image-plane model, whose noises are fractions of the box height so that near and
far people are treated alike.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from scipy.stats import chi2

from pdnav_core.errors import ConfigError
from pdnav_core.geometry.floor import FloorNoise
from pdnav_core.geometry.height_prior import HeightPrior

ASSOCIATIONS = ("nn", "nnjpda")
MEASUREMENTS = ("foot", "foot_height")


@dataclass(frozen=True)
class TrackerParams:
    """Association and life-cycle parameters shared by the world and image-plane trackers."""

    association: Literal["nn", "nnjpda"] = "nn"
    """``nn``: optimal (Hungarian) assignment minimising the Mahalanobis distances of gated pairs.
    ``nnjpda``: optimal assignment maximising JPDA association probabilities (cheap JPDA, Fitzgerald 1985)."""
    gate_probability: float = 0.99
    """A detection may join a track when its Mahalanobis distance lies inside this chi-square quantile."""
    confirm_hits: int = 3
    """N: a tentative track is confirmed after N hits ..."""
    confirm_window: int = 5
    """M: ... within its last M expected observations; it is deleted once it cannot reach N any more."""
    max_misses: int = 10
    """K: a confirmed track is deleted after K consecutive misses (frames where it was expected but not seen)."""
    detection_probability: float = 0.9
    """P_D of the detector, used by NN-JPDA."""
    clutter_density: float = 0.01
    """Density of false detections per unit of measurement space (per m² on the floor, per px³ of (u, v, h) in the
    image), for NN-JPDA."""

    def __post_init__(self) -> None:
        if self.association not in ASSOCIATIONS:
            raise ConfigError(f"association must be one of {ASSOCIATIONS}, got {self.association!r}")
        if not 0.0 < self.gate_probability < 1.0:
            raise ConfigError(f"gate_probability must be in (0, 1), got {self.gate_probability}")
        if not 1 <= self.confirm_hits <= self.confirm_window:
            raise ConfigError(f"need 1 <= confirm_hits <= confirm_window, got {self.confirm_hits}, {self.confirm_window}")
        if self.max_misses < 1:
            raise ConfigError(f"max_misses must be >= 1, got {self.max_misses}")
        if not 0.0 < self.detection_probability <= 1.0 or self.clutter_density <= 0:
            raise ConfigError("detection_probability must be in (0, 1] and clutter_density > 0")

    def gate(self, dim: int) -> float:
        """The squared Mahalanobis gate for a ``dim``-dimensional measurement."""
        return float(chi2.ppf(self.gate_probability, dim))


@dataclass(frozen=True)
class WorldTrackerParams(TrackerParams):
    """World floor tracker: constant velocity on (x, y) in metres."""

    accel_std: float = 1.0
    """Standard deviation of the white-noise acceleration of a walker (m/s²)."""
    init_velocity_std: float = 1.0
    """Standard deviation of a new track's velocity (m/s); new tracks start at rest."""
    max_position_std: float = 1.5
    """A track whose largest position standard deviation exceeds this (m) is deleted (lost for too long)."""
    seq_window_s: float = 0.15
    """Sequence order (live streams, pdnav_core.stream.reorder): each camera's messages are released in sequence
    order; a missing number is waited for until the oldest held message of that camera has waited this long (s,
    on the host clock), numbers reported lost upstream not at all. It restores the order that K workers
    scrambled, before the stamp order below."""
    reorder_window_s: float = 0.5
    """Stamp order across cameras: measurements wait until every camera has reported past their stamp, or at most
    this long (s, measured in stamps). One older than what was already fused is rejected and counted as ``late``."""
    min_score: float = 0.0
    """Detections scoring below this are ignored (counted as ``low_score``)."""
    height_range: tuple[float, float] = (1.0, 2.3)
    """Boxes implying a person shorter or taller than this (m) are rejected (``implausible_height``)."""
    floor_noise: FloorNoise = field(default_factory=FloorNoise)
    """Foot-pixel noise model and maximum range of the floor projection."""
    refined_floor_noise: FloorNoise = field(default_factory=lambda: FloorNoise(height_frac=0.02))
    """The same for boxes whose bottoms the foot-row refinement moved onto the feet (``Detections.foot_refined``,
    ``pdnav_core.tracking.foot_refine``): a foot row of 2% of the box height instead of 4%, as chosen on
    TUD-Stadtmitte by ``scripts/foot_refine_study.py`` (``results/foot_refine_study.json``); the MOT world preset
    keeps it."""
    hidden_feet_px: float | None = None
    """Per-box cue selection by the track (``foot`` measurement): a detection associated with a track whose feet,
    at the row the track's floor position projects to, lie inside another box of the frame reaching at least this
    much lower (px; a nearer person) updates only the track's bearing, not its range (``kalman.bearing_update``):
    a hidden foot row is a guess. The row is the track's, not the box's, which the occlusion corrupts. None: off,
    the default (measured on one MOT sequence only, so the live tracker keeps its behaviour; while it holds, a
    hidden person's range comes from the prediction alone, and ``max_position_std`` ends a track hidden too long);
    the MOT world preset turns it on (``presets.MOT_HIDDEN_FEET_PX``)."""
    hidden_feet_sigma: float = 1.0
    """... and whose bottom lies more than this many foot-row standard deviations (``FloorNoise``: pixel noise and
    ``height_frac`` of the box height) below the track's row: a hidden foot row that agrees with the track, or lies
    above it, is kept (annotated boxes of hidden people have right ones; a refined bottom pulled onto a nearer
    person's feet lies lower)."""
    feet_span: float = 0.5
    """Where a box's feet are, as the centred part of its width that a nearer box must overlap (0: the centre
    column only, as ``foot_height``'s rule; 1: the whole bottom edge). Detector boxes are wider than people
    (ACF's fixed aspect), so a nearer box may hide the feet without covering the centre column. Chosen on
    TUD-Stadtmitte (``scripts/world_hidden_feet_sweep.py``, ``results/world_hidden_feet_sweep.json``)."""
    measurement: Literal["foot", "foot_height"] = "foot"
    """``foot``: the box's foot point back-projected (``pdnav_core.geometry.floor``). ``foot_height``: the foot
    point fused with the box's height and a person-height prior, with per-box truncation and occlusion cues
    (``pdnav_core.geometry.height_prior``)."""
    height_prior: HeightPrior = field(default_factory=HeightPrior)
    """Height prior and cue rules of the ``foot_height`` measurement."""
    max_future_s: float = 0.5
    """Time policy: a message stamped more than this (s) ahead of the tracker's clock is refused
    (``stamp_future``). Needs the clock (``now``, given by the service); without it stamps are trusted."""
    resync_messages: int = 5
    """Time policy: this many consecutive refused messages of one camera whose stamps agree with each other
    (see ``resync_tolerance_s``) re-anchor that camera's time base (a clock step, counted as ``clock_step``);
    the last of them is fused. Likewise in the sequence order, this many consecutive out-of-range numbers that
    agree make a camera's new numbering (a renumbered source, ``restarted``). At least 2, so that no single
    message can move a time base or a numbering."""
    resync_tolerance_s: float = 0.5
    """Consecutive refused messages agree when their stamps increase and, given the clock, their stamp spacing
    matches their arrival spacing within this (s)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if min(self.accel_std, self.init_velocity_std, self.max_position_std) <= 0 or min(
                self.reorder_window_s, self.seq_window_s) < 0:
            raise ConfigError("accel_std, init_velocity_std, max_position_std must be > 0 and reorder_window_s, "
                              "seq_window_s >= 0")
        if self.measurement not in MEASUREMENTS:
            raise ConfigError(f"measurement must be one of {MEASUREMENTS}, got {self.measurement!r}")
        if (not 0.0 <= self.feet_span <= 1.0 or not self.hidden_feet_sigma >= 0.0
                or (self.hidden_feet_px is not None and not np.isfinite(self.hidden_feet_px))):
            raise ConfigError(f"need feet_span in [0, 1], hidden_feet_sigma >= 0 and hidden_feet_px finite or None, got "
                              f"{self.feet_span}, {self.hidden_feet_sigma}, {self.hidden_feet_px}")
        if self.max_future_s < 0 or self.resync_messages < 2 or self.resync_tolerance_s <= 0:
            raise ConfigError(f"need max_future_s >= 0, resync_messages >= 2 and resync_tolerance_s > 0, got "
                              f"{self.max_future_s}, {self.resync_messages}, {self.resync_tolerance_s}")


@dataclass(frozen=True)
class ImageTrackerParams(TrackerParams):
    """Image-plane tracker: constant velocity on (centre u, centre v, height h) in pixels."""

    accel_frac: float = 0.1
    """White-noise acceleration std of u, v, h as a fraction of the box height per s² (h/s²)."""
    meas_pos_frac: float = 0.03
    """Measurement std of the box centre as a fraction of the box height."""
    meas_height_frac: float = 0.08
    """Measurement std of the box height as a fraction of the box height."""
    init_velocity_frac: float = 0.5
    """Std of a new track's velocity as a fraction of its box height per second."""
    max_position_frac: float = 1.0
    """A track whose largest centre std exceeds this fraction of its height is deleted."""
    aspect_smoothing: float = 0.3
    """Weight of a new detection in the running mean of a track's box aspect (w / h)."""
    min_score: float = 0.0
    """Detections scoring below this are ignored (counted as ``low_score``)."""
    birth_max_iou: float = 1.0
    """A detection overlapping a confirmed track's box by more than this IoU starts no track (1.0: no limit)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        values = (self.accel_frac, self.meas_pos_frac, self.meas_height_frac, self.init_velocity_frac, self.max_position_frac)
        if min(values) <= 0 or not 0 < self.aspect_smoothing <= 1:
            raise ConfigError("image tracker noises must be > 0 and aspect_smoothing in (0, 1]")
