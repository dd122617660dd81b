"""Camera calibration files: intrinsics, distortion, image size and the camera's mount.

A calibration file (YAML ``.yaml``/``.yml`` or JSON ``.json``) holds one or more cameras::

    version: 1                      # file format version (CALIBRATION_VERSION)
    cameras:
      ceiling0:
        image_size: [640, 480]      # width, height (px)
        intrinsics: {fx: 520.0, fy: 520.0, cx: 320.0, cy: 240.0}
        distortion: [0.0, 0.0, 0.0, 0.0, 0.0]   # OpenCV k1 k2 p1 p2 [k3 ...]; may be []
        mount:
          type: static              # static: pose is world<-camera; robot: pose is robot<-camera
          rotation: [[1, 0, 0], [0, 0, 1], [0, -1, 0]]   # 3x3, columns = camera x, y, z axes in the parent frame
          translation: [0.0, -4.0, 2.5]                   # camera centre in the parent frame (m)

Camera axes are OpenCV's (x right, y down, z forward); the world floor is z = 0, z up. A ``robot`` mount's
pose is combined with the robot's planar pose (x, y, yaw) at each frame's time stamp.
Every problem is reported as a ConfigError naming the file, the camera and the field.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml

from pdnav_core.errors import ConfigError, DataNotFoundError
from pdnav_core.geometry.camera import CameraModel
from pdnav_core.geometry.transforms import RigidTransform

CALIBRATION_VERSION = 1
MOUNT_TYPES = ("static", "robot")


@dataclass(frozen=True)
class Calibration:
    """One camera: its intrinsics and its mount (``static``: world←camera, ``robot``: robot←camera)."""

    camera: CameraModel
    mount: Literal["static", "robot"]
    pose: RigidTransform

    def __post_init__(self) -> None:
        if self.mount not in MOUNT_TYPES:
            raise ConfigError(f"mount type must be one of {MOUNT_TYPES}, got {self.mount!r}")

    def world_from_camera(self, robot_pose: RigidTransform | None = None) -> RigidTransform:
        """The world←camera transform; a robot mount needs the world←robot pose at the frame's time."""
        if self.mount == "static":
            return self.pose
        if robot_pose is None:
            raise ConfigError("a robot-mounted camera needs the robot pose of the frame")
        return robot_pose.compose(self.pose)

    def to_dict(self) -> dict[str, Any]:
        """The calibration as the mapping stored under ``cameras.<id>`` in a file."""
        c = self.camera
        return {
            "image_size": [c.width, c.height],
            "intrinsics": {"fx": c.fx, "fy": c.fy, "cx": c.cx, "cy": c.cy},
            "distortion": c.distortion.tolist(),
            "mount": {
                "type": self.mount,
                "rotation": self.pose.rotation.tolist(),
                "translation": self.pose.translation.tolist(),
            },
        }


def _field(mapping: Any, key: str, where: str) -> Any:
    if not isinstance(mapping, dict):
        raise ConfigError(f"{where}: expected a mapping, got {type(mapping).__name__}")
    if key not in mapping:
        raise ConfigError(f"{where}: missing field '{key}'")
    return mapping[key]


def _numbers(value: Any, shape: tuple[int, ...], where: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: expected numbers, got {value!r}") from exc
    if shape and arr.shape != shape:
        raise ConfigError(f"{where}: expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{where}: contains NaN or inf")
    return arr


def make_calibration(width: int, height: int, intrinsics: dict[str, float], distortion: Any, mount: str,
                     rotation: Any, translation: Any, where: str = "camera") -> Calibration:
    """Build and validate one camera's Calibration from its parts (the fields of a file entry or of a
    ``camera_info`` message); ConfigError naming ``where`` and the field."""
    if mount not in MOUNT_TYPES:
        raise ConfigError(f"{where}.mount.type: must be one of {MOUNT_TYPES}, got {mount!r}")
    dist = _numbers(distortion, (), f"{where}.distortion").reshape(-1)
    rot = _numbers(rotation, (3, 3), f"{where}.mount.rotation")
    trans = _numbers(translation, (3,), f"{where}.mount.translation")
    try:
        camera = CameraModel(width=int(width), height=int(height), distortion=dist, **intrinsics)
        pose = RigidTransform(rot, trans)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from exc
    if mount == "static" and pose.translation[2] <= 0:
        raise ConfigError(f"{where}.mount.translation: a static camera must be above the floor (z > 0), got z = {trans[2]}")
    return Calibration(camera=camera, mount=mount, pose=pose)


def calibration_from_dict(data: Any, where: str = "camera") -> Calibration:
    """Build and validate one camera's Calibration from its mapping (see the module docstring)."""
    size = _numbers(_field(data, "image_size", where), (2,), f"{where}.image_size")
    intr = _field(data, "intrinsics", where)
    k = {n: float(_numbers(_field(intr, n, f"{where}.intrinsics"), (), f"{where}.intrinsics.{n}")) for n in ("fx", "fy", "cx", "cy")}
    dist = data.get("distortion", []) if isinstance(data, dict) else []
    mount = _field(data, "mount", where)
    kind = _field(mount, "type", f"{where}.mount")
    rot = _field(mount, "rotation", f"{where}.mount")
    trans = _field(mount, "translation", f"{where}.mount")
    return make_calibration(int(size[0]), int(size[1]), k, dist, kind, rot, trans, where)


def calibrations_from_dict(data: Any, where: str = "calibration") -> dict[str, Calibration]:
    """Validate a whole calibration document (``version`` and ``cameras``) into ``{camera_id: Calibration}``."""
    version = _field(data, "version", where)
    if version != CALIBRATION_VERSION:
        raise ConfigError(f"{where}: unsupported calibration version {version!r} (this pdnav reads version {CALIBRATION_VERSION})")
    cameras = _field(data, "cameras", where)
    if not isinstance(cameras, dict) or not cameras:
        raise ConfigError(f"{where}.cameras: expected a non-empty mapping camera_id -> camera")
    return {str(cid): calibration_from_dict(cam, f"{where}: camera '{cid}'") for cid, cam in cameras.items()}


def load_calibrations(path: str | Path) -> dict[str, Calibration]:
    """Read a YAML or JSON calibration file into ``{camera_id: Calibration}``; ConfigError on any problem."""
    p = Path(path)
    if not p.is_file():
        raise DataNotFoundError(f"calibration file not found: {p}")
    text = p.read_text(encoding="utf-8")
    try:
        data = json.loads(text) if p.suffix.lower() == ".json" else yaml.safe_load(text)
    except (json.JSONDecodeError, yaml.YAMLError) as exc:
        raise ConfigError(f"{p}: not valid {'JSON' if p.suffix.lower() == '.json' else 'YAML'}: {exc}") from exc
    return calibrations_from_dict(data, str(p))


def save_calibrations(path: str | Path, calibrations: dict[str, Calibration]) -> None:
    """Write ``{camera_id: Calibration}`` as a version-1 file; the format follows the suffix (.json or YAML)."""
    p = Path(path)
    doc = {"version": CALIBRATION_VERSION, "cameras": {cid: cal.to_dict() for cid, cal in calibrations.items()}}
    if p.suffix.lower() == ".json":
        p.write_text(json.dumps(doc, indent=2), encoding="utf-8")
    else:
        p.write_text(yaml.safe_dump(doc, sort_keys=False, default_flow_style=None), encoding="utf-8")
