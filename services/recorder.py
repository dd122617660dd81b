"""Recorder: every pdnav message under the site's keys -> an MCAP file (layout: pdnav_core.recording).

Subscribes ``<prefix>/<site>/<key>`` for each ``--keys`` expression (default ``**``: everything, stats
included; liveliness tokens are not messages and are not recorded) with reliable FIFO handlers, so nothing
is dropped while the disk keeps up. A payload that is not a valid pdnav message is logged and counted
(stats ``errors["schema"]``) and not written. Stops after ``--duration`` seconds or on SIGTERM/SIGINT, and
always finishes the file (summary and footer), so the recording is complete and indexed.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

from pdnav_core.errors import ConfigError
from pdnav_core.recording import MESSAGE_ENCODINGS, RecordingWriter
from services.common import ServiceRuntime, ZenohOptions
from services.config import group, option

PROFILES = ("pdnav", "foxglove")
FIFO = 4096
"""Samples a key's handler may hold while the writer is busy (about 2 minutes of one camera's frames)."""


@dataclass
class RecorderConfig:
    """What ``pdnav record`` runs with."""

    out: str = option(help="MCAP file to write (overwritten)", positional=True, metavar="OUT.mcap")
    keys: tuple[str, ...] = option(("**",), "key expressions under <prefix>/<site>/ to record, e.g. "
                                            "'cam/*/detections' tracks; ** = everything", nargs="+",
                                   metavar="KEYEXPR")
    encoding: str = option("msgpack", "message encoding in the file: msgpack = the wire bytes unchanged; json = "
                                      "JSON with base64 binary fields, which Foxglove decodes (files about a third "
                                      "larger)", choices=MESSAGE_ENCODINGS)
    profile: str = option("pdnav", "pdnav = the wire messages (--encoding), what `pdnav replay` reads; foxglove = "
                                   "Foxglove's well-known schemas (images, annotations, people, robot, path, frames, "
                                   "map, stats), what the Foxglove app draws (pdnav_core/foxglove)", choices=PROFILES)
    map: str | None = option(None, "with --profile foxglove: ROS map YAML of the floor map, written as /pdnav/map")
    calibration: str | None = option(None, "with --profile foxglove: calibration file placing the cameras; unset: "
                                           "from cam/*/info")
    duration: float = option(0.0, "stop after this many seconds; 0 = until SIGINT/SIGTERM")
    zenoh: ZenohOptions = group(ZenohOptions, "zenoh and keys")

    def __post_init__(self) -> None:
        if self.profile != "foxglove" and (self.map or self.calibration):
            raise ConfigError("--map and --calibration are for --profile foxglove")
        if self.profile == "foxglove" and self.encoding != "msgpack":
            raise ConfigError("--encoding is for --profile pdnav (a foxglove recording is protobuf and JSON)")

    def writer(self, root: str) -> Any:
        """The writer of this profile (RecordingWriter or FoxgloveRecordingWriter), for keys under ``root``."""
        if self.profile == "pdnav":
            return RecordingWriter(self.out, root, self.encoding)
        from pdnav_core.foxglove.bridge import scene_files
        from pdnav_core.foxglove.sink import FoxgloveRecordingWriter

        return FoxgloveRecordingWriter(self.out, root, *scene_files(self.calibration, self.map))


def serve(config: RecorderConfig) -> int:
    rt = ServiceRuntime("recorder", config.zenoh)
    writer = config.writer(rt.keys.root)

    def on_sample(key: str, payload: bytes) -> None:
        writer.write(key, payload, time.time())
        rt.stats.count("processed")

    for expr in config.keys:
        rt.consume(f"{rt.keys.root}/{expr.strip('/')}", on_sample, fifo=FIFO)
    end = time.time() + config.duration if config.duration > 0 else None
    rt.log.info("recording %s to %s%s", ", ".join(config.keys), config.out,
                f" for {config.duration:g} s" if end else " until stopped")
    try:
        rt.run(until=(lambda: time.time() >= end) if end else None)
    finally:
        writer.close()
    total = sum(writer.counts.values())
    print(f"recorded {total} messages on {len(writer.counts)} keys to {config.out}")
    return 0
