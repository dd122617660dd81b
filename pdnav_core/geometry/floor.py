"""Floor positions of detected people: a box's bottom-middle pixel back-projected onto the floor z = 0.

The foot pixel's noise is modelled as independent Gaussian in u and v with standard deviations
``sqrt(pixel_sigma^2 + (frac * box size)^2)``: a fixed pixel noise plus a part that grows with the box,
because the bottom edge of a detector's box wanders by a fraction of the person's height. The floor
covariance is ``J Σ J^T`` with ``J`` the Jacobian of pixel → floor point (central differences).
A ray that is parallel to the floor, points above the horizon, or hits the floor behind the camera or
beyond ``max_range`` has no floor point: its entry in ``valid`` is False.
The person's height implied by the box (where the top-middle pixel's ray passes above the floor point)
is returned too, so implausible boxes (a "person" 0.4 m or 4 m tall) can be rejected.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from pdnav_core.geometry.calibration import Calibration
from pdnav_core.geometry.camera import CameraModel
from pdnav_core.geometry.transforms import RigidTransform, planar_pose

_STEP_PX = 0.5
_MIN_DOWN = 1e-6


@dataclass(frozen=True)
class FloorNoise:
    """Foot-pixel noise model. Defaults suit a 640x480 pedestrian detector."""

    pixel_sigma: float = 1.5
    """Fixed pixel noise of the foot point (px)."""
    width_frac: float = 0.10
    """Extra horizontal noise as a fraction of the box width."""
    height_frac: float = 0.04
    """Extra vertical noise as a fraction of the box height (the bottom edge's jitter)."""
    max_range: float = 30.0
    """Floor points farther than this from the camera (m) are rejected as unreliable."""


@dataclass(frozen=True)
class FloorPoints:
    """Floor points of n boxes: ``xy`` (n, 2) in m, ``cov`` (n, 2, 2) in m², ``valid`` (n,) bool,
    ``height`` (n,) the implied person height in m (NaN where unknown). The foot + height measurement also gives
    what the boxes alone say about ``(x, y, H)``, without the height prior, in information form: ``info`` (n, 3, 3)
    and ``info_vector`` (n, 3) (``info @ (x, y, H)`` at the estimate), so that a track applies the prior once."""

    xy: np.ndarray
    cov: np.ndarray
    valid: np.ndarray
    height: np.ndarray
    info: np.ndarray | None = None
    info_vector: np.ndarray | None = None


def _floor_hits(camera: CameraModel, world_from_cam: RigidTransform, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Floor points (n, 2) and ranges (n,) of pixel rays; range is inf where the ray misses the floor ahead."""
    dirs = camera.rays(pixels) @ world_from_cam.rotation.T
    centre = world_from_cam.translation
    down = dirs[:, 2]
    hit = (down < -_MIN_DOWN) & (centre[2] > 0)
    s = np.where(hit, -centre[2] / np.where(hit, down, -1.0), 0.0)
    pts = centre[:2] + s[:, None] * dirs[:, :2]
    rng = np.where(hit, s * np.linalg.norm(dirs, axis=1), np.inf)
    return np.where(hit[:, None], pts, np.nan), rng


def project_boxes(
    camera: CameraModel, world_from_cam: RigidTransform, boxes_xywh: np.ndarray, noise: FloorNoise = FloorNoise()
) -> FloorPoints:
    """Floor points and covariances of the bottom-middle of boxes ``(x, y, w, h)`` (px, top-left corner)."""
    b = np.asarray(boxes_xywh, dtype=np.float64).reshape(-1, 4)
    n = len(b)
    foot = np.column_stack([b[:, 0] + 0.5 * b[:, 2], b[:, 1] + b[:, 3]])
    step = np.array([[0.0, 0.0], [_STEP_PX, 0.0], [-_STEP_PX, 0.0], [0.0, _STEP_PX], [0.0, -_STEP_PX]])
    pix = (foot[:, None, :] + step[None]).reshape(-1, 2)
    pts, rng = _floor_hits(camera, world_from_cam, pix)
    pts = pts.reshape(n, 5, 2)
    rng = rng.reshape(n, 5)
    valid = np.all(np.isfinite(rng), axis=1) & (rng[:, 0] <= noise.max_range)
    jac = np.stack([(pts[:, 1] - pts[:, 2]), (pts[:, 3] - pts[:, 4])], axis=2) / (2 * _STEP_PX)
    var_u = noise.pixel_sigma**2 + (noise.width_frac * b[:, 2]) ** 2
    var_v = noise.pixel_sigma**2 + (noise.height_frac * b[:, 3]) ** 2
    cov = jac[:, :, 0, None] * jac[:, None, :, 0] * var_u[:, None, None] + jac[:, :, 1, None] * jac[:, None, :, 1] * var_v[:, None, None]
    cov = np.where(valid[:, None, None], cov, np.nan)
    xy = np.where(valid[:, None], pts[:, 0], np.nan)
    return FloorPoints(xy=xy, cov=cov, valid=valid, height=_implied_height(camera, world_from_cam, b, xy))


def _implied_height(camera: CameraModel, world_from_cam: RigidTransform, boxes: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Height above the floor point where the top-middle pixel's ray passes closest to the vertical through it."""
    top = np.column_stack([boxes[:, 0] + 0.5 * boxes[:, 2], boxes[:, 1]])
    dirs = camera.rays(top) @ world_from_cam.rotation.T
    c = world_from_cam.translation
    horiz = np.sum(dirs[:, :2] ** 2, axis=1)
    ok = horiz > 1e-9
    s = np.where(ok, np.sum((xy - c[:2]) * dirs[:, :2], axis=1) / np.where(ok, horiz, 1.0), np.nan)
    return np.where(ok & (s > 0), c[2] + s * dirs[:, 2], np.nan)


def floor_to_image(camera: CameraModel, world_from_cam: RigidTransform, floor_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (n, 2) of floor points (n, 2) and a mask of those in front of the camera and inside its image."""
    xy = np.asarray(floor_xy, dtype=np.float64).reshape(-1, 2)
    pts_w = np.column_stack([xy, np.zeros(len(xy))])
    pix, front = camera.project(world_from_cam.inverse().apply(pts_w))
    inside = front & (pix[:, 0] >= 0) & (pix[:, 0] < camera.width) & (pix[:, 1] >= 0) & (pix[:, 1] < camera.height)
    return pix, inside


def foot_pixels(cal: Calibration, ids: Sequence[int], floor_xy: np.ndarray,
                robot_pose: Sequence[float] | None = None) -> dict[int, tuple[float, float]]:
    """Where people stand in camera ``cal``'s image: ``{id: (u, v)}`` of their floor points (n, 2), for those in
    view. A robot-mounted camera needs the robot's pose ``(x, y, yaw)`` at the time; without it nobody is placed."""
    if len(ids) == 0 or (cal.mount == "robot" and robot_pose is None):
        return {}
    world_from_cam = cal.world_from_camera(planar_pose(robot_pose) if cal.mount == "robot" else None)
    pix, ok = floor_to_image(cal.camera, world_from_cam, floor_xy)
    return {i: (float(p[0]), float(p[1])) for i, p, o in zip(ids, pix, ok) if o}
