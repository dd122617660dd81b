"""Viewer: a local web page that shows the pipeline live (``pdnav serve viewer``).

It only reads from Zenoh: camera frames (``cam/*/frame``, latest-wins), camera info, detections, tracks,
robot pose, goal and plan, every service's stats and the liveliness tokens ``alive/**``. The page
(pdnav_core/data/viewer/: plain HTML, JavaScript and canvas) polls these endpoints:

- ``GET /api/state``: everything to draw, as JSON (cameras with boxes and track ids, the floor with tracks,
  covariances, robot, goal and plan, the services' stats and liveliness, and what is still awaited);
- ``GET /api/frame/<camera>?seq=N``: that frame's JPEG bytes exactly as ingest published them (a ``bgr8``
  frame is JPEG-encoded once, on request);
- ``GET /api/map.png``: the floor map given by ``--map`` (rendered once at start).

Polling rather than a push channel keeps the server a plain stdlib ``ThreadingHTTPServer`` (no extra
library, every endpoint testable with curl). The page asks for the next state only after it drew the last
one, so a slow browser sees fewer frames and never holds the pipeline back; on the Zenoh side frames go
through small latest-wins rings, and their JPEG is never decoded or re-encoded. Each camera shows the newest
frame whose tracks (else detections) have arrived, so boxes and ids match the picture. Bound to 127.0.0.1
unless ``--host`` says otherwise.

What a hostile publisher or page can make it hold is bounded: cameras (``--max-cameras``, the one heard of
longest ago evicted), frame bytes (``--frame-memory``), service rows (MAX_SERVICE_ROWS); the HTTP side
(services/viewer_http.py) checks ``Host``, times idle connections out, caps them and refuses bad queries.
"""

from __future__ import annotations

import argparse
import threading
import time
from collections import OrderedDict, deque
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from pdnav_core.errors import ConfigError
from pdnav_core.schema import (CameraInfo, Detections, Frame, Goal, Keys, LimitError, Plan, RobotPose, SchemaError,
                               ServiceStats, Tracks, check_camera_key)
from services.viewer_http import DEFAULT_IDLE_TIMEOUT_S, DEFAULT_MAX_CONNECTIONS, HttpHooks, HttpPolicy, start_http

HELD_FRAMES = 48
"""Frames kept per camera (about 2 s at 25 fps), so the frame that the newest tracks belong to is still there."""
DEFAULT_MAX_CAMERAS = 16
DEFAULT_FRAME_MEMORY_MB = 256
MAX_SERVICE_ROWS = 128
"""(service, instance) rows of stats and of liveliness kept; beyond it the one heard of longest ago goes (a
restarted service comes back under a new instance id, so old rows would otherwise pile up)."""
STALE_STATS_S = 3.0
"""A service whose last stats are older than this is shown as stale."""


def add_args(p: argparse.ArgumentParser) -> None:
    from services.common import add_common_args

    p.add_argument("--port", type=int, default=8765, help="HTTP port (default: 8765; 0 = any free port)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to bind; 0.0.0.0 exposes the page to the network (default: 127.0.0.1)")
    p.add_argument("--allow-host", action="append", default=[], metavar="NAME",
                   help="also answer requests whose Host header names NAME (repeatable; '*' = any Host, which "
                        "lets a DNS-rebinding web page read the viewer). Always answered: the --host name or "
                        "address; bound to loopback also localhost, 127.0.0.1, ::1; bound to 0.0.0.0 or :: "
                        "those, this machine's host names and any IP address. Others get 403 (default: none)")
    p.add_argument("--idle-timeout", type=float, default=DEFAULT_IDLE_TIMEOUT_S,
                   help="seconds an HTTP connection may send nothing (or stall mid-request) before it is "
                        f"closed (default: {DEFAULT_IDLE_TIMEOUT_S:g})")
    p.add_argument("--max-connections", type=int, default=DEFAULT_MAX_CONNECTIONS,
                   help="HTTP connections served at once (a thread each); one more is answered 503 "
                        f"(default: {DEFAULT_MAX_CONNECTIONS})")
    p.add_argument("--max-cameras", type=int, default=DEFAULT_MAX_CAMERAS,
                   help="cameras held at once; a new camera name past it evicts the camera heard of longest "
                        f"ago, counted as cameras_evicted (default: {DEFAULT_MAX_CAMERAS})")
    p.add_argument("--frame-memory", type=float, default=DEFAULT_FRAME_MEMORY_MB, metavar="MIB",
                   help="MiB of frame bytes held over all cameras; past it the oldest frames of the camera "
                        "holding most go (frames_evicted), and a frame larger than --frame-memory / "
                        f"--max-cameras is refused (frame_memory) (default: {DEFAULT_FRAME_MEMORY_MB})")
    p.add_argument("--map", help="ROS map_server YAML of the floor map to draw under the tracks (default: none, "
                                 "a 1 m grid around what is shown)")
    p.add_argument("--calibration", help="calibration file to place track ids in the camera images "
                                         "(default: from cam/*/info)")
    p.add_argument("--nice", type=int, default=10,
                   help="lower the viewer's CPU priority by this much, so that on a busy machine the pipeline "
                        "always goes first (default: 10; 0 = unchanged)")
    add_common_args(p)


# ----------------------------------------------------------------------------------------------- state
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

    frames: OrderedDict[int, HeldFrame] = field(default_factory=OrderedDict)
    detections: OrderedDict[int, Detections] = field(default_factory=OrderedDict)
    tracks: OrderedDict[int, Tracks] = field(default_factory=OrderedDict)
    arrivals: deque = field(default_factory=lambda: deque(maxlen=50))
    calibration: Any = None
    frame_bytes: int = 0

    @staticmethod
    def _hold(store: OrderedDict, seq: int, item: Any) -> None:
        store[seq] = item
        store.move_to_end(seq)
        while len(store) > HELD_FRAMES:
            store.popitem(last=False)

    def add_frame(self, held: HeldFrame) -> int:
        """Hold ``held`` (the oldest beyond HELD_FRAMES goes); returns the change in frame bytes."""
        before = self.frame_bytes
        old = self.frames.pop(held.seq, None)
        if old is not None:
            self.frame_bytes -= len(old.data)
        self.frames[held.seq] = held
        self.frame_bytes += len(held.data)
        while len(self.frames) > HELD_FRAMES:
            self.drop_oldest_frame()
        return self.frame_bytes - before

    def drop_oldest_frame(self) -> int:
        """Forget the oldest held frame; returns its bytes."""
        size = len(self.frames.popitem(last=False)[1].data)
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
        return next(reversed(self.frames), None)

    def fps(self) -> float:
        if len(self.arrivals) < 2:
            return 0.0
        span = self.arrivals[-1] - self.arrivals[0]
        return (len(self.arrivals) - 1) / span if span > 0 else 0.0


def _track_json(t: Any) -> dict[str, Any]:
    return {"id": t.id, "x": t.x, "y": t.y, "vx": t.vx, "vy": t.vy, "cov": np.asarray(t.cov).tolist()}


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
        self.stats: OrderedDict[tuple[str, str], tuple[float, ServiceStats]] = OrderedDict()
        self.alive: OrderedDict[tuple[str, str], None] = OrderedDict()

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

    def _service_row(self, store: OrderedDict, key: tuple[str, str], value: Any) -> None:
        """Put ``key`` last in ``store``, dropping the row heard of longest ago past MAX_SERVICE_ROWS."""
        store[key] = value
        store.move_to_end(key)
        if len(store) > MAX_SERVICE_ROWS:
            store.popitem(last=False)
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
            if cam.frames and frame.seq < next(reversed(cam.frames)):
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
            CameraView._hold(self._camera(det.camera).detections, det.seq, det)

    def on_tracks(self, _key: str, payload: bytes) -> None:
        msg = Tracks.decode(payload)
        with self.lock:
            self.tracks = msg
            CameraView._hold(self._camera(msg.camera).tracks, msg.seq, msg)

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
                self.alive.pop((parts[0], parts[1]), None)

    # -- views
    def frame_bytes(self, camera: str, seq: int | None) -> bytes | None:
        """JPEG bytes of a held frame (the newest when ``seq`` is None); None when not held."""
        with self.lock:
            cam = self.cameras.get(camera)
            if cam is None or not cam.frames:
                return None
            held = cam.frames.get(seq) if seq is not None else next(reversed(cam.frames.values()))
        if held is None:
            return None
        if held.encoding == "jpeg":
            return held.data
        import cv2

        bgr = np.frombuffer(held.data, np.uint8).reshape(held.height, held.width, 3)
        return cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, 80])[1].tobytes()

    def _labels(self, cam: CameraView, tracks: Tracks | None) -> list[dict[str, Any]]:
        """Track ids at the people's feet in the image (where the calibration allows)."""
        if tracks is None or not tracks.tracks or cam.calibration is None:
            return []
        from pdnav_core.geometry.floor import floor_to_image
        from pdnav_core.geometry.transforms import planar_pose

        cal = cam.calibration
        if cal.mount == "static":
            world_from_cam = cal.pose
        elif self.pose is not None:
            world_from_cam = cal.world_from_camera(planar_pose((self.pose.x, self.pose.y, self.pose.theta)))
        else:
            return []
        xy = np.array([[t.x, t.y] for t in tracks.tracks])
        pix, ok = floor_to_image(cal.camera, world_from_cam, xy)
        return [{"id": t.id, "u": float(p[0]), "v": float(p[1])} for t, p, o in zip(tracks.tracks, pix, ok) if o]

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
            got, msg = self.stats.get((service, instance), (None, None))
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
            "tracks": [_track_json(t) for t in tracks.tracks] if tracks else [],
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


# ------------------------------------------------------------------------------------------------ map
def load_floor_map(path: str) -> tuple[dict[str, Any], bytes]:
    """(map metadata for the page, PNG of the map with row 0 = the top, i.e. the largest y)."""
    import cv2

    from pdnav_core.planning.grid import OccupancyGrid

    grid = OccupancyGrid.from_yaml(path)
    img = np.where(grid.occupancy == 0, 235, np.where(grid.occupancy < 0, 150, 60)).astype(np.uint8)
    ok, png = cv2.imencode(".png", np.flipud(img))
    if not ok:
        raise ConfigError(f"{path}: cannot render the map")
    ny, nx = grid.occupancy.shape
    meta = {"url": "api/map.png", "resolution": grid.resolution, "origin": [float(grid.origin[0]),
            float(grid.origin[1])], "width": nx, "height": ny}
    return meta, png.tobytes()


# ---------------------------------------------------------------------------------------------- serve
def serve(args: argparse.Namespace) -> int:
    import os

    import zenoh

    from services.common import ServiceRuntime

    if args.nice:
        try:
            os.nice(args.nice)
        except OSError as exc:  # a negative increment needs privileges
            raise ConfigError(f"viewer --nice {args.nice}: {exc}") from None

    floor_map, map_png = load_floor_map(args.map) if args.map else (None, None)
    calibrations = {}
    if args.calibration:
        from pdnav_core.geometry.calibration import load_calibrations

        calibrations = load_calibrations(args.calibration)
    limits = ViewerLimits(args.max_cameras, int(args.frame_memory * 2**20))
    policy = HttpPolicy.for_bind(args.host, args.allow_host, args.idle_timeout, args.max_connections)
    rt = ServiceRuntime("viewer", args)
    state = ViewerState(rt.keys, floor_map, calibrations, limits, rt.stats.count)
    k = rt.keys

    def counted(handler: Any) -> Any:
        def run(key: str, payload: bytes) -> None:
            handler(key, payload)
            rt.stats.count("processed")

        return run

    rt.consume(k.cam("*", "frame"), counted(state.on_frame), latest=8)
    rt.consume(k.cam("*", "detections"), counted(state.on_detections), latest=8)
    rt.consume(k.tracks, counted(state.on_tracks), latest=8)
    rt.consume(k.cam("*", "info"), counted(state.on_info))
    rt.consume(k.plan, counted(state.on_plan))
    rt.consume(k.pose, counted(state.on_pose), latest=4)
    rt.consume(k.goal, counted(state.on_goal))
    rt.consume(k.stats(), counted(state.on_stats))

    def on_token(sample: Any) -> None:  # a Zenoh thread: bookkeeping only
        rt.guarded(state.on_alive, str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

    cpu = {"start": time.process_time(), "counted": 0}

    def count_cpu() -> None:
        """The viewer's own CPU time (all threads) since it started serving, as the ``cpu_ms`` counter."""
        total = int((time.process_time() - cpu["start"]) * 1e3)
        rt.stats.count("cpu_ms", total - cpu["counted"])
        cpu["counted"] = total

    rt.every(0.5, count_cpu, "cpu")
    watch = rt.session.liveliness().declare_subscriber(k.alive("*", "*"), on_token, history=True)
    rt._subscribers.append(watch)  # undeclared with the others, before the session closes
    server = start_http(state, args.host, args.port, map_png, policy, HttpHooks(rt.stats.count, rt.report))
    host, port = server.server_address[:2]
    rt.log.info("viewer on http://%s:%d/ (keys under %s)", host, port, k.root)
    print(f"pdnav viewer: http://{host}:{port}/", flush=True)
    try:
        return rt.run()
    finally:
        server.shutdown()
        server.server_close()
