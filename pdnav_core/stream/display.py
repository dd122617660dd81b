"""The live viewer's display state: the latest of every message, by camera, and the JSON the page draws.

Fed by the viewer service's handlers (``on_frame(key, payload)`` ...), read by its HTTP side (``snapshot``,
``frame_bytes``); thread-safe, no Zenoh. Each camera shows the newest held frame whose tracks (else detections)
have arrived, so boxes and ids match the picture. What a hostile publisher can make it hold is bounded:
cameras (the one heard of longest ago evicted), frame bytes over all cameras, service rows.
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict, deque
from dataclasses import dataclass, field
from typing import Any, Callable

import cv2
import numpy as np

from pdnav_core.errors import ConfigError
from pdnav_core.geometry.calibration import Calibration
from pdnav_core.geometry.floor import foot_pixels
from pdnav_core.io.jpeg import encode_jpeg
from pdnav_core.planning.grid import OccupancyGrid
from pdnav_core.schema import (CameraInfo, Detections, Frame, Goal, Keys, LimitError, Plan, RobotPose, SchemaError,
                               ServiceStats, Tracks, check_camera_key)
from pdnav_core.stream.annotate import map_image
from pdnav_core.stream.hold import HoldBuffer

HELD_FRAMES = 48
"""Frames kept per camera (about 2 s at 25 fps), so the frame that the newest tracks belong to is still there."""
DEFAULT_MAX_CAMERAS = 16
DEFAULT_FRAME_MEMORY_MB = 256
MAX_SERVICE_ROWS = 128
"""(service, instance) rows of stats and of liveliness kept; beyond it the one heard of longest ago goes (a
restarted service comes back under a new instance id, so old rows would otherwise pile up)."""
STALE_STATS_S = 3.0
"""A service whose last stats are older than this is shown as stale."""



@dataclass(frozen=True)
class ViewerLimits:
    """Bounds on what the viewer holds: cameras, and bytes of frames over all of them."""

    max_cameras: int = DEFAULT_MAX_CAMERAS
    frame_memory: int = DEFAULT_FRAME_MEMORY_MB * 2**20

    def __post_init__(self) -> None:
        if self.max_cameras < 1:
            raise ConfigError(f"viewer max cameras must be >= 1, got {self.max_cameras}")
        if self.frame_memory < self.max_cameras:
            raise ConfigError(f"viewer frame memory must be at least a byte per camera, got {self.frame_memory}")

    @property
    def camera_share(self) -> int:
        """The largest frame held: with every frame at most this, each camera can keep its newest one."""
        return self.frame_memory // self.max_cameras


@dataclass
class HeldFrame:
    """A frame's metadata and its image bytes as published (not decoded)."""

    seq: int
    stamp: float
    width: int
    height: int
    encoding: str
    data: bytes


@dataclass
class CameraView:
    """What the viewer holds of one camera: recent frames, detections and tracks by sequence number."""

    frames: HoldBuffer[int, HeldFrame] = field(default_factory=lambda: HoldBuffer(HELD_FRAMES))
    detections: HoldBuffer[int, Detections] = field(default_factory=lambda: HoldBuffer(HELD_FRAMES))
    tracks: HoldBuffer[int, Tracks] = field(default_factory=lambda: HoldBuffer(HELD_FRAMES))
    arrivals: deque = field(default_factory=lambda: deque(maxlen=50))
    calibration: Calibration | None = None
    frame_bytes: int = 0

    def add_frame(self, held: HeldFrame) -> int:
        """Hold ``held`` (the oldest beyond HELD_FRAMES goes); returns the change in frame bytes."""
        before = self.frame_bytes
        old = self.frames.pop(held.seq)
        self.frame_bytes += len(held.data) - (len(old.data) if old is not None else 0)
        self.frame_bytes -= sum(len(gone.data) for gone in self.frames.put(held.seq, held))
        return self.frame_bytes - before

    def drop_oldest_frame(self) -> int:
        """Forget the oldest held frame; returns its bytes."""
        size = len(self.frames.pop_oldest().data)
        self.frame_bytes -= size
        return size

    def clear_frames(self) -> int:
        """Forget every held frame; returns their bytes."""
        size, self.frame_bytes = self.frame_bytes, 0
        self.frames.clear()
        return size

    def display_seq(self) -> int | None:
        """The newest held frame with tracks, else with detections, else the newest frame."""
        for store in (self.tracks, self.detections):
            for seq in reversed(store):
                if seq in self.frames:
                    return seq
        return self.frames.newest_key()

    def fps(self) -> float:
        if len(self.arrivals) < 2:
            return 0.0
        span = self.arrivals[-1] - self.arrivals[0]
        return (len(self.arrivals) - 1) / span if span > 0 else 0.0


class ViewerState:
    """The latest of everything the page shows, fed by the Zenoh handlers (thread-safe, no Zenoh in it).

    Memory is bounded by ``limits``: past ``max_cameras`` a new camera evicts the one heard of longest ago;
    past ``frame_memory`` bytes of frames the oldest frames of the camera holding most go; a frame larger
    than a camera's share is refused (LimitError ``frame_memory``). Evictions are counted through ``count``
    (``cameras_evicted``, ``frames_evicted``, ``services_evicted``)."""

    def __init__(self, keys: Keys, floor_map: dict[str, Any] | None = None,
                 calibrations: dict[str, Any] | None = None, limits: ViewerLimits | None = None,
                 count: Callable[[str], Any] | None = None) -> None:
        self.keys = keys
        self.floor_map = floor_map
        self.limits = limits or ViewerLimits()
        self._count = count or (lambda _name: None)
        self.lock = threading.Lock()
        self.cameras: OrderedDict[str, CameraView] = OrderedDict()  # least recently heard of first
        self.frame_bytes_held = 0
        self.fixed_calibrations = dict(calibrations or {})
        self.tracks: Tracks | None = None
        self.plan: Plan | None = None
        self.pose: RobotPose | None = None
        self.goal: Goal | None = None
        self.stats: HoldBuffer[tuple[str, str], tuple[float, ServiceStats]] = HoldBuffer(MAX_SERVICE_ROWS)
        self.alive: HoldBuffer[tuple[str, str], None] = HoldBuffer(MAX_SERVICE_ROWS)

    def _camera(self, name: str) -> CameraView:
        """The view of camera ``name``, now the most recently heard of (created, evicting past the cap)."""
        cam = self.cameras.get(name)
        if cam is not None:
            self.cameras.move_to_end(name)
            return cam
        if len(self.cameras) >= self.limits.max_cameras:
            _, gone = self.cameras.popitem(last=False)
            self.frame_bytes_held -= gone.frame_bytes
            self._count("cameras_evicted")
        cam = self.cameras[name] = CameraView(calibration=self.fixed_calibrations.get(name))
        return cam

    def _trim_frames(self) -> None:
        """Drop the oldest frames of the camera holding most until the frames fit ``frame_memory``.

        No camera loses its newest frame: over the budget, with every frame at most a camera's share, the
        camera holding most holds more than one share, so more than one frame."""
        while self.frame_bytes_held > self.limits.frame_memory:
            fullest = max(self.cameras.values(), key=lambda c: c.frame_bytes)
            self.frame_bytes_held -= fullest.drop_oldest_frame()
            self._count("frames_evicted")

    def _service_row(self, store: HoldBuffer, key: tuple[str, str], value: Any) -> None:
        """Hold ``key`` as the newest row of ``store``; the row heard of longest ago past MAX_SERVICE_ROWS goes."""
        if store.put(key, value):
            self._count("services_evicted")

    # -- handlers
    def on_frame(self, key: str, payload: bytes) -> None:
        frame = Frame.decode(payload)
        check_camera_key(self.keys, key, frame)
        share = self.limits.camera_share
        if len(frame.data) > share:
            raise LimitError("frame_memory", f"frame {frame.camera}#{frame.seq}: {len(frame.data)} bytes exceed "
                                             f"the viewer's {share} bytes per camera (--frame-memory / --max-cameras)")
        held = HeldFrame(frame.seq, frame.stamp, frame.width, frame.height, frame.encoding, frame.data)
        with self.lock:
            cam = self._camera(frame.camera)
            newest = cam.frames.newest_key()
            if newest is not None and frame.seq < newest:
                self.frame_bytes_held -= cam.clear_frames()  # a restarted source: its numbers start again
            self.frame_bytes_held += cam.add_frame(held)
            self._trim_frames()
            cam.arrivals.append(time.time())

    def on_info(self, key: str, payload: bytes) -> None:
        info = CameraInfo.decode(payload)
        check_camera_key(self.keys, key, info)
        if info.camera in self.fixed_calibrations:
            return
        cal = info.calibration()
        with self.lock:
            self._camera(info.camera).calibration = cal

    def on_detections(self, key: str, payload: bytes) -> None:
        det = Detections.decode(payload)
        check_camera_key(self.keys, key, det)
        with self.lock:
            self._camera(det.camera).detections.put(det.seq, det)

    def on_tracks(self, _key: str, payload: bytes) -> None:
        msg = Tracks.decode(payload)
        with self.lock:
            self.tracks = msg
            self._camera(msg.camera).tracks.put(msg.seq, msg)

    def _keep(self, attr: str, msg: Any) -> None:
        with self.lock:
            setattr(self, attr, msg)

    def on_plan(self, _key: str, payload: bytes) -> None:
        self._keep("plan", Plan.decode(payload))

    def on_pose(self, _key: str, payload: bytes) -> None:
        self._keep("pose", RobotPose.decode(payload))

    def on_goal(self, _key: str, payload: bytes) -> None:
        self._keep("goal", Goal.decode(payload))

    def on_stats(self, _key: str, payload: bytes) -> None:
        msg = ServiceStats.decode(payload)
        with self.lock:
            self._service_row(self.stats, (msg.service, msg.instance), (time.time(), msg))

    def on_alive(self, key: str, present: bool) -> None:
        """A liveliness token appeared (``present``) or went away on ``alive/<service>/<instance>``."""
        head = self.keys.alive("", "")[:-1]
        parts = key[len(head):].split("/") if key.startswith(head) else []
        if len(parts) != 2:
            raise SchemaError(f"liveliness key {key!r} is not {head}<service>/<instance>")
        with self.lock:
            if present:
                self._service_row(self.alive, (parts[0], parts[1]), None)
            else:
                self.alive.pop((parts[0], parts[1]))

    # -- views
    def frame_bytes(self, camera: str, seq: int | None) -> bytes | None:
        """JPEG bytes of a held frame (the newest when ``seq`` is None); None when not held."""
        with self.lock:
            cam = self.cameras.get(camera)
            if cam is None:
                return None
            held = cam.frames.get(seq) if seq is not None else cam.frames.newest()
        if held is None:
            return None
        if held.encoding == "jpeg":
            return held.data
        bgr = np.frombuffer(held.data, np.uint8).reshape(held.height, held.width, 3)
        return encode_jpeg(bgr[:, :, ::-1], quality=80)

    def _labels(self, cam: CameraView, tracks: Tracks | None) -> list[dict[str, Any]]:
        """Track ids at the people's feet in the image (where the calibration, and for a robot camera the
        robot's pose, allow)."""
        if tracks is None or not tracks.tracks or cam.calibration is None:
            return []
        pose = (self.pose.x, self.pose.y, self.pose.theta) if self.pose is not None else None
        xy = np.array([[t.x, t.y] for t in tracks.tracks])
        feet = foot_pixels(cam.calibration, [t.id for t in tracks.tracks], xy, pose)
        return [{"id": i, "u": u, "v": v} for i, (u, v) in feet.items()]

    def _camera_json(self, name: str, cam: CameraView, now: float) -> dict[str, Any]:
        seq = cam.display_seq()
        held = cam.frames.get(seq) if seq is not None else None
        det = cam.detections.get(seq) if seq is not None else None
        tracks = cam.tracks.get(seq) if seq is not None else None
        out: dict[str, Any] = {"camera": name, "seq": seq, "fps": round(cam.fps(), 2),
                               "boxes": det.boxes.tolist() if det is not None else [],
                               "has_detections": det is not None, "labels": self._labels(cam, tracks)}
        if held is not None:
            out.update(stamp=held.stamp, age_ms=round((now - held.stamp) * 1e3, 1), width=held.width,
                       height=held.height, frame=f"api/frame/{name}?seq={held.seq}")
        return out

    def _service_rows(self, now: float) -> list[dict[str, Any]]:
        rows = []
        for service, instance in sorted(set(self.stats) | set(self.alive)):
            got, msg = self.stats.get((service, instance)) or (None, None)
            row: dict[str, Any] = {"service": service, "instance": instance, "alive": (service, instance) in self.alive}
            if msg is not None:
                row.update(stats_age_s=round(now - got, 2), stale=now - got > STALE_STATS_S, uptime=msg.uptime,
                           counters=msg.counters, rates=msg.rates, latency=msg.latency, errors=msg.errors,
                           stamp=msg.stamp)
            rows.append(row)
        return rows

    def snapshot(self) -> dict[str, Any]:
        """Everything the page draws, as plain JSON-ready data (see the module doc)."""
        now = time.time()
        with self.lock:
            cameras = [self._camera_json(n, c, now) for n, c in sorted(self.cameras.items())]
            tracks, plan, pose, goal = self.tracks, self.plan, self.pose, self.goal
            services = self._service_rows(now)
        floor: dict[str, Any] = {
            "map": self.floor_map,
            "tracks": [t.to_wire() for t in tracks.tracks] if tracks else [],
            "tracks_age_ms": round((now - tracks.stamp) * 1e3, 1) if tracks else None,
            "pose": {"x": pose.x, "y": pose.y, "theta": pose.theta} if pose else None,
            "goal": {"x": goal.x, "y": goal.y} if goal else None,
            "plan": None,
        }
        if plan is not None:
            floor["plan"] = {"status": plan.status, "waypoints": plan.waypoints.tolist(), "cost": plan.cost,
                             "reason": plan.reason, "goal": plan.goal.tolist(), "age_s": round(now - plan.stamp, 2)}
        waiting = [name for name, missing in (("frames", not any(c.get("frame") for c in cameras)),
                                              ("tracks", tracks is None), ("plan", plan is None)) if missing]
        return {"now": now, "root": self.keys.root, "cameras": cameras, "floor": floor, "services": services,
                "waiting": waiting}


def load_floor_map(path: str) -> tuple[dict[str, Any], bytes]:
    """(map metadata for the page, PNG of the map with row 0 = the top, i.e. the largest y)."""
    grid = OccupancyGrid.from_yaml(path)
    ok, png = cv2.imencode(".png", map_image(grid.occupancy))
    if not ok:
        raise ConfigError(f"{path}: cannot render the map")
    ny, nx = grid.occupancy.shape
    meta = {"url": "api/map.png", "resolution": grid.resolution, "origin": [float(grid.origin[0]),
            float(grid.origin[1])], "width": nx, "height": ny}
    return meta, png.tobytes()
