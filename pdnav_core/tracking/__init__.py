"""Multi-person tracking: constant-velocity Kalman filters (filterpy), Mahalanobis gating, NN or NN-JPDA.

World floor (metres), one or more static or robot-mounted cameras::

    from pdnav_core.geometry import load_calibrations
    from pdnav_core.tracking import WorldTracker, WorldTrackerParams

    tracker = WorldTracker(load_calibrations("cameras.yaml"), WorldTrackerParams(association="nnjpda"))
    tracker.add_detections("ceiling0", stamp_s, boxes_xywhs)                   # (n, 5) x, y, w, h, score (px)
    tracker.add_detections("robot_front", stamp_s, boxes, robot_pose=(x, y, yaw))  # robot pose at stamp_s
    for t in tracker.tracks_at(now_s, confirmed_only=True):                    # extrapolated to now_s
        t.id, t.confirmed, t.x, t.y, t.vx, t.vy, t.cov, t.last_box, t.camera_id
    tracker.rejections   # Counter of everything not fused, by reason; bad data is never raised
    tracker.flush()      # end of a recording: fuse what the reorder buffer still holds

Messages from cameras with different delays pass a reorder buffer and are fused in time-stamp order; one
arriving after newer data was fused (later than ``reorder_window_s``) is counted as ``late``, not fused.

Image plane (pixels, e.g. MOTChallenge; ``presets.mot_image_params()`` is tuned for TUD at 25 fps)::

    tracker = ImageTracker(ImageTrackerParams())
    tracker.update(frame / fps, boxes_xywhs)
    for t in tracker.tracks():  t.id, t.box, t.misses
"""

from pdnav_core.tracking.image import ImageTracker
from pdnav_core.tracking.params import ImageTrackerParams, TrackerParams, WorldTrackerParams
from pdnav_core.tracking.track import TrackEstimate
from pdnav_core.tracking.world import WorldTracker

__all__ = ["ImageTracker", "ImageTrackerParams", "TrackEstimate", "TrackerParams", "WorldTracker", "WorldTrackerParams"]
