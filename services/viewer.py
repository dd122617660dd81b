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
through small latest-wins rings, and their JPEG is never decoded or re-encoded. What the page shows is
pdnav_core.stream.display.ViewerState (each camera: the newest frame whose tracks, else detections, have
arrived, so boxes and ids match the picture). Bound to 127.0.0.1 unless ``--host`` says otherwise.

What a hostile publisher or page can make it hold is bounded: cameras (``--max-cameras``, the one heard of
longest ago evicted), frame bytes (``--frame-memory``), service rows (display.MAX_SERVICE_ROWS); the HTTP side
(services/viewer_http.py) checks ``Host``, times idle connections out, caps them and refuses bad queries.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from pdnav_core.stream.display import (DEFAULT_FRAME_MEMORY_MB, DEFAULT_MAX_CAMERAS, ViewerLimits, ViewerState,
                                       load_floor_map)
from services.common import ServiceRuntime, ZenohOptions, lower_priority
from services.config import group, option
from services.viewer_http import DEFAULT_IDLE_TIMEOUT_S, DEFAULT_MAX_CONNECTIONS, HttpHooks, HttpPolicy, start_http


@dataclass
class ViewerConfig:
    """What ``pdnav serve viewer`` runs with."""

    port: int = option(8765, "HTTP port; 0 = any free port")
    host: str = option("127.0.0.1", "address to bind; 0.0.0.0 exposes the page to the network")
    allow_host: tuple[str, ...] = option((), "also answer requests whose Host header names NAME (repeatable; '*' = "
                                             "any Host, which lets a DNS-rebinding web page read the viewer). Always "
                                             "answered: the --host name or address; bound to loopback also "
                                             "localhost, 127.0.0.1, ::1; bound to 0.0.0.0 or :: those, this "
                                             "machine's host names and any IP address. Others get 403",
                                         metavar="NAME")
    idle_timeout: float = option(DEFAULT_IDLE_TIMEOUT_S, "seconds an HTTP connection may send nothing (or stall "
                                                         "mid-request) before it is closed")
    max_connections: int = option(DEFAULT_MAX_CONNECTIONS, "HTTP connections served at once (a thread each); one "
                                                           "more is answered 503")
    max_cameras: int = option(DEFAULT_MAX_CAMERAS, "cameras held at once; a new camera name past it evicts the "
                                                   "camera heard of longest ago, counted as cameras_evicted")
    frame_memory: float = option(DEFAULT_FRAME_MEMORY_MB, "MiB of frame bytes held over all cameras; past it the "
                                                          "oldest frames of the camera holding most go "
                                                          "(frames_evicted), and a frame larger than --frame-memory "
                                                          "/ --max-cameras is refused (frame_memory)", metavar="MIB")
    map: str | None = option(None, "ROS map_server YAML of the floor map to draw under the tracks; unset: a 1 m "
                                   "grid around what is shown")
    calibration: str | None = option(None, "calibration file to place track ids in the camera images; unset: from "
                                           "cam/*/info")
    nice: int = option(10, "lower the viewer's CPU priority by this much, so that on a busy machine the pipeline "
                           "always goes first; 0 = unchanged")
    zenoh: ZenohOptions = group(ZenohOptions, "zenoh and keys")

    def __post_init__(self) -> None:
        self.limits()
        self.http_policy()

    def limits(self) -> ViewerLimits:
        """What the viewer may hold (ConfigError when invalid)."""
        return ViewerLimits(self.max_cameras, int(self.frame_memory * 2**20))

    def http_policy(self) -> HttpPolicy:
        """What the HTTP side accepts (ConfigError when invalid)."""
        return HttpPolicy.for_bind(self.host, self.allow_host, self.idle_timeout, self.max_connections)


# ---------------------------------------------------------------------------------------------- serve
def serve(config: ViewerConfig) -> int:
    import zenoh

    lower_priority("viewer", config.nice)

    floor_map, map_png = load_floor_map(config.map) if config.map else (None, None)
    calibrations = {}
    if config.calibration:
        from pdnav_core.geometry.calibration import load_calibrations

        calibrations = load_calibrations(config.calibration)
    rt = ServiceRuntime("viewer", config.zenoh)
    state = ViewerState(rt.keys, floor_map, calibrations, config.limits(), rt.stats.count)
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

    rt.count_cpu()
    rt.watch_alive(k.alive("*", "*"), on_token)
    server = start_http(state, config.host, config.port, map_png, config.http_policy(),
                        HttpHooks(rt.stats.count, rt.report))
    host, port = server.server_address[:2]
    rt.log.info("viewer on http://%s:%d/ (keys under %s)", host, port, k.root)
    print(f"pdnav viewer: http://{host}:{port}/", flush=True)
    try:
        return rt.run()
    finally:
        server.shutdown()
        server.server_close()
