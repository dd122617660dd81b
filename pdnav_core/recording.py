"""Recordings of pdnav traffic as MCAP files (https://mcap.dev): one channel per Zenoh key, every message with
its time stamps, and a JSON-schema description of every message type, so any MCAP tool can read a recording
(Foxglove decodes the ``json`` encoding), and ``pdnav replay`` publishes it again, byte for byte, with the
original timing.

Layout of a pdnav recording:

- one **schema** per message type of ``pdnav_core.schema`` that occurs, named ``pdnav.<type>`` (e.g.
  ``pdnav.tracks``), encoding ``jsonschema`` (``pdnav_core.schema.json_schema``, generated from the declaration);
- one **channel** per key expression, its topic the full key (e.g. ``pdnav/default/tracks``), metadata
  ``{"pdnav_root": "<prefix>/<site>"}``, message encoding ``msgpack`` (default: the payloads exactly as they were
  on the wire, the MCAP registry's msgpack encoding) or ``json`` (the same maps as UTF-8 JSON, binary fields as
  base64 strings: the encoding Foxglove decodes; about a third larger for frames);
- one **message** per sample: ``data`` = the payload (in the channel's encoding), ``log_time`` = when the recorder
  received it (ns since the Unix epoch; replay timing follows it), ``publish_time`` = the message's own
  ``stamp`` (capture or publication time) where it has one, else the receive time, ``sequence`` = the
  sample's number on its channel;
- a **metadata** record ``pdnav`` with ``root`` (the recorded ``<prefix>/<site>``) and ``schema_version``.

This module is pure file logic (no Zenoh): ``services.recorder`` and ``services.replayer`` move the samples.
"""

from __future__ import annotations

import io
import json
import stat
import struct
import threading
import time
from base64 import b64decode, b64encode
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Iterator

import msgpack

from pdnav_core.errors import DataNotFoundError, InputError
from pdnav_core.schema import (JSON_SCHEMA_PREFIX, MESSAGE_TYPES, SCHEMA_VERSION, Frame, Message, SchemaError,
                               decode_any, json_schema)

MESSAGE_ENCODINGS = ("msgpack", "json")
SCHEMA_ENCODING = "jsonschema"
PROFILE = ""
"""No MCAP profile: msgpack + jsonschema are described by the MCAP registry, not by a profile."""


class RecordingError(InputError):
    """An MCAP file that is truncated, corrupt or not a pdnav recording (the message names the file)."""


# ------------------------------------------------------------------------------------------ messages
def message_type(payload: bytes) -> tuple[str, float | None]:
    """The type of a wire payload (fully validated) and its ``stamp`` field (None without one); SchemaError
    for anything that is not a valid pdnav message."""
    msg = decode_any(payload)
    stamp = getattr(msg, "stamp", None)
    return msg.TYPE, None if stamp is None else float(stamp)


# ---------------------------------------------------------------------------------------- JSON encoding
def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_jsonable(v) for v in value]
    if isinstance(value, (bytes, bytearray)):
        return b64encode(value).decode("ascii")
    return value


def _unbase64(cls: type[Message], obj: dict[str, Any]) -> None:
    """Turn the base64 strings of ``cls``'s binary fields in ``obj`` back into bytes (in place)."""
    for f in cls.wire_fields():
        value = obj.get(f.name)
        if f.kind_name == "bytes" and isinstance(value, str):
            obj[f.name] = b64decode(value, validate=True)
        elif f.kind_name == "frame" and isinstance(value, dict):
            _unbase64(Frame, value)


def wire_to_json(payload: bytes) -> bytes:
    """A wire message as JSON (binary fields base64); SchemaError for anything that is not a pdnav message."""
    message_type(payload)
    return json.dumps(_jsonable(msgpack.unpackb(payload, raw=False)), separators=(",", ":")).encode()


def json_to_wire(data: bytes) -> bytes:
    """The msgpack wire payload of a JSON-encoded message (the inverse of ``wire_to_json``)."""
    try:
        obj = json.loads(data)
    except (ValueError, UnicodeDecodeError) as exc:
        raise SchemaError(f"not valid JSON: {exc}") from None
    cls = MESSAGE_TYPES.get(obj.get("type")) if isinstance(obj, dict) else None
    if cls is None:
        raise SchemaError("JSON message without a known pdnav 'type'")
    try:
        _unbase64(cls, obj)
    except ValueError as exc:
        raise SchemaError(f"{cls.TYPE}: a binary field is not valid base64: {exc}") from None
    return msgpack.packb(obj, use_bin_type=True)


# --------------------------------------------------------------------------------------------- writing
class RecordingWriter:
    """Writes samples to an MCAP file (thread-safe ``write``); ``close()`` writes the summary and footer.

    ``encoding`` is the channels' message encoding, ``msgpack`` or ``json`` (see the module doc)."""

    def __init__(self, path: str | Path, root: str, encoding: str = "msgpack") -> None:
        from mcap.writer import CompressionType, Writer

        if encoding not in MESSAGE_ENCODINGS:
            raise InputError(f"recording encoding must be one of {MESSAGE_ENCODINGS}, got {encoding!r}")
        self.encoding = encoding
        self.path = Path(path)
        try:
            self._file = open(self.path, "wb")
        except OSError as exc:
            raise DataNotFoundError(f"cannot write recording {self.path}: {exc}") from None
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library="pdnav")
        self._writer.add_metadata("pdnav", {"root": root, "schema_version": str(SCHEMA_VERSION)})
        self.root = root
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._seq: dict[str, int] = {}
        self._lock = threading.Lock()
        self.counts: dict[str, int] = {}
        self._closed = False

    def write(self, key: str, payload: bytes, receive_time: float | None = None) -> str:
        """Record one sample on ``key``; returns its message type. SchemaError for a payload that is not a
        pdnav message (it is not written: a recording holds only messages that replay can decode)."""
        kind, stamp = message_type(payload)
        data = wire_to_json(payload) if self.encoding == "json" else payload
        now = time.time() if receive_time is None else receive_time
        with self._lock:
            if self._closed:
                raise InputError(f"recording {self.path} is already closed")
            channel = self._channels.get(key)
            if channel is None:
                schema = self._schemas.get(kind)
                if schema is None:
                    schema = self._schemas[kind] = self._writer.register_schema(
                        f"{JSON_SCHEMA_PREFIX}{kind}", SCHEMA_ENCODING, json.dumps(json_schema(kind)).encode())
                channel = self._channels[key] = self._writer.register_channel(
                    key, self.encoding, schema, {"pdnav_root": self.root})
            seq = self._seq.get(key, 0)
            self._seq[key] = seq + 1
            self._writer.add_message(channel, int(now * 1e9), data, int((stamp if stamp else now) * 1e9), seq)
            self.counts[key] = self.counts.get(key, 0) + 1
        return kind

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._writer.finish()
            self._file.close()

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


# --------------------------------------------------------------------------------------------- reading
@dataclass(frozen=True)
class RecordedSample:
    """One recorded message: its key, wire payload and receive time (s since the Unix epoch)."""

    key: str
    payload: bytes
    time: float


@dataclass(frozen=True)
class RecordingInfo:
    """What a recording holds: the recorded root, message counts per key, and the time span."""

    root: str | None
    counts: dict[str, int]
    start: float | None
    end: float | None

    @property
    def messages(self) -> int:
        return sum(self.counts.values())


def _read_errors() -> tuple[type[BaseException], ...]:
    """What the mcap library and its decompressors raise on a damaged file (lz4 raises RuntimeError)."""
    from mcap.exceptions import McapError
    from zstandard import ZstdError

    return McapError, ZstdError, RuntimeError, ValueError, KeyError, EOFError, struct.error, msgpack.UnpackException


class RecordingReader:
    """Reads a pdnav MCAP recording; every problem with the file is a RecordingError naming it.

    ``check()`` reads the whole file once (so a truncated or corrupt recording fails before anything is
    replayed); ``samples()`` yields the messages in receive-time order."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            mode = self.path.stat().st_mode
        except FileNotFoundError:
            raise DataNotFoundError(f"recording not found: {self.path}") from None
        except OSError as exc:
            raise RecordingError(f"{self.path}: cannot read the recording ({exc.strerror or exc})") from None
        if not stat.S_ISREG(mode):
            raise RecordingError(f"{self.path}: not an MCAP recording (a directory or other non-regular file)")

    def _fail(self, exc: BaseException) -> RecordingError:
        detail = str(exc) or type(exc).__name__
        return RecordingError(f"{self.path}: truncated or corrupt MCAP recording ({detail})")

    @contextmanager
    def _open(self) -> Iterator[Any]:
        """The mcap reader of the file; any error while the block reads it is a RecordingError naming the file.

        A file too short to hold the magic and a footer is refused here: the mcap library would seek before
        its start to find the footer, an OSError rather than a format error."""
        from mcap.reader import FOOTER_SIZE, MAGIC_SIZE, make_reader

        try:
            with open(self.path, "rb") as f:
                size = f.seek(0, io.SEEK_END)
                if size < 2 * MAGIC_SIZE + FOOTER_SIZE:
                    raise RecordingError(f"{self.path}: truncated MCAP recording ({size} bytes, too short to hold "
                                         "the magic and a footer)")
                f.seek(0)
                yield make_reader(f, validate_crcs=True)
        except RecordingError:
            raise
        except OSError as exc:
            raise RecordingError(f"{self.path}: cannot read the recording ({exc.strerror or exc})") from None
        except _read_errors() as exc:
            raise self._fail(exc) from None

    def _summary(self, reader: Any) -> Any:
        summary = reader.get_summary()
        if summary is None:
            raise RecordingError(f"{self.path}: truncated MCAP recording (no summary section: the recorder did not "
                                 "finish the file)")
        return summary

    def _records(self, topics: list[str] | None) -> Iterator[tuple[Any, Any]]:
        with self._open() as reader:
            self._summary(reader)
            for _schema, channel, message in reader.iter_messages(topics=topics, log_time_order=True):
                if channel.message_encoding not in MESSAGE_ENCODINGS:
                    raise RecordingError(f"{self.path}: channel {channel.topic!r} has message encoding "
                                         f"{channel.message_encoding!r}, not a pdnav recording")
                yield channel, message

    def root(self) -> str | None:
        """The ``<prefix>/<site>`` the recording was made under (from its ``pdnav`` metadata)."""
        with self._open() as reader:
            for meta in reader.iter_metadata():
                if meta.name == "pdnav":
                    return meta.metadata.get("root")
        return None

    def topics(self) -> list[str]:
        """Every channel topic (key) in the recording."""
        with self._open() as reader:
            summary = self._summary(reader)
        return sorted({c.topic for c in summary.channels.values()})

    def check(self, topics: list[str] | None = None) -> RecordingInfo:
        """Read every message (CRCs and payload envelopes checked); RecordingError at the first problem."""
        counts: dict[str, int] = {}
        start = end = None
        for channel, message in self._records(topics):
            try:
                message_type(self._wire(channel, message.data))
            except SchemaError as exc:
                raise RecordingError(f"{self.path}: message {message.sequence} on {channel.topic!r} is not a "
                                     f"pdnav message: {exc}") from None
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            t = message.log_time / 1e9
            start = t if start is None else min(start, t)
            end = t if end is None else max(end, t)
        return RecordingInfo(self.root(), counts, start, end)

    def samples(self, topics: Iterable[str] | None = None) -> Iterator[RecordedSample]:
        """The recorded messages on ``topics`` (all when None), in receive-time order."""
        for channel, message in self._records(None if topics is None else list(topics)):
            yield RecordedSample(channel.topic, self._wire(channel, message.data), message.log_time / 1e9)

    def _wire(self, channel: Any, data: bytes) -> bytes:
        """A recorded message's msgpack wire payload, whatever its channel's encoding."""
        if channel.message_encoding == "msgpack":
            return bytes(data)
        try:
            return json_to_wire(data)
        except SchemaError as exc:
            raise RecordingError(f"{self.path}: a JSON message on {channel.topic!r} is not a pdnav message: "
                                 f"{exc}") from None


def remap_key(key: str, recorded_root: str | None, root: str) -> str:
    """``key`` moved from the recorded ``<prefix>/<site>`` to ``root`` (unchanged when it is not under it)."""
    if recorded_root and key.startswith(recorded_root + "/"):
        return root + key[len(recorded_root):]
    return key


class ReplayClock:
    """When to publish each recorded sample: the recorded gaps divided by ``rate`` (0 = as fast as possible)."""

    def __init__(self, rate: float = 1.0, now: float | None = None) -> None:
        if rate < 0 or rate != rate:
            raise InputError(f"replay rate must be >= 0 (0 = as fast as possible), got {rate}")
        self.rate = rate
        self._start_wall = time.time() if now is None else now
        self._start_rec: float | None = None

    def due(self, recorded_time: float) -> float:
        """The wall-clock time at which the sample recorded at ``recorded_time`` is due."""
        if self._start_rec is None:
            self._start_rec = recorded_time
        if self.rate == 0:
            return self._start_wall
        return self._start_wall + (recorded_time - self._start_rec) / self.rate
