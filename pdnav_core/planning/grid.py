"""Occupancy grid of the static map, loaded from the ROS ``map_server`` format or built from an array.

Cell ``[iy, ix]`` covers world ``x in [ox + ix*res, ox + (ix+1)*res)``, ``y in [oy + iy*res, oy + (iy+1)*res)``:
row 0 is at the map origin (the bottom of the map image), the same order as ``nav_msgs/OccupancyGrid.data``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import yaml

from pdnav_core.errors import ConfigError, DataNotFoundError, InputError

#: Value of an unknown cell in :attr:`OccupancyGrid.occupancy` (ROS convention).
UNKNOWN = -1
#: Value of an occupied cell in :attr:`OccupancyGrid.occupancy`.
OCCUPIED = 100
#: Value of a free cell in :attr:`OccupancyGrid.occupancy`.
FREE = 0


@dataclass(frozen=True)
class MapYaml:
    """The fields of a ``map_server`` YAML file, with the ROS defaults."""

    image: Path
    resolution: float
    origin: tuple[float, float, float]
    occupied_thresh: float = 0.65
    free_thresh: float = 0.196
    negate: bool = False
    mode: str = "trinary"


def _read_map_yaml(path: Path) -> MapYaml:
    if not path.is_file():
        raise DataNotFoundError(f"map YAML not found: {path}")
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"map YAML {path} is not valid YAML: {exc}") from exc
    if not isinstance(doc, dict):
        raise ConfigError(f"map YAML {path} must be a mapping, got {type(doc).__name__}")
    for key in ("image", "resolution", "origin"):
        if key not in doc:
            raise ConfigError(f"map YAML {path} lacks the required key {key!r}")
    image = Path(str(doc["image"]))
    if not image.is_absolute():
        image = path.parent / image
    origin = doc["origin"]
    if not isinstance(origin, (list, tuple)) or len(origin) != 3:
        raise ConfigError(f"map YAML {path}: origin must be [x, y, yaw], got {origin!r}")
    try:
        fields = MapYaml(
            image=image,
            resolution=float(doc["resolution"]),
            origin=(float(origin[0]), float(origin[1]), float(origin[2])),
            occupied_thresh=float(doc.get("occupied_thresh", 0.65)),
            free_thresh=float(doc.get("free_thresh", 0.196)),
            negate=bool(int(doc.get("negate", 0))),
            mode=str(doc.get("mode", "trinary")),
        )
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"map YAML {path}: a field has the wrong type: {exc}") from exc
    if not 0.0 <= fields.free_thresh < fields.occupied_thresh <= 1.0:
        raise ConfigError(
            f"map YAML {path}: need 0 <= free_thresh < occupied_thresh <= 1, "
            f"got free_thresh={fields.free_thresh}, occupied_thresh={fields.occupied_thresh}"
        )
    if fields.mode not in ("trinary", "scale", "raw"):
        raise ConfigError(f"map YAML {path}: mode must be trinary, scale or raw, got {fields.mode!r}")
    if abs(fields.origin[2]) > 1e-9:
        raise ConfigError(f"map YAML {path}: a rotated origin (yaw={fields.origin[2]}) is not supported")
    return fields


def _pixels_to_occupancy(gray: np.ndarray, meta: MapYaml) -> np.ndarray:
    """map_server's rule: p = (255 - v)/255 (or v/255 if negate); p > occupied -> 100, p < free -> 0, else -1."""
    if meta.mode == "raw":
        raw = gray.astype(np.int16)
        return np.where(raw > 100, UNKNOWN, raw).astype(np.int8)
    v = gray.astype(np.float64)
    p = v / 255.0 if meta.negate else (255.0 - v) / 255.0
    occ = np.full(gray.shape, UNKNOWN, dtype=np.int8)
    occ[p > meta.occupied_thresh] = OCCUPIED
    occ[p < meta.free_thresh] = FREE
    if meta.mode == "scale":
        mid = (p >= meta.free_thresh) & (p <= meta.occupied_thresh)
        scaled = 99.0 * (p - meta.free_thresh) / (meta.occupied_thresh - meta.free_thresh)
        occ[mid] = np.rint(scaled[mid]).astype(np.int8)
    return occ


class OccupancyGrid:
    """A static 2D occupancy map: ``occupancy[iy, ix]`` in ROS values (-1 unknown, 0 free ... 100 occupied)."""

    def __init__(
        self,
        occupancy: np.ndarray,
        resolution: float,
        origin: tuple[float, float] = (0.0, 0.0),
        occupied_thresh: int = 65,
        unknown_is_obstacle: bool = True,
    ) -> None:
        occ = np.asarray(occupancy)
        if occ.ndim != 2 or occ.size == 0:
            raise InputError(f"occupancy grid must be a non-empty 2D array, got shape {occ.shape}")
        if not (math.isfinite(resolution) and resolution > 0):
            raise InputError(f"map resolution must be a positive number of metres per cell, got {resolution}")
        if len(origin) != 2 or not all(math.isfinite(float(o)) for o in origin):
            raise InputError(f"map origin must be finite (x, y) metres, got {origin}")
        self.occupancy = occ.astype(np.int8)
        self.resolution = float(resolution)
        self.origin = (float(origin[0]), float(origin[1]))
        self.obstacle = self.occupancy >= occupied_thresh
        if unknown_is_obstacle:
            self.obstacle |= self.occupancy < 0
        if self.obstacle.all():
            raise InputError("map has no free cell: every cell is occupied or unknown")

    @classmethod
    def from_array(
        cls, arr: np.ndarray, resolution: float, origin: tuple[float, float] = (0.0, 0.0), **kwargs: object
    ) -> OccupancyGrid:
        """A grid from an array indexed ``[iy, ix]`` with row 0 at ``origin``.

        A boolean array means True = occupied; a numeric one uses ROS values (-1 unknown, 0..100, occupied
        from ``occupied_thresh``=65).
        """
        a = np.asarray(arr)
        if a.dtype == bool:
            a = np.where(a, OCCUPIED, FREE).astype(np.int8)
        elif not np.issubdtype(a.dtype, np.number):
            raise InputError(f"occupancy array must be boolean or numeric, got dtype {a.dtype}")
        elif a.size and not np.isfinite(a).all():
            raise InputError("occupancy array contains NaN or infinite values")
        return cls(a, resolution, origin, **kwargs)  # type: ignore[arg-type]

    @classmethod
    def from_yaml(cls, path: str | Path, unknown_is_obstacle: bool = True) -> OccupancyGrid:
        """Load a ROS ``map_server`` map (YAML + PGM/PNG image); errors name the bad field or file."""
        path = Path(path)
        meta = _read_map_yaml(path)
        if not meta.image.is_file():
            raise DataNotFoundError(f"map image {meta.image} named by {path} does not exist")
        img = cv2.imread(str(meta.image), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise InputError(f"map image {meta.image} cannot be decoded (corrupt or not an image)")
        if img.ndim == 3:
            img = img[:, :, :3].mean(axis=2)  # map_server averages the colour channels, ignoring alpha
        if img.dtype != np.uint8:
            img = np.clip(img, 0, 255).astype(np.uint8)
        occ = _pixels_to_occupancy(np.flipud(img), meta)  # image row 0 is the top (max y) of the map
        return cls(occ, meta.resolution, meta.origin[:2], unknown_is_obstacle=unknown_is_obstacle)

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols) = (cells along y, cells along x)."""
        return self.obstacle.shape  # type: ignore[return-value]

    @property
    def size_m(self) -> tuple[float, float]:
        """(width, height) of the map in metres."""
        return self.shape[1] * self.resolution, self.shape[0] * self.resolution

    def world_to_cell(self, x: float, y: float) -> tuple[int, int]:
        """The (iy, ix) cell containing the world point; may be outside the grid."""
        return (
            int(math.floor((y - self.origin[1]) / self.resolution)),
            int(math.floor((x - self.origin[0]) / self.resolution)),
        )

    def cell_to_world(self, iy: np.ndarray | int, ix: np.ndarray | int) -> tuple[np.ndarray, np.ndarray]:
        """World (x, y) of cell centres."""
        return (
            self.origin[0] + (np.asarray(ix) + 0.5) * self.resolution,
            self.origin[1] + (np.asarray(iy) + 0.5) * self.resolution,
        )

    def contains(self, x: float, y: float) -> bool:
        """Whether the world point lies on the map (False, not an overflow, for a huge or non-finite one)."""
        fx = (x - self.origin[0]) / self.resolution
        fy = (y - self.origin[1]) / self.resolution
        return bool(0 <= fy < self.shape[0] and 0 <= fx < self.shape[1])

    def obstacle_distance(self) -> np.ndarray:
        """Euclidean distance in metres from every cell centre to the nearest obstacle cell (0 inside one)."""
        free = np.ascontiguousarray((~self.obstacle).astype(np.uint8))
        dist = cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        return dist.astype(np.float64) * self.resolution

    def inflated(self, radius: float) -> np.ndarray:
        """Obstacle mask grown by ``radius`` metres: cells where a robot of that radius would touch an obstacle."""
        if not (math.isfinite(radius) and radius >= 0):
            raise InputError(f"inflation radius must be >= 0 metres, got {radius}")
        # an obstacle cell reaches half a cell towards its neighbour's centre
        return self.obstacle_distance() - 0.5 * self.resolution < radius
