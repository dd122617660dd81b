"""Where the bridge's messages go: channels of a Foxglove SDK context, which a live WebSocket server or an MCAP
writer (or both) read from. ``FoxgloveRecordingWriter`` is the ``foxglove`` recording profile: the same topics
as the live server, written through the SDK's MCAP writer.
"""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path
from typing import Any, Mapping

import foxglove
import foxglove.channels as fxc

from pdnav_core.errors import DataNotFoundError, InputError
from pdnav_core.foxglove.bridge import FoxgloveBridge, Output
from pdnav_core.geometry.calibration import Calibration
from pdnav_core.planning.grid import OccupancyGrid
from pdnav_core.recording import RecordingReader, message_type
from pdnav_core.schema import SCHEMA_VERSION, Keys, ServiceStats, fields_schema

FOXGLOVE_PROFILE = ""
"""The MCAP profile of a Foxglove recording: none (protobuf + JSON channels are described by MCAP's registry)."""


class FoxgloveSink:
    """A channel per topic on ``context``, made on first use with the channel type of the message's schema
    (``foxglove.channels.<Schema>Channel``; a dict goes to a JSON channel with the stats' JSON schema)."""

    def __init__(self, context: foxglove.Context) -> None:
        self.context = context
        self._channels: dict[str, Any] = {}
        self._lock = threading.Lock()
        self.counts: dict[str, int] = {}

    def declare(self, topics: Mapping[str, str]) -> None:
        """Make the channels of ``topics`` (topic -> schema class name, ``json`` for the stats) now, so that a
        client connecting later finds them advertised from the start."""
        for topic, kind in topics.items():
            self._channel(topic, kind, count=False)

    def _channel(self, topic: str, kind: str, count: bool = True) -> Any:
        with self._lock:
            channel = self._channels.get(topic)
            if channel is None:
                if kind == "json":
                    channel = foxglove.Channel(topic, schema=fields_schema(ServiceStats), context=self.context)
                else:
                    channel = getattr(fxc, f"{kind}Channel")(topic, context=self.context)
                self._channels[topic] = channel
            if count:
                self.counts[topic] = self.counts.get(topic, 0) + 1
        return channel

    def log(self, outputs: list[Output], log_time: float | None = None) -> None:
        """Log every (topic, message) at ``log_time`` (s since the epoch; None = now)."""
        ns = None if log_time is None else int(log_time * 1e9)
        for topic, msg in outputs:
            if isinstance(msg, dict):
                channel = self._channel(topic, "json")
                channel.log(json.dumps(msg, separators=(",", ":")).encode(), log_time=ns)
            else:
                self._channel(topic, type(msg).__name__).log(msg, log_time=ns)


class FoxgloveRecordingWriter:
    """Writes pdnav samples as a Foxglove recording: the bridge's topics in Foxglove's schemas (protobuf), through
    the SDK's MCAP writer (zstd chunks). Same ``write``/``close`` as ``pdnav_core.recording.RecordingWriter``."""

    def __init__(self, path: str | Path, root: str, calibrations: Mapping[str, Calibration] | None = None,
                 floor_map: OccupancyGrid | None = None) -> None:
        self.path = Path(path)
        prefix, _, site = root.partition("/")
        self.bridge = FoxgloveBridge(Keys(site=site, prefix=prefix), calibrations, floor_map)
        self.context = foxglove.Context()
        self.sink = FoxgloveSink(self.context)
        options = foxglove.mcap.MCAPWriteOptions(profile=FOXGLOVE_PROFILE)
        try:
            self._writer = foxglove.open_mcap(self.path, allow_overwrite=True, context=self.context,
                                              writer_options=options)
        except OSError as exc:
            raise DataNotFoundError(f"cannot write recording {self.path}: {exc}") from None
        self._writer.write_metadata("pdnav", {"root": root, "schema_version": str(SCHEMA_VERSION),
                                              "profile": "foxglove"})
        self._lock = threading.Lock()
        self._closed = False

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per Foxglove topic."""
        return self.sink.counts

    def write(self, key: str, payload: bytes, receive_time: float | None = None) -> str:
        """Convert and write one sample received at ``receive_time``; returns its message type (SchemaError for
        a payload that is not a pdnav message: nothing is written)."""
        kind, _stamp = message_type(payload)
        now = time.time() if receive_time is None else receive_time
        with self._lock:
            if self._closed:
                raise InputError(f"recording {self.path} is already closed")
            self.sink.log(self.bridge.on_sample(key, payload, now), now)
        return kind

    def close(self) -> None:
        with self._lock:
            if not self._closed:
                self._closed = True
                self._writer.close()

    def __enter__(self) -> FoxgloveRecordingWriter:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def convert_recording(source: str | Path, out: str | Path, calibrations: Mapping[str, Calibration] | None = None,
                      floor_map: OccupancyGrid | None = None) -> dict[str, int]:
    """Write the pdnav recording ``source`` (msgpack or JSON profile) as the Foxglove recording ``out``, every
    message at its recorded receive time; returns the messages written per topic. The source is read through
    once first, so a truncated or corrupt one fails (RecordingError) before ``out`` is written."""
    reader = RecordingReader(source)
    info = reader.check()
    with FoxgloveRecordingWriter(out, info.root or "pdnav/default", calibrations, floor_map) as writer:
        for sample in reader.samples():
            writer.write(sample.key, sample.payload, sample.time)
    return dict(writer.counts)
