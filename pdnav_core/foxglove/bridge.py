"""From pdnav samples (a key and its wire payload) to Foxglove topics and messages: what the live Foxglove server,
the Foxglove recording profile and ``pdnav convert`` all publish, so the three show the same thing.

Topics (``TOPICS`` documents them; schemas are Foxglove's well-known ones unless said):

- ``/pdnav/<camera>/image``: CompressedImage, the frame's JPEG bytes as on the wire;
- ``/pdnav/<camera>/annotations``: ImageAnnotations of that camera's detections (boxes, scores, track ids,
  foot points);
- ``/pdnav/<camera>/calibration``: CameraCalibration of that camera (its frustum in the 3D panel);
- ``/pdnav/people``, ``/pdnav/robot``, ``/pdnav/plan``: SceneUpdate (the tracked people, the robot, the path);
- ``/tf``: FrameTransforms (``map`` <- ``base_link`` on every pose; every camera from its calibration);
- ``/pdnav/map``: Grid of the floor map (when one is given);
- ``/pdnav/stats``: every service's stats as JSON (schema ``pdnav.service_stats``, the wire's own).

Proposals and goals have nothing of their own to show (the verified detections are shown; the plan draws the goal
it is for): they give no message. Any other key is refused.

The map, the frame tree and the camera calibrations are sent again every ``REPEAT_S`` seconds (of sample time, or
of wall time through ``repeat``), so a client that connects late, or a recording opened in the middle, still has
them. Thread-safe; a message that is not valid raises the schema's SchemaError (the caller counts it).
"""

from __future__ import annotations

import threading
from typing import Any, Mapping

import numpy as np
from foxglove.messages import FrameTransforms

from pdnav_core.foxglove import convert
from pdnav_core.geometry.calibration import Calibration, load_calibrations
from pdnav_core.geometry.floor import foot_pixels
from pdnav_core.planning.grid import OccupancyGrid
from pdnav_core.schema import (MAX_CAMERAS, CameraInfo, Detections, Frame, Keys, LimitError, Plan, RobotPose,
                               SchemaError, ServiceStats, Tracks, check_camera_key)

PEOPLE_TOPIC = "/pdnav/people"
ROBOT_TOPIC = "/pdnav/robot"
PLAN_TOPIC = "/pdnav/plan"
TF_TOPIC = "/tf"
MAP_TOPIC = "/pdnav/map"
STATS_TOPIC = "/pdnav/stats"
REPEAT_S = 1.0
TOPICS = {
    "/pdnav/<camera>/image": "foxglove.CompressedImage",
    "/pdnav/<camera>/annotations": "foxglove.ImageAnnotations",
    "/pdnav/<camera>/calibration": "foxglove.CameraCalibration",
    PEOPLE_TOPIC: "foxglove.SceneUpdate",
    ROBOT_TOPIC: "foxglove.SceneUpdate",
    PLAN_TOPIC: "foxglove.SceneUpdate",
    TF_TOPIC: "foxglove.FrameTransforms",
    MAP_TOPIC: "foxglove.Grid",
    STATS_TOPIC: "pdnav.service_stats (JSON)",
}
FIXED_TOPICS = {PEOPLE_TOPIC: "SceneUpdate", ROBOT_TOPIC: "SceneUpdate", PLAN_TOPIC: "SceneUpdate",
                TF_TOPIC: "FrameTransforms", MAP_TOPIC: "Grid", STATS_TOPIC: "json"}
"""The topics that do not depend on the cameras: topic -> schema class name (``json``: the stats)."""


def image_topic(camera: str) -> str:
    return f"/pdnav/{camera}/image"


def annotations_topic(camera: str) -> str:
    return f"/pdnav/{camera}/annotations"


def calibration_topic(camera: str) -> str:
    return f"/pdnav/{camera}/calibration"


def scene_files(calibration: str | None, floor_map: str | None) -> tuple[dict[str, Calibration], OccupancyGrid | None]:
    """The calibrations and floor map a bridge draws, from a calibration file and a ROS map YAML (each optional)."""
    return (load_calibrations(calibration) if calibration else {},
            OccupancyGrid.from_yaml(floor_map) if floor_map else None)


Output = tuple[str, Any]
"""A topic and its message (a ``foxglove.messages`` object, or a dict for a JSON topic)."""


class FoxgloveBridge:
    """The state between pdnav samples and Foxglove messages: calibrations, the robot pose, the people shown.

    ``fixed_calibrations`` (from a calibration file) win over ``cam/*/info``; ``floor_map`` is drawn as the Grid.
    At most ``max_cameras`` cameras are shown (a new one past it: LimitError ``too_many_cameras``)."""

    def __init__(self, keys: Keys, fixed_calibrations: Mapping[str, Calibration] | None = None,
                 floor_map: OccupancyGrid | None = None, max_cameras: int = MAX_CAMERAS) -> None:
        self.keys = keys
        self.fixed = dict(fixed_calibrations or {})
        self.calibrations: dict[str, Calibration] = dict(self.fixed)
        self.floor_map = floor_map
        self.max_cameras = max_cameras
        self.cameras: set[str] = set()
        self.pose: RobotPose | None = None
        self.tracks: Tracks | None = None
        self.shown: set[int] = set()
        self._repeated: float | None = None
        self._lock = threading.Lock()

    def fixed_topics(self) -> dict[str, str]:
        """The topics this bridge sends whatever the cameras (``FIXED_TOPICS``, the map only with a floor map)."""
        return {t: k for t, k in FIXED_TOPICS.items() if t != MAP_TOPIC or self.floor_map is not None}

    # -- samples
    def on_sample(self, key: str, payload: bytes, now: float) -> list[Output]:
        """The Foxglove messages of one sample received at ``now`` (s since the epoch), the map, frame tree and
        calibrations first when they are due again."""
        root = self.keys.root + "/"
        part = key[len(root):].split("/") if key.startswith(root) else []
        with self._lock:
            out = self._repeat(now)
            if len(part) == 3 and part[0] == "cam":
                out += self._camera(key, part[2], payload)
            elif part == ["tracks"]:
                out += self._tracks(payload)
            elif part == ["robot", "pose"]:
                out += self._pose(payload)
            elif part == ["robot", "plan"]:
                out.append((PLAN_TOPIC, convert.plan(Plan.decode(payload))))
            elif len(part) == 3 and part[0] == "stats":
                out.append((STATS_TOPIC, convert.stats(ServiceStats.decode(payload))))
            elif part != ["robot", "goal"]:
                raise SchemaError(f"key {key!r} is not a pdnav key under {self.keys.root}")
            return out

    def repeat(self, now: float) -> list[Output]:
        """The map, frame tree and calibrations when ``REPEAT_S`` passed since they were last sent (for a timer)."""
        with self._lock:
            return self._repeat(now)

    def _repeat(self, now: float) -> list[Output]:
        if self._repeated is not None and now - self._repeated < REPEAT_S:
            return []
        self._repeated = now
        out: list[Output] = [(MAP_TOPIC, convert.grid(self.floor_map, now))] if self.floor_map is not None else []
        if self.calibrations or self.pose is not None:
            out.append((TF_TOPIC, convert.transforms(now, self.calibrations, self.pose)))
        out += self._calibrations(now, self.calibrations)
        return out

    @staticmethod
    def _calibrations(now: float, calibrations: Mapping[str, Calibration]) -> list[Output]:
        return [(calibration_topic(name), convert.camera_calibration(name, cal, now))
                for name, cal in sorted(calibrations.items())]

    def _admit(self, camera: str) -> None:
        if camera not in self.cameras:
            if len(self.cameras) >= self.max_cameras:
                raise LimitError("too_many_cameras", f"camera {camera!r}: already {self.max_cameras} cameras shown")
            self.cameras.add(camera)

    def _camera(self, key: str, kind: str, payload: bytes) -> list[Output]:
        if kind == "frame":
            frame = Frame.decode(payload)
            check_camera_key(self.keys, key, frame)
            self._admit(frame.camera)
            return [(image_topic(frame.camera), convert.image(frame))]
        if kind == "detections":
            det = Detections.decode(payload)
            check_camera_key(self.keys, key, det)
            self._admit(det.camera)
            return [(annotations_topic(det.camera), convert.annotations(det, self._feet(det.camera)))]
        if kind == "info":
            info = CameraInfo.decode(payload)
            check_camera_key(self.keys, key, info)
            if info.camera in self.fixed:
                return []
            self._admit(info.camera)
            cal = info.calibration()
            known = self.calibrations.get(info.camera)
            self.calibrations[info.camera] = cal
            if known is not None and known.to_dict() == cal.to_dict():
                return []
            return [(TF_TOPIC, convert.transforms(info.stamp, {info.camera: cal}, None)),
                    *self._calibrations(info.stamp, {info.camera: cal})]
        if kind == "proposals":
            self.keys.camera_of(key)
            return []
        raise SchemaError(f"key {key!r} is not a pdnav camera key")

    def _feet(self, camera: str) -> dict[int, tuple[float, float]]:
        """Where the newest tracks stand in ``camera``'s image (OpenCV px), when it is calibrated."""
        cal = self.calibrations.get(camera)
        if cal is None or self.tracks is None or not self.tracks.tracks:
            return {}
        pose = (self.pose.x, self.pose.y, self.pose.theta) if self.pose is not None else None
        xy = np.array([[t.x, t.y] for t in self.tracks.tracks])
        return foot_pixels(cal, [t.id for t in self.tracks.tracks], xy, pose)

    def _tracks(self, payload: bytes) -> list[Output]:
        tracks = Tracks.decode(payload)
        ids = {t.id for t in tracks.tracks}
        gone, self.shown, self.tracks = sorted(self.shown - ids), ids, tracks
        return [(PEOPLE_TOPIC, convert.people(tracks, gone))]

    def _pose(self, payload: bytes) -> list[Output]:
        pose = self.pose = RobotPose.decode(payload)
        tfs = FrameTransforms(transforms=[convert.robot_transform(pose)])
        return [(ROBOT_TOPIC, convert.robot(pose)), (TF_TOPIC, tfs)]
