"""Timing of one tracker update (one camera frame fused) at a given number of tracked people."""

from __future__ import annotations

import time

import numpy as np

from pdnav_core.tracking.params import WorldTrackerParams
from pdnav_core.tracking.presets import MOT_HIDDEN_FEET_PX
from pdnav_core.tracking.synthetic import ceiling_camera, render_boxes
from pdnav_core.tracking.world import WorldTracker


def time_world_update(n_tracks: int, association: str = "nn", frames: int = 300, warmup: int = 20, seed: int = 0,
                      measurement: str = "foot") -> dict[str, float]:
    """Milliseconds per ``add_detections`` call with ``n_tracks`` walkers in a ceiling camera's view.

    Walkers circle (radius 0.5 m, 0.4 m/s) around the points of a grid 1.5 m apart centred in the view of a
    camera 8 m up, so every one stays in view and is detected every frame (15 Hz, 1.5 px pixel noise).
    ``measurement`` is the floor measurement (``foot`` or ``foot_height``, see WorldTrackerParams); ``foot`` is timed
    with the MOT world preset's hidden-feet rule on (``presets.MOT_HIDDEN_FEET_PX``), the more work of the two.
    Returns the median and 90th percentile after ``warmup`` frames and the confirmed tracks at the end.
    """
    rng = np.random.default_rng(seed)
    cal = ceiling_camera((0.0, -3.0, 8.0), (0.0, 5.0, 0.0), focal=300.0)
    side = int(np.ceil(np.sqrt(n_tracks)))
    k = np.arange(n_tracks)
    centres = np.column_stack([1.5 * (k % side - (side - 1) / 2), 5.0 + 1.5 * (k // side - (side - 1) / 2)])
    phase = rng.uniform(0, 2 * np.pi, n_tracks)
    omega = 0.4 / 0.5
    heights = np.full(n_tracks, 1.75)
    params = WorldTrackerParams(association=association, reorder_window_s=0.0,  # type: ignore[arg-type]
                                measurement=measurement, hidden_feet_px=MOT_HIDDEN_FEET_PX)  # type: ignore[arg-type]
    tracker = WorldTracker({"cam": cal}, params)
    times = []
    for f in range(frames):
        t = f / 15.0
        pos = centres + 0.5 * np.column_stack([np.cos(omega * t + phase), np.sin(omega * t + phase)])
        boxes, _ = render_boxes(cal, cal.pose, pos, heights, rng, 1.5)
        t0 = time.perf_counter()
        tracker.add_detections("cam", t, boxes)
        dt = time.perf_counter() - t0
        if f >= warmup:
            times.append(dt * 1e3)
    live = len(tracker.tracks_at(frames / 15.0, confirmed_only=True))
    return {"median_ms": float(np.median(times)), "p90_ms": float(np.percentile(times, 90)), "tracks": float(live)}
