"""Parameter presets for MOTChallenge-style image-plane benchmarks.

Tuned on TUD-Stadtmitte and TUD-Campus (25 fps, 640x480) with detections of the toolbox ACF model
(``AcfInriaDetector.mat``), where the MOTA/IDF1 surface is flat around these values. A confirmation window of
4 frames (3 hits in 4) tolerates one missed detection of a new person, which helps the project's own, less
sensitive ACF model; so does refusing to start a track on a box that overlaps a confirmed track by IoU > 0.5 (a
second, mis-scaled box on a tracked person). ``min_score`` depends on the detector's score scale (ACF units
here): 30, chosen on these same sequences with the project's own detections (ACF + verifier), above which
TUD-Campus MOTA falls steeply. The sweeps, with the commands that repeat them: ``results/tracker_presets.json``.

World frame (``mot_world_params``): chosen on TUD-Stadtmitte with the project's own detections and the shipped
calibration by ``scripts/world_tracking_study.py``, over the foot-row noise ``FloorNoise.height_frac``, ``accel_std``,
``max_position_std`` and both floor measurements (``results/tracker_world_presets.json``). The chosen foot-row noise
is twice the per-frame error of the detector's foot row measured there (``results/world_tracking_diagnosis.json``):
those errors last for seconds, and a filter that takes them as white noise must weigh each frame less. A larger
foot-row noise needs a larger ``max_position_std``, or tracks of people 20-30 m away are deleted as soon as they are
born. The ``foot`` measurement is kept: that camera is at head height, where the head row carries no range.
With the foot refinement (``pdnav track``'s default; ``refined_floor_noise``) the foot rows are better and the
chosen noise is smaller (2% of the box height), chosen on TUD-Stadtmitte by ``scripts/foot_refine_study.py``
(``results/foot_refine_study.json``), where ``accel_std`` 0.5 gave a better MOTA but missed the IDF1 target; the
association gate then by ``scripts/world_preset_sweep.py`` (``MOT_WORLD_GATE``), and the hidden-feet rule
(``MOT_HIDDEN_FEET_PX``, bearing-only updates of tracks whose feet a nearer person hides) by
``scripts/world_hidden_feet_sweep.py``. The bottom convention ``MOT_FOOT_CONVENTION`` was measured on TUD-Campus.
"""

from __future__ import annotations

from pdnav_core.geometry.floor import FloorNoise
from pdnav_core.tracking.params import ImageTrackerParams, WorldTrackerParams

MOT_COAST = 5
"""Frames a confirmed track is still reported (its predicted box) without a detection."""
MOT_MIN_SCORE = 30.0
"""ACF score below which detections are ignored (the ACF cascade keeps everything above -1)."""


def mot_image_params(association: str = "nn", min_score: float | None = None) -> ImageTrackerParams:
    """Image-plane parameters for 25 fps pedestrian sequences: 3 hits in 4 frames confirm, 15 misses delete
    (motion and measurement noise: the ImageTrackerParams defaults, which come from the same tuning)."""
    return ImageTrackerParams(
        association=association,  # type: ignore[arg-type]
        min_score=MOT_MIN_SCORE if min_score is None else min_score,
        confirm_hits=3,
        confirm_window=4,
        max_misses=15,
        birth_max_iou=0.5,
    )


MOT_WORLD_FLOOR_NOISE = FloorNoise(height_frac=0.08)
"""Foot-row noise for the project's own detections (8% of the box height) at MOT frame rates."""
MOT_FOOT_CONVENTION = -0.012
"""Where MOTChallenge's TUD annotators put a box's bottom relative to the lowest foot point (the foot refinement's
target, as VOC training boxes mark it), in box heights: the median over TUD-Campus's matched detections, refined
(``scripts/foot_refine_study.py``, ``results/foot_refine_study.json``); TUD-Stadtmitte did not inform it."""


MOT_WORLD_GATE = 0.999
"""The world preset's association gate (chi-square quantile): of the 96-run sweep with refined detections
(``scripts/world_preset_sweep.py``, ``results/world_preset_sweep.json``) the setting whose grid neighbours score the
best mean MOTA among those keeping IDF1 >= 75 and MOTP <= 0.35 m; every other swept parameter stayed as it was."""


MOT_HIDDEN_FEET_PX = 10.0
"""The world preset's hidden-feet rule (``WorldTrackerParams.hidden_feet_px``): 10 px, as the ``foot_height``
measurement's occlusion rule (``HeightPrior.occlusion_px``), with ``feet_span`` 0.5; on TUD-Stadtmitte
(``scripts/world_hidden_feet_sweep.py``, ``results/world_hidden_feet_sweep.json``) it removes most of the
tracks that a nearer person's feet pulled metres off (false positives and misses both)."""


def mot_world_params(association: str = "nn", min_score: float | None = None,
                     measurement: str = "foot") -> WorldTrackerParams:
    """World-frame parameters for 25 fps pedestrian sequences (offline: no reorder window); the MOT confirmation
    and deletion rules of the WorldTrackerParams defaults (its ``refined_floor_noise`` and ``feet_span`` too), a
    wider foot-row noise and position limit, and the hidden-feet rule."""
    return WorldTrackerParams(
        association=association,  # type: ignore[arg-type]
        min_score=MOT_MIN_SCORE if min_score is None else min_score,
        reorder_window_s=0.0,
        floor_noise=MOT_WORLD_FLOOR_NOISE,
        max_position_std=3.0,
        gate_probability=MOT_WORLD_GATE,
        hidden_feet_px=MOT_HIDDEN_FEET_PX,
        measurement=measurement,  # type: ignore[arg-type]
    )
