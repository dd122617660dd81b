"""Camera geometry: calibration files, camera and robot mounts, floor projection of detections.

* ``load_calibrations(path) -> {camera_id: Calibration}`` reads a versioned YAML/JSON file (format in
  ``pdnav_core.geometry.calibration``); ``save_calibrations`` writes one.
* ``static_calibration_from_floor_points(image_pts, floor_pts, (w, h))`` builds a static calibration from
  four or more image↔floor point pairs (homography).
* ``project_boxes(camera, world_from_cam, boxes)`` gives the floor points of boxes' bottom-middles with
  covariances and a ``valid`` mask (rays missing the floor ahead are invalid); ``foot_pixels(cal, ids, xy,
  robot_pose)`` places people's floor points back in a static or robot-mounted camera's image.
"""

from pdnav_core.geometry.calibration import (
    CALIBRATION_VERSION,
    Calibration,
    calibration_from_dict,
    calibrations_from_dict,
    load_calibrations,
    save_calibrations,
)
from pdnav_core.geometry.camera import CameraModel
from pdnav_core.geometry.floor import FloorNoise, FloorPoints, floor_to_image, foot_pixels, project_boxes
from pdnav_core.geometry.homography import floor_homography, static_calibration_from_floor_points
from pdnav_core.geometry.transforms import RigidTransform, check_rotation, look_at, planar_pose

__all__ = [
    "CALIBRATION_VERSION",
    "Calibration",
    "CameraModel",
    "FloorNoise",
    "FloorPoints",
    "RigidTransform",
    "calibration_from_dict",
    "calibrations_from_dict",
    "check_rotation",
    "floor_homography",
    "floor_to_image",
    "foot_pixels",
    "load_calibrations",
    "look_at",
    "planar_pose",
    "project_boxes",
    "save_calibrations",
    "static_calibration_from_floor_points",
]
