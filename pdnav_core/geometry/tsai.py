"""Tsai camera calibrations (the XML of PETS 2009 and other multi-camera people datasets) as pdnav calibrations.

Tsai's model (Tsai 1987; R. Willson's reference code), world point ``P_w`` in mm:

    P_c = R P_w + T,            R = R_z(rz) R_y(ry) R_x(rx)
    X_u = f x_c / z_c,          Y_u = f y_c / z_c                      (undistorted sensor point, mm)
    X_u = X_d (1 + κ1 r_d²),    Y_u = Y_d (1 + κ1 r_d²),  r_d² = X_d² + Y_d²
    u = s_x X_d / d'_x + C_x,   v = Y_d / d'_y + C_y                   (pixels)

with ``d'_x = dpx`` (the effective horizontal pixel pitch, ``dx · ncx / nfx``) and ``d'_y = dpy``. As a pinhole
camera: ``fx = f s_x / d'_x``, ``fy = f / d'_y``, ``(cx, cy) = (C_x, C_y)``, and in normalised coordinates
``x = X / f`` Tsai's radial model maps *distorted* to undistorted, ``x_u = x_d (1 + κ1 f² r_d²)``, where OpenCV
maps undistorted to distorted, ``x_d = x_u (1 + k1 r_u² + k2 r_u⁴ + k3 r_u⁶)`` (strong distortion: divided by
``1 + k4 r_u² + k5 r_u⁴ + k6 r_u⁶``). The coefficients are fitted by linear least squares to ``x_d / x_u``
sampled over the image; the residual reported is the largest
and RMS pixel distance between Tsai's and the fitted model's distorted pixels on a grid over the image. The
world becomes metres (``P_w / 1000``) and the pose world←camera is ``(R^T, -R^T T / 1000)``.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pdnav_core.errors import ConfigError
from pdnav_core.geometry.calibration import Calibration
from pdnav_core.geometry.camera import CameraModel
from pdnav_core.geometry.transforms import RigidTransform

_FIELDS = {
    "Geometry": ("width", "height", "ncx", "nfx", "dx", "dy", "dpx", "dpy"),
    "Intrinsic": ("focal", "kappa1", "cx", "cy", "sx"),
    "Extrinsic": ("tx", "ty", "tz", "rx", "ry", "rz"),
}


@dataclass(frozen=True)
class TsaiCamera:
    """A Tsai calibration: sensor geometry (px, mm), intrinsics (f mm, κ1 1/mm², C px, s_x) and extrinsics (mm, rad)."""

    width: int
    height: int
    ncx: float
    nfx: float
    dx: float
    dy: float
    dpx: float
    dpy: float
    focal: float
    kappa1: float
    cx: float
    cy: float
    sx: float
    tx: float
    ty: float
    tz: float
    rx: float
    ry: float
    rz: float

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            if not np.isfinite(getattr(self, name)):
                raise ConfigError(f"Tsai camera: {name} must be finite, got {getattr(self, name)!r}")
        if min(self.width, self.height, self.dpx, self.dpy, self.focal, self.sx) <= 0:
            raise ConfigError("Tsai camera: width, height, dpx, dpy, focal and sx must be positive")

    @property
    def rotation(self) -> np.ndarray:
        """R (camera←world) = R_z(rz) R_y(ry) R_x(rx), as in Willson's code."""
        sa, ca = np.sin(self.rx), np.cos(self.rx)
        sb, cb = np.sin(self.ry), np.cos(self.ry)
        sg, cg = np.sin(self.rz), np.cos(self.rz)
        return np.array([
            [cb * cg, cg * sa * sb - ca * sg, sa * sg + ca * cg * sb],
            [cb * sg, sa * sb * sg + ca * cg, ca * sb * sg - cg * sa],
            [-sb, cb * sa, ca * cb],
        ])

    def distorted_from_pixels(self, pixels: np.ndarray) -> np.ndarray:
        """Distorted sensor points (n, 2) in mm of pixels (n, 2)."""
        p = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        return np.column_stack([(p[:, 0] - self.cx) * self.dpx / self.sx, (p[:, 1] - self.cy) * self.dpy])


def read_tsai_xml(path: str | Path) -> TsaiCamera:
    """Parse a Tsai XML file (``<Geometry>``, ``<Intrinsic>``, ``<Extrinsic>`` elements with numeric attributes)."""
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise ConfigError(f"{path}: not a readable Tsai XML file: {exc}") from exc
    values: dict[str, float] = {}
    for tag, names in _FIELDS.items():
        el = root if root.tag == tag else root.find(f".//{tag}")
        if el is None:
            raise ConfigError(f"{path}: no <{tag}> element")
        for name in names:
            raw = el.get(name)
            if raw is None:
                raise ConfigError(f"{path}: <{tag}> lacks the attribute {name!r}")
            try:
                values[name] = float(raw)
            except ValueError as exc:
                raise ConfigError(f"{path}: <{tag} {name}={raw!r}> is not a number") from exc
    values["width"], values["height"] = int(values["width"]), int(values["height"])
    return TsaiCamera(**values)  # type: ignore[arg-type]


@dataclass(frozen=True)
class TsaiConversion:
    """The pdnav calibration of a Tsai camera and its distortion fit's residual (px, over the image)."""

    calibration: Calibration
    max_residual_px: float
    rms_residual_px: float


def tsai_to_calibration(tsai: TsaiCamera, grid: int = 41, tolerance_px: float = 0.05) -> TsaiConversion:
    """Convert a Tsai camera (module docstring): pinhole + OpenCV ``k1 k2 p1 p2 k3`` (tangential 0), world in m;
    where that leaves a residual over ``tolerance_px``, the rational model ``k1 k2 p1 p2 k3 k4 k5 k6`` (the
    denominator ``1 + k4 r² + k5 r⁴ + k6 r⁶``, fitted linearly the same way) if it does better."""
    f = tsai.focal
    fx, fy = f * tsai.sx / tsai.dpx, f / tsai.dpy
    uu, vv = np.meshgrid(np.linspace(0, tsai.width - 1, grid), np.linspace(0, tsai.height - 1, grid))
    pix = np.column_stack([uu.ravel(), vv.ravel()])
    xd = tsai.distorted_from_pixels(pix) / f  # normalised distorted
    factor = 1 + tsai.kappa1 * f**2 * np.sum(xd**2, axis=1)
    if np.any(factor <= 0):
        raise ConfigError("Tsai camera: kappa1 folds the image (1 + κ1 r² ≤ 0 inside it)")
    xu = xd * factor[:, None]
    ru2 = np.sum(xu**2, axis=1)
    keep = ru2 > 1e-12
    g = 1 / factor
    best: tuple[float, float, CameraModel] | None = None
    for rational in (False, True):
        cols = [ru2, ru2**2, ru2**3] + ([-g * ru2, -g * ru2**2, -g * ru2**3] if rational else [])
        k, *_ = np.linalg.lstsq(np.column_stack(cols)[keep], (g - 1)[keep], rcond=None)
        dist = np.array([k[0], k[1], 0.0, 0.0, k[2], *k[3:]])
        cam = CameraModel(fx=fx, fy=fy, cx=tsai.cx, cy=tsai.cy, width=tsai.width, height=tsai.height, distortion=dist)
        # residual: the fitted model's pixels of the Tsai-undistorted rays against the grid pixels
        back, _ = cam.project(np.column_stack([xu, np.ones(len(xu))]))
        err = np.linalg.norm(back - pix, axis=1)
        if best is None or err.max() < best[0]:
            best = (float(err.max()), float(np.sqrt(np.mean(err**2))), cam)
        if best[0] <= tolerance_px:
            break
    assert best is not None
    r = tsai.rotation
    t = np.array([tsai.tx, tsai.ty, tsai.tz]) / 1000.0
    pose = RigidTransform(rotation=r.T, translation=-r.T @ t)
    return TsaiConversion(Calibration(camera=best[2], mount="static", pose=pose), best[0], best[1])
