"""pdnav wire messages as Foxglove's well-known schemas (``foxglove.messages``), one pure function each.

Frames of reference: ``map`` is the world (the wire's map frame: x, y on the floor, z up), ``base_link`` the
robot (x forward, z up), and each camera its own optical frame named after the camera (OpenCV axes: x right,
y down, z forward), placed by its calibration under ``map`` (static mount) or ``base_link`` (robot mount).
Image coordinates follow Foxglove: (0, 0) is the top-left corner of the top-left pixel, so a box corner in the
wire's 1-based pixel convention (the top-left pixel's centre is (1, 1)) moves by -0.5 px.
"""

from __future__ import annotations

import math
from typing import Any, Iterable, Mapping

import numpy as np
from foxglove.messages import (ArrowPrimitive, CameraCalibration, CircleAnnotation, Color, CompressedImage,
                               CubePrimitive,
                               CylinderPrimitive, FrameTransform, FrameTransforms, Grid, ImageAnnotations,
                               KeyValuePair, LinePrimitive, LinePrimitiveLineType, PackedElementField,
                               PackedElementFieldNumericType, Point2, Point3, PointsAnnotation, PointsAnnotationType,
                               Pose, Quaternion, SceneEntity, SceneEntityDeletion, SceneEntityDeletionType,
                               SceneUpdate, SpherePrimitive, TextAnnotation, TextPrimitive, Timestamp, Vector2,
                               Vector3)
from scipy.spatial.transform import Rotation

from pdnav_core.geometry.calibration import Calibration
from pdnav_core.io.jpeg import encode_jpeg
from pdnav_core.planning.grid import OccupancyGrid
from pdnav_core.schema import Detections, Frame, Plan, RobotPose, ServiceStats, Tracks

WORLD_FRAME = "map"
ROBOT_FRAME = "base_link"
PERSON_HEIGHT_M = 1.75
PERSON_DIAMETER_M = 0.5
"""The cylinder drawn for a tracked person: an adult's height and shoulder width."""
ELLIPSE_SIGMA = 2.0
"""Covariance ellipses are drawn at 2 sigma, like the viewer's."""
ELLIPSE_POINTS = 32
ROBOT_SIZE_M = (0.6, 0.4, 0.3)
"""The box drawn for the robot: length (along x), width, height."""
PIXEL_SHIFT = -0.5
"""From the wire's 1-based pixel coordinates (pixel centres at integers from 1) to Foxglove's (corner at 0)."""
OPENCV_TO_FOXGLOVE = 0.5
"""From OpenCV pixel coordinates (the top-left pixel's centre at 0) to Foxglove's."""
PERSON_ENTITY = "person/"
MIN_ARROW_SPEED = 0.05
"""m/s below which a person gets no velocity arrow (standing still, up to the tracker's noise)."""

_PALETTE = np.array([[0.90, 0.30, 0.24], [0.20, 0.60, 0.86], [0.18, 0.80, 0.44], [0.95, 0.61, 0.07],
                     [0.61, 0.35, 0.71], [0.10, 0.74, 0.61], [0.91, 0.49, 0.13], [0.93, 0.44, 0.71]])
BOX_COLOR = Color(r=0.2, g=1.0, b=0.2, a=1.0)
TEXT_COLOR = Color(r=1.0, g=1.0, b=1.0, a=1.0)
TEXT_BACKGROUND = Color(r=0.0, g=0.0, b=0.0, a=0.6)
ROBOT_COLOR = Color(r=0.3, g=0.3, b=0.9, a=0.9)
PLAN_COLOR = Color(r=1.0, g=0.84, b=0.0, a=1.0)


def stamp(seconds: float) -> Timestamp:
    """A Foxglove timestamp of a wire time (s since the Unix epoch)."""
    return Timestamp.from_epoch_secs(seconds)


def track_rgb(track_id: int) -> tuple[float, float, float]:
    """The colour of track ``track_id`` (a fixed palette, so an id keeps its colour), RGB in 0..1."""
    r, g, b = _PALETTE[track_id % len(_PALETTE)]
    return float(r), float(g), float(b)


def track_color(track_id: int, alpha: float = 0.8) -> Color:
    r, g, b = track_rgb(track_id)
    return Color(r=r, g=g, b=b, a=alpha)


def quaternion_xyzw(rotation: np.ndarray) -> tuple[float, float, float, float]:
    """The unit quaternion (x, y, z, w) of a 3x3 rotation matrix."""
    x, y, z, w = Rotation.from_matrix(rotation).as_quat()
    return float(x), float(y), float(z), float(w)


def yaw_xyzw(theta: float) -> tuple[float, float, float, float]:
    """The unit quaternion (x, y, z, w) of a rotation by ``theta`` rad about z."""
    return 0.0, 0.0, math.sin(theta / 2), math.cos(theta / 2)


def _quaternion(rotation: np.ndarray) -> Quaternion:
    x, y, z, w = quaternion_xyzw(rotation)
    return Quaternion(x=x, y=y, z=z, w=w)


def _yaw(theta: float) -> Quaternion:
    x, y, z, w = yaw_xyzw(theta)
    return Quaternion(x=x, y=y, z=z, w=w)


def _pose(x: float, y: float, z: float = 0.0, theta: float = 0.0) -> Pose:
    return Pose(position=Vector3(x=float(x), y=float(y), z=float(z)), orientation=_yaw(theta))


# ------------------------------------------------------------------------------------------------ cameras
def ros_distortion(distortion: np.ndarray) -> tuple[str, list[float]]:
    """The ROS (and Foxglove) distortion model and coefficients of OpenCV coefficients: ``plumb_bob`` (k1 k2 p1 p2
    k3; 0 or 4 coefficients padded with zeros) or ``rational_polynomial`` (the first 8 of 8, 12 or 14: ROS has no
    model for OpenCV's thin-prism and tilt terms)."""
    d = [float(v) for v in np.asarray(distortion, dtype=np.float64).reshape(-1)]
    if len(d) <= 5:
        return "plumb_bob", d + [0.0] * (5 - len(d))
    return "rational_polynomial", d[:8]


def intrinsic_matrices(cal: Calibration) -> tuple[list[float], list[float]]:
    """The 3x3 intrinsic matrix K and the 3x4 projection P of the (unrectified) camera, row-major."""
    c = cal.camera
    return ([c.fx, 0.0, c.cx, 0.0, c.fy, c.cy, 0.0, 0.0, 1.0],
            [c.fx, 0.0, c.cx, 0.0, 0.0, c.fy, c.cy, 0.0, 0.0, 0.0, 1.0, 0.0])


def camera_calibration(camera: str, cal: Calibration, seconds: float) -> CameraCalibration:
    """The camera's intrinsics as a CameraCalibration in its optical frame (for the 3D panel's camera frustum and
    for drawing the scene over the image)."""
    model, d = ros_distortion(cal.camera.distortion)
    k, p = intrinsic_matrices(cal)
    return CameraCalibration(timestamp=stamp(seconds), frame_id=camera, width=cal.camera.width,
                             height=cal.camera.height, distortion_model=model, D=d, K=k,
                             R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], P=p)


def jpeg_bytes(frame: Frame) -> bytes:
    """The frame as JPEG: a JPEG frame's bytes exactly as on the wire; a ``bgr8`` frame encoded once (quality 90)."""
    if frame.encoding == "jpeg":
        return frame.data
    bgr = np.frombuffer(frame.data, np.uint8).reshape(frame.height, frame.width, 3)
    return encode_jpeg(bgr[:, :, ::-1], quality=90)


def image(frame: Frame) -> CompressedImage:
    """The frame as a CompressedImage in its camera's frame (:func:`jpeg_bytes`)."""
    return CompressedImage(timestamp=stamp(frame.stamp), frame_id=frame.camera, data=jpeg_bytes(frame),
                           format="jpeg")


def box_track_ids(boxes: np.ndarray, feet: Mapping[int, tuple[float, float]]) -> list[int | None]:
    """For each box ``[x, y, w, h, score]`` (1-based px), the id of the track whose foot point (OpenCV px) lies
    nearest its bottom centre, within half the box's width; each track labels one box at most."""
    out: list[int | None] = [None] * len(boxes)
    if not len(boxes) or not feet:
        return out
    ids = list(feet)
    uv = np.array([feet[i] for i in ids]) + 1.0  # OpenCV -> 1-based, the boxes' convention
    bottom = np.stack([boxes[:, 0] + boxes[:, 2] / 2, boxes[:, 1] + boxes[:, 3]], axis=1)
    dist = np.linalg.norm(bottom[:, None, :] - uv[None, :, :], axis=2)
    for flat in np.argsort(dist, axis=None):
        b, t = np.unravel_index(flat, dist.shape)
        if dist[b, t] > boxes[b, 2] / 2:
            break
        if out[b] is None and ids[t] not in out:
            out[b] = ids[t]
    return out


def annotations(det: Detections, feet: Mapping[int, tuple[float, float]] | None = None) -> ImageAnnotations:
    """One camera frame's detections drawn on its image: each box (a closed outline), its score and, when a
    track's foot point ``feet`` (``{id: (u, v)}`` in OpenCV px) falls at its bottom, that track's id; a circle at
    each box's foot point (bottom centre)."""
    t = stamp(det.stamp)
    feet = feet or {}
    ids = box_track_ids(det.boxes, feet)
    outlines, circles, texts = [], [], []
    for (x, y, w, h, score), tid in zip(det.boxes.tolist(), ids):
        x0, y0 = x + PIXEL_SHIFT, y + PIXEL_SHIFT
        corners = [Point2(x=x0, y=y0), Point2(x=x0 + w, y=y0), Point2(x=x0 + w, y=y0 + h), Point2(x=x0, y=y0 + h)]
        color = track_color(tid, 1.0) if tid is not None else BOX_COLOR
        outlines.append(PointsAnnotation(timestamp=t, type=PointsAnnotationType.LineLoop, points=corners,
                                         outline_color=color, thickness=2.0))
        label = f"{score:.1f}" if tid is None else f"#{tid} {score:.1f}"
        texts.append(TextAnnotation(timestamp=t, position=Point2(x=x0, y=y0 - 2.0), text=label, font_size=14.0,
                                    text_color=TEXT_COLOR, background_color=TEXT_BACKGROUND))
        circles.append(CircleAnnotation(timestamp=t, position=Point2(x=x0 + w / 2, y=y0 + h), diameter=8.0,
                                        thickness=2.0, fill_color=color, outline_color=color))
    return ImageAnnotations(circles=circles, points=outlines, texts=texts,
                            metadata=[KeyValuePair(key="seq", value=str(det.seq))])


# ------------------------------------------------------------------------------------------------- scene
def ellipse(x: float, y: float, cov: np.ndarray, closed: bool = False) -> np.ndarray:
    """ELLIPSE_POINTS points (x, y) of the ELLIPSE_SIGMA ring of covariance ``cov`` around (x, y); ``closed``
    repeats the first point at the end (for a line strip)."""
    vals, vecs = np.linalg.eigh(np.asarray(cov, dtype=np.float64))
    radii = ELLIPSE_SIGMA * np.sqrt(np.clip(vals, 0.0, None))
    a = np.linspace(0.0, 2 * np.pi, ELLIPSE_POINTS + closed, endpoint=closed)
    return (vecs @ (radii[:, None] * np.stack([np.cos(a), np.sin(a)]))).T + [x, y]


def person_entity(track: Any, t: Timestamp) -> SceneEntity:
    """One tracked person in the ``map`` frame: a person-sized cylinder standing at the position, an arrow of
    the velocity (1 s of motion long), the 2-sigma covariance ellipse on the floor and the id above the head."""
    color = track_color(track.id)
    speed = math.hypot(track.vx, track.vy)
    heading = _pose(track.x, track.y, 1.0, math.atan2(track.vy, track.vx))
    arrows = [ArrowPrimitive(pose=heading, shaft_length=speed, shaft_diameter=0.05, head_length=0.15,
                             head_diameter=0.15, color=color)] if speed > MIN_ARROW_SPEED else []
    return SceneEntity(
        timestamp=t, frame_id=WORLD_FRAME, id=f"{PERSON_ENTITY}{track.id}",
        metadata=[KeyValuePair(key="id", value=str(track.id)), KeyValuePair(key="vx", value=f"{track.vx:.3f}"),
                  KeyValuePair(key="vy", value=f"{track.vy:.3f}")],
        cylinders=[CylinderPrimitive(pose=_pose(track.x, track.y, PERSON_HEIGHT_M / 2),
                                     size=Vector3(x=PERSON_DIAMETER_M, y=PERSON_DIAMETER_M, z=PERSON_HEIGHT_M),
                                     bottom_scale=1.0, top_scale=1.0, color=color)],
        arrows=arrows,
        lines=[LinePrimitive(type=LinePrimitiveLineType.LineLoop, thickness=0.03,
                             points=[Point3(x=float(px), y=float(py), z=0.02)
                                     for px, py in ellipse(track.x, track.y, track.cov)], color=color)],
        texts=[TextPrimitive(pose=_pose(track.x, track.y, PERSON_HEIGHT_M + 0.3), billboard=True, font_size=16.0,
                             scale_invariant=True, color=TEXT_COLOR, text=str(track.id))])


def people(tracks: Tracks, gone: Iterable[int] = ()) -> SceneUpdate:
    """Every tracked person of ``tracks`` (``person_entity``), and deletions of the ids in ``gone`` (tracks shown
    before that are no longer there)."""
    t = stamp(tracks.stamp)
    deletions = [SceneEntityDeletion(timestamp=t, type=SceneEntityDeletionType.MatchingId, id=f"{PERSON_ENTITY}{i}")
                 for i in gone]
    return SceneUpdate(deletions=deletions, entities=[person_entity(tr, t) for tr in tracks.tracks])


def robot(pose: RobotPose) -> SceneUpdate:
    """The robot in the ``map`` frame: a box at its pose and an arrow of its heading."""
    t = stamp(pose.stamp)
    length, width, height = ROBOT_SIZE_M
    entity = SceneEntity(
        timestamp=t, frame_id=WORLD_FRAME, id="robot",
        cubes=[CubePrimitive(pose=_pose(pose.x, pose.y, height / 2, pose.theta),
                             size=Vector3(x=length, y=width, z=height), color=ROBOT_COLOR)],
        arrows=[ArrowPrimitive(pose=_pose(pose.x, pose.y, height, pose.theta), shaft_length=0.5, shaft_diameter=0.05,
                               head_length=0.2, head_diameter=0.15, color=ROBOT_COLOR)])
    return SceneUpdate(entities=[entity])


def plan(msg: Plan) -> SceneUpdate:
    """The planned path on the floor of the ``map`` frame (a line through the waypoints, start to goal) and the
    goal (a sphere); status, cost and reason as metadata."""
    t = stamp(msg.stamp)
    points = [Point3(x=float(x), y=float(y), z=0.05) for x, y in msg.waypoints.tolist()]
    goal = [SpherePrimitive(pose=_pose(gx, gy, 0.15), size=Vector3(x=0.3, y=0.3, z=0.3), color=PLAN_COLOR)
            for gx, gy in msg.goal.tolist()]
    entity = SceneEntity(
        timestamp=t, frame_id=WORLD_FRAME, id="plan",
        metadata=[KeyValuePair(key="status", value=msg.status), KeyValuePair(key="cost", value=f"{msg.cost:.3f}"),
                  KeyValuePair(key="reason", value=msg.reason)],
        lines=[LinePrimitive(type=LinePrimitiveLineType.LineStrip, thickness=0.08, points=points,
                             color=PLAN_COLOR)] if points else [],
        spheres=goal)
    return SceneUpdate(entities=[entity])


# ----------------------------------------------------------------------------------------- frames and map
def robot_transform(pose: RobotPose) -> FrameTransform:
    """``map`` <- ``base_link`` at the robot's pose."""
    return FrameTransform(timestamp=stamp(pose.stamp), parent_frame_id=WORLD_FRAME, child_frame_id=ROBOT_FRAME,
                          translation=Vector3(x=pose.x, y=pose.y, z=0.0), rotation=_yaw(pose.theta))


def camera_transform(camera: str, cal: Calibration, seconds: float) -> FrameTransform:
    """The camera's optical frame under ``map`` (static mount) or ``base_link`` (robot mount), from its calibration."""
    tx, ty, tz = (float(v) for v in cal.pose.translation)
    parent = WORLD_FRAME if cal.mount == "static" else ROBOT_FRAME
    return FrameTransform(timestamp=stamp(seconds), parent_frame_id=parent, child_frame_id=camera,
                          translation=Vector3(x=tx, y=ty, z=tz), rotation=_quaternion(cal.pose.rotation))


def transforms(seconds: float, calibrations: Mapping[str, Calibration], pose: RobotPose | None) -> FrameTransforms:
    """The frame tree at time ``seconds``: the robot (when its pose is known) and every calibrated camera."""
    tfs = [robot_transform(pose)] if pose is not None else []
    tfs += [camera_transform(name, cal, seconds) for name, cal in sorted(calibrations.items())]
    return FrameTransforms(transforms=tfs)


def grid(occupancy: OccupancyGrid, seconds: float) -> Grid:
    """The floor map as a Grid in the ``map`` frame: one int8 field ``occupancy`` per cell, ROS values (-1 unknown,
    0 free .. 100 occupied), row 0 at the map's origin, rows along +y."""
    ny, nx = occupancy.occupancy.shape
    ox, oy = occupancy.origin
    return Grid(timestamp=stamp(seconds), frame_id=WORLD_FRAME, pose=_pose(ox, oy), column_count=nx,
                cell_size=Vector2(x=occupancy.resolution, y=occupancy.resolution), row_stride=nx, cell_stride=1,
                fields=[PackedElementField(name="occupancy", offset=0, type=PackedElementFieldNumericType.Int8)],
                data=np.ascontiguousarray(occupancy.occupancy, dtype=np.int8).tobytes())


def stats(msg: ServiceStats) -> dict[str, Any]:
    """A service's stats as plain JSON (the wire fields; the channel's schema is the wire's JSON schema)."""
    return msg.to_wire()
