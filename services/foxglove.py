"""Foxglove live view (``pdnav serve foxglove``): the pipeline in Foxglove, over its WebSocket protocol.

A read-only subscriber like the viewer: camera frames (latest-wins), camera info, detections, tracks, robot
pose, plan and every service's stats, converted by pdnav_core.foxglove.bridge into Foxglove's well-known
schemas and served by the Foxglove SDK's WebSocket server (``ws://127.0.0.1:8766`` by default; the Foxglove
app connects with *Open connection -> Foxglove WebSocket*). The SDK serialises a channel's messages only while
a client subscribes to it; a slow client loses its oldest data messages (the SDK's backlog), never the
pipeline's. The map and the frame tree are re-sent every second so a client that connects late has them.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from pdnav_core.errors import ConfigError
from pdnav_core.schema import MAX_CAMERAS
from services.common import ServiceRuntime, ZenohOptions, lower_priority
from services.config import group, option

DEFAULT_PORT = 8766
"""Beside the viewer's 8765 (which is also Foxglove's usual port), so that both run together."""


@dataclass
class FoxgloveConfig:
    """What ``pdnav serve foxglove`` runs with."""

    port: int = option(DEFAULT_PORT, "WebSocket port; 0 = any free port")
    host: str = option("127.0.0.1", "address to bind; 0.0.0.0 exposes the live data to the network")
    map: str | None = option(None, "ROS map_server YAML of the floor map, sent as the Grid /pdnav/map; unset: no map")
    calibration: str | None = option(None, "calibration file placing the cameras in the frame tree and the track ids "
                                           "in the images; unset: from cam/*/info")
    max_cameras: int = option(MAX_CAMERAS, "cameras shown at once; a message of one more is refused "
                                           "(too_many_cameras)")
    backlog: int = option(1024, "outgoing messages buffered per client; past it the oldest data message goes")
    nice: int = option(10, "lower the server's CPU priority by this much, so that on a busy machine the pipeline "
                           "always goes first; 0 = unchanged")
    zenoh: ZenohOptions = group(ZenohOptions, "zenoh and keys")

    def __post_init__(self) -> None:
        if not 0 <= self.port <= 65535:
            raise ConfigError(f"--port must be 0..65535, got {self.port}")
        if self.max_cameras < 1 or self.backlog < 1:
            raise ConfigError(f"--max-cameras and --backlog must be >= 1, got {self.max_cameras}, {self.backlog}")


def serve(config: FoxgloveConfig) -> int:
    import foxglove

    from pdnav_core.foxglove.bridge import REPEAT_S, FoxgloveBridge, scene_files
    from pdnav_core.foxglove.sink import FoxgloveSink

    lower_priority("foxglove", config.nice)
    calibrations, floor_map = scene_files(config.calibration, config.map)
    rt = ServiceRuntime("foxglove", config.zenoh)
    k = rt.keys
    bridge = FoxgloveBridge(k, calibrations, floor_map, config.max_cameras)
    context = foxglove.Context()
    sink = FoxgloveSink(context)
    try:
        server = foxglove.start_server(name=f"pdnav {k.root}", host=config.host, port=config.port, context=context,
                                       message_backlog_size=config.backlog)
    except (RuntimeError, OSError) as exc:
        rt.close()
        raise ConfigError(f"foxglove: cannot serve on {config.host}:{config.port}: {exc}") from None
    sink.declare(bridge.fixed_topics())

    def publish(outputs: list) -> None:
        sink.log(outputs)
        rt.stats.count("published", len(outputs))

    def on_sample(key: str, payload: bytes) -> None:
        publish(bridge.on_sample(key, payload, time.time()))
        rt.stats.count("processed")

    rt.consume(k.cam("*", "frame"), on_sample, latest=4)
    rt.consume(k.cam("*", "detections"), on_sample, latest=8)
    rt.consume(k.tracks, on_sample, latest=8)
    rt.consume(k.pose, on_sample, latest=4)
    for key in (k.cam("*", "info"), k.plan, k.stats()):
        rt.consume(key, on_sample)
    rt.every(REPEAT_S, lambda: publish(bridge.repeat(time.time())), "repeat")
    rt.count_cpu()
    rt.log.info("foxglove live view on ws://%s:%d (keys under %s)", config.host, server.port, k.root)
    print(f"pdnav foxglove: ws://{config.host}:{server.port}", flush=True)
    try:
        return rt.run()
    finally:
        server.stop()
