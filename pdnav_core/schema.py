"""The pdnav wire schema: every message that crosses Zenoh, its key expression, and its validation.

Each message is one msgpack map with two envelope fields, ``v`` (the schema version, ``SCHEMA_VERSION``)
and ``type`` (the message type name), plus the message's own fields. Decoding checks the size, the
msgpack framing, the version, the type and every field's type and shape, and raises ``SchemaError``
naming the problem, so a service can log it, count it and keep going. A valid message is read in one pass by
msgspec, against types generated from the declaration; anything msgspec refuses is judged by the declared
checks, which name the problem (see *fast decoding*).

This module is the one declaration of the wire: every field kind (``KINDS``: its check, its wire form, its JSON
schema, its type in the docs), every message and field (with unit and meaning), the key layout (``KEY_LAYOUT``)
and the limits. ``json_schema`` (the MCAP recordings' schemas) and ``docs/WIRE_SCHEMA.md`` (written by
``python -m pdnav_core.schema_doc``; a test fails when the committed file differs) are generated from it.

Conventions: times are seconds since the Unix epoch (float, wall clock of the publishing host);
image boxes are ``[x, y, w, h, score]`` in pixels, top-left corner, 1-based like the ACF toolbox and
MOTChallenge (the image's top-left pixel is (1, 1)); world positions are metres
in the site's ``map`` frame (x, y on the floor, z up), angles radians counter-clockwise from +x.
"""

from __future__ import annotations

import math
import re
import sys
from dataclasses import MISSING, dataclass, field, fields
from functools import lru_cache
from typing import Annotated, Any, Callable, ClassVar, Literal, Optional, Union

import msgpack
import msgspec
import numpy as np

from pdnav_core.errors import ConfigError, InputError
from pdnav_core.geometry.calibration import Calibration, make_calibration
from pdnav_core.io.jpeg import decode_jpeg, encode_jpeg, jpeg_header

SCHEMA_VERSION = 1
MAX_PAYLOAD_BYTES = 32 * 1024 * 1024
"""Largest accepted message (32 MiB: a 4K bgr8 frame fits; anything larger is rejected before unpacking)."""
DEFAULT_MAX_PIXELS = 4096 * 2160
"""Largest frame (width x height) decoded by default: DCI 4K, so UHD 3840x2160 cameras fit."""
DEFAULT_MAX_BOXES = 500
"""Most boxes accepted in one proposals or detections message by default (far above a crowded real frame)."""
MAX_LIST_ITEMS = 10_000
"""Most entries of a list field (``skipped`` numbers, plan waypoints), refused past it before conversion."""
MAX_TRACKS = 1_000
"""Most tracks in one Tracks message (the planner costs grow with each person)."""
MAX_CAMERAS = 64
"""Most cameras whose state one service keeps (per-camera accounting, publishers, calibrations)."""
MAX_MAP_ENTRIES = 1_000
"""Most entries of a map field (timings, counters, error kinds, latency stages)."""
ENCODINGS = ("jpeg", "bgr8")
_NAME_RE = re.compile(r"^[A-Za-z0-9_.\-]+$")


class SchemaError(InputError):
    """A message that does not follow the wire schema (size, framing, version, type, field or key).

    ``reason`` is the error kind a service counts it under (stats ``errors``)."""

    reason: str = "schema"


class LimitError(SchemaError):
    """A message over a configured bound, or whose image disagrees with its declared size; counted by ``reason``:
    ``frame_too_large``, ``frame_size_mismatch``, ``too_many_boxes``, ``too_many_items``, ``too_many_cameras`` or ``box_outside``."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True)
class Limits:
    """The bounds a receiver enforces before any work: pixels of a frame, boxes of one message."""

    max_pixels: int = DEFAULT_MAX_PIXELS
    max_boxes: int = DEFAULT_MAX_BOXES

    def __post_init__(self) -> None:
        for name in ("max_pixels", "max_boxes"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"limit {name} must be a positive integer, got {value!r}")

    def best_boxes(self, boxes: np.ndarray) -> tuple[np.ndarray, int]:
        """At most ``max_boxes`` of ``boxes``, the highest-scoring ones in their order, and how many were cut: what
        a producer sends so that its message is never refused downstream."""
        cut = len(boxes) - self.max_boxes
        if cut <= 0:
            return boxes, 0
        keep = np.sort(np.argsort(-boxes[:, 4], kind="stable")[: self.max_boxes])
        return boxes[keep], cut


def _meta(kind: str, unit: str, doc: str) -> dict[str, str]:
    return {"kind": kind, "unit": unit, "doc": doc}


def _f(kind: str, unit: str, doc: str, default: Any = MISSING) -> Any:
    """A dataclass field carrying its wire kind (a key of ``KINDS``), unit and doc: the declaration that
    validation, the wire form, the JSON schemas and docs/WIRE_SCHEMA.md are generated from."""
    if default is MISSING:
        return field(metadata=_meta(kind, unit, doc))
    if isinstance(default, (list, dict, np.ndarray)):
        return field(default_factory=lambda d=default: type(d)(d) if not isinstance(d, np.ndarray) else d.copy(),
                     metadata=_meta(kind, unit, doc))
    return field(default=default, metadata=_meta(kind, unit, doc))


# ----------------------------------------------------------------------------------------- validators
def _check_name(value: Any, where: str) -> str:
    if not isinstance(value, str) or not _NAME_RE.match(value):
        raise SchemaError(f"{where}: expected a name of letters, digits, '_', '-', '.', got {value!r}")
    return value


def _check_float(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SchemaError(f"{where}: expected a number, got {type(value).__name__}")
    if not math.isfinite(value):
        raise SchemaError(f"{where}: expected a finite number, got {value!r}")
    return float(value)


def _check_int(value: Any, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise SchemaError(f"{where}: expected an integer, got {type(value).__name__}")
    if value < 0:
        raise SchemaError(f"{where}: expected a non-negative integer, got {value}")
    return value


def _check_bool(value: Any, where: str) -> bool:
    if not isinstance(value, bool):
        raise SchemaError(f"{where}: expected true or false, got {type(value).__name__}")
    return value


def _check_str(value: Any, where: str) -> str:
    if not isinstance(value, str):
        raise SchemaError(f"{where}: expected a string, got {type(value).__name__}")
    return value


def _check_bytes(value: Any, where: str) -> bytes:
    if not isinstance(value, (bytes, bytearray)):
        raise SchemaError(f"{where}: expected binary data, got {type(value).__name__}")
    return bytes(value)


def _check_matrix(value: Any, where: str, cols: int, rows: int | None = None) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise SchemaError(f"{where}: expected a list of {cols}-number rows ({exc})") from None
    if arr.size == 0:
        arr = arr.reshape(0, cols)
    if arr.ndim != 2 or arr.shape[1] != cols or (rows is not None and arr.shape[0] != rows):
        want = f"{rows}x{cols}" if rows is not None else f"n x {cols}"
        raise SchemaError(f"{where}: expected a {want} list of rows, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise SchemaError(f"{where}: contains NaN or infinite values")
    return arr


def _check_vector(value: Any, where: str) -> np.ndarray:
    if not isinstance(value, (list, tuple)):
        raise SchemaError(f"{where}: expected a list of numbers, got {type(value).__name__}")
    return np.array([_check_float(v, f"{where}[{i}]") for i, v in enumerate(value)], dtype=np.float64)


def _check_len(value: Any, limit: int, where: str) -> None:
    """Refuse a list or map of more than ``limit`` entries before any of them is converted."""
    if len(value) > limit:
        raise LimitError("too_many_items", f"{where}: {len(value)} entries, more than the limit of {limit}")


def _check_points(value: Any, where: str) -> np.ndarray:
    if isinstance(value, (list, tuple, np.ndarray)):
        _check_len(value, MAX_LIST_ITEMS, where)
    return _check_matrix(value, where, 2)


def _check_int_list(value: Any, where: str) -> list[int]:
    if not isinstance(value, list):
        raise SchemaError(f"{where}: expected a list of integers, got {type(value).__name__}")
    _check_len(value, MAX_LIST_ITEMS, where)
    return [_check_int(v, f"{where}[{i}]") for i, v in enumerate(value)]


def _check_float_map(value: Any, where: str) -> dict[str, float]:
    if not isinstance(value, dict):
        raise SchemaError(f"{where}: expected a map of name to number, got {type(value).__name__}")
    _check_len(value, MAX_MAP_ENTRIES, where)
    return {_check_str(k, f"{where} key"): _check_float(v, f"{where}[{k!r}]") for k, v in value.items()}


def _check_int_map(value: Any, where: str) -> dict[str, int]:
    if not isinstance(value, dict):
        raise SchemaError(f"{where}: expected a map of name to integer, got {type(value).__name__}")
    _check_len(value, MAX_MAP_ENTRIES, where)
    return {_check_str(k, f"{where} key"): _check_int(v, f"{where}[{k!r}]") for k, v in value.items()}


def _check_latency(value: Any, where: str) -> dict[str, dict[str, float]]:
    if not isinstance(value, dict):
        raise SchemaError(f"{where}: expected a map of stage to {{p50, p99, mean}}, got {type(value).__name__}")
    _check_len(value, MAX_MAP_ENTRIES, where)
    return {_check_str(k, f"{where} key"): _check_float_map(v, f"{where}[{k!r}]") for k, v in value.items()}


def _check_tracks(value: Any, where: str) -> list[Track]:
    if not isinstance(value, list):
        raise SchemaError(f"{where}: expected a list of track maps, got {type(value).__name__}")
    _check_len(value, MAX_TRACKS, where)
    return [Track.from_wire(item, f"{where}[{i}]") for i, item in enumerate(value)]


def _check_frame(value: Any, where: str, limits: Limits) -> Frame | None:
    if value is None:
        return None
    return Frame.from_wire(value, where, limits)


def _check_boxes(value: Any, where: str, limits: Limits) -> np.ndarray:
    """An (n, 5) box array, refused before conversion when it has more than ``limits.max_boxes`` rows."""
    if isinstance(value, (list, tuple, np.ndarray)) and len(value) > limits.max_boxes:
        raise LimitError("too_many_boxes", f"{where}: {len(value)} boxes, more than the limit of {limits.max_boxes}")
    return _check_matrix(value, where, 5)


def check_pixels(width: int, height: int, max_pixels: int, where: str) -> None:
    """LimitError ``frame_too_large`` when a ``width`` x ``height`` image has more than ``max_pixels`` pixels."""
    if width * height > max_pixels:
        raise LimitError("frame_too_large", f"{where}: image of {width}x{height} = {width * height} pixels exceeds "
                                            f"the limit of {max_pixels} pixels")


def clip_boxes(boxes: np.ndarray, width: int, height: int, where: str) -> np.ndarray:
    """Boxes ``[x y w h score]`` (1-based) of a ``width`` x ``height`` image, clipped to the image grown by its
    own size on every side (a partly visible person's box may reach past the edge; a reach beyond that is
    nonsense); LimitError ``box_outside`` when a box has no pixel inside the image."""
    if len(boxes) == 0:
        return boxes
    x0, y0 = boxes[:, 0], boxes[:, 1]
    x1, y1 = x0 + boxes[:, 2], y0 + boxes[:, 3]
    outside = (x0 >= width + 1) | (x1 <= 1) | (y0 >= height + 1) | (y1 <= 1)
    if outside.any():
        i = int(np.argmax(outside))
        raise LimitError("box_outside", f"{where}[{i}]: box {boxes[i, :4].tolist()} lies entirely outside the "
                                        f"{width}x{height} image ({int(outside.sum())} such boxes)")
    out = boxes.copy()
    for col, lo, hi, size in ((0, x0, x1, width), (1, y0, y1, height)):
        far = (lo < 1 - size) | (hi > 1 + 2 * size)  # only these change, the others keep their exact values
        lo, hi = np.clip(lo[far], 1 - size, 1 + 2 * size), np.clip(hi[far], 1 - size, 1 + 2 * size)
        out[far, col], out[far, col + 2] = lo, hi - lo
    return out


@dataclass(frozen=True)
class Kind:
    """One wire field kind, declared once: ``check(value, where, limits)`` validates and converts a received
    value, ``to_wire`` gives its msgpack form, ``json`` its JSON schema (a function, since ``tracks`` and
    ``frame`` refer to message classes declared below), ``doc`` its type in docs/WIRE_SCHEMA.md, and ``spec``
    (the msgspec type that accepts no more than ``check``, under given limits) with ``load`` (its decoded
    value as ``check`` would return it) the fast decoding path."""

    check: Callable[[Any, str, Limits], Any]
    to_wire: Callable[[Any], Any]
    json: Callable[[], dict[str, Any]]
    doc: str
    spec: Callable[[Limits], Any]
    load: Callable[[Any, Limits], Any]


def _unlimited(check: Callable[[Any, str], Any]) -> Callable[[Any, str, Limits], Any]:
    return lambda value, where, _limits: check(value, where)


def _same(value: Any) -> Any:
    return value


def _kept(value: Any, _limits: Limits) -> Any:
    return value


def _float_list(value: Any) -> Any:
    return np.asarray(value, dtype=np.float64).tolist()


def _array(cols: int | None) -> Callable[[Any, Limits], np.ndarray]:
    """The ``load`` of a list of numbers (``cols`` None) or of ``cols``-number rows: a float64 array."""
    if cols is None:
        return lambda value, _limits: np.array(value, dtype=np.float64)
    return lambda value, _limits: np.array(value, dtype=np.float64).reshape(-1, cols)


_NUMBER: dict[str, Any] = {"type": "number"}
_COUNT: dict[str, Any] = {"type": "integer", "minimum": 0}


def _rows_json(cols: int) -> Callable[[], dict[str, Any]]:
    return lambda: {"type": "array", "items": {"type": "array", "items": dict(_NUMBER), "minItems": cols,
                                               "maxItems": cols}}


_FINITE = Annotated[float, msgspec.Meta(ge=-sys.float_info.max, le=sys.float_info.max)]
"""A finite number: NaN fails both bounds, an infinity one of them."""
_NONNEGATIVE = Annotated[int, msgspec.Meta(ge=0)]
_NAME = Annotated[str, msgspec.Meta(pattern=_NAME_RE.pattern)]


def _bounded(kind: Any, limit: int) -> Any:
    return Annotated[kind, msgspec.Meta(max_length=limit)]


def _row(cols: int) -> Any:
    return tuple[(_FINITE,) * cols]


def _spec(kind: Any) -> Callable[[Limits], Any]:
    return lambda _limits: kind


KINDS: dict[str, Kind] = {
    "name": Kind(_unlimited(_check_name), _same, lambda: {"type": "string"},
                 "str (name: letters, digits, `_-.`)", _spec(_NAME), _kept),
    "str": Kind(_unlimited(_check_str), _same, lambda: {"type": "string"}, "str", _spec(str), _kept),
    "bool": Kind(_unlimited(_check_bool), _same, lambda: {"type": "boolean"}, "bool", _spec(bool), _kept),
    "int": Kind(_unlimited(_check_int), int, lambda: dict(_COUNT), "int (>= 0)", _spec(_NONNEGATIVE), _kept),
    "float": Kind(_unlimited(_check_float), float, lambda: dict(_NUMBER), "float (finite)", _spec(_FINITE), _kept),
    # Foxglove's JSON-schema convention for binary fields (msgpack bin on the wire)
    "bytes": Kind(_unlimited(_check_bytes), _same, lambda: {"type": "string", "contentEncoding": "base64"}, "bin",
                  _spec(bytes), _kept),
    "boxes": Kind(_check_boxes, _float_list, _rows_json(5), "array of [float x5]",
                  lambda limits: _bounded(list[_row(5)], limits.max_boxes), _array(5)),
    "points": Kind(_unlimited(_check_points), _float_list, _rows_json(2), "array of [float x2]",
                   _spec(_bounded(list[_row(2)], MAX_LIST_ITEMS)), _array(2)),
    "vector": Kind(_unlimited(_check_vector), _float_list, lambda: {"type": "array", "items": dict(_NUMBER)},
                   "array of float", _spec(list[_FINITE]), _array(None)),
    "matrix3": Kind(_unlimited(lambda v, w: _check_matrix(v, w, 3, 3)), _float_list, _rows_json(3),
                    "3 arrays of [float x3]", _spec(tuple[_row(3), _row(3), _row(3)]), _array(None)),
    "matrix2": Kind(_unlimited(lambda v, w: _check_matrix(v, w, 2, 2)), _float_list, _rows_json(2),
                    "2 arrays of [float x2]", _spec(tuple[_row(2), _row(2)]), _array(None)),
    "int_list": Kind(_unlimited(_check_int_list), _same, lambda: {"type": "array", "items": dict(_COUNT)},
                     "array of int", _spec(_bounded(list[_NONNEGATIVE], MAX_LIST_ITEMS)), _kept),
    "float_map": Kind(_unlimited(_check_float_map), _same,
                      lambda: {"type": "object", "additionalProperties": dict(_NUMBER)}, "map str -> float",
                      _spec(_bounded(dict[str, _FINITE], MAX_MAP_ENTRIES)), _kept),
    "int_map": Kind(_unlimited(_check_int_map), _same,
                    lambda: {"type": "object", "additionalProperties": dict(_COUNT)}, "map str -> int",
                    _spec(_bounded(dict[str, _NONNEGATIVE], MAX_MAP_ENTRIES)), _kept),
    "latency": Kind(_unlimited(_check_latency), _same,
                    lambda: {"type": "object",
                             "additionalProperties": {"type": "object", "additionalProperties": dict(_NUMBER)}},
                    "map str -> map str -> float",
                    _spec(_bounded(dict[str, _bounded(dict[str, _FINITE], MAX_MAP_ENTRIES)], MAX_MAP_ENTRIES)),
                    _kept),
    "tracks": Kind(_unlimited(_check_tracks), lambda value: [t.to_wire() for t in value],
                   lambda: {"type": "array", "items": fields_schema(Track)}, "array of `track` maps",
                   lambda limits: _bounded(list[_struct(Track, limits)], MAX_TRACKS),
                   lambda value, limits: [_load(Track, t, limits) for t in value]),
    "frame": Kind(_check_frame, lambda value: None if value is None else value.to_wire(),
                  lambda: {"anyOf": [fields_schema(Frame), {"type": "null"}]}, "`frame` map (no envelope) or nil",
                  lambda limits: Optional[_struct(Frame, limits)],
                  lambda value, limits: None if value is None else _load(Frame, value, limits)),
}
"""Every field kind a message may declare (``_f(kind, ...)``)."""


# ------------------------------------------------------------------------------------------- messages
@dataclass(frozen=True)
class WireField:
    """One declared field of a message: its name, kind, unit, meaning and whether it is required."""

    name: str
    kind_name: str
    kind: Kind
    unit: str
    doc: str
    required: bool


_DEFAULT_LIMITS = Limits()


@dataclass
class Message:
    """Base of every wire message: ``encode()`` to msgpack bytes, ``decode(bytes)`` with validation."""

    TYPE: ClassVar[str] = ""

    @classmethod
    def wire_fields(cls) -> tuple[WireField, ...]:
        """The declared fields of this message type in wire order (read once from the dataclass fields)."""
        declared = cls.__dict__.get("_wire_fields")
        if declared is None:
            declared = tuple(
                WireField(f.name, f.metadata["kind"], KINDS[f.metadata["kind"]], f.metadata["unit"], f.metadata["doc"],
                          f.default is MISSING and f.default_factory is MISSING)
                for f in fields(cls))
            cls._wire_fields = declared  # type: ignore[attr-defined]
        return declared

    def to_wire(self) -> dict[str, Any]:
        """The message as a plain map (without the envelope)."""
        return {f.name: f.kind.to_wire(getattr(self, f.name)) for f in self.wire_fields()}

    @classmethod
    def from_wire(cls, obj: Any, where: str | None = None, limits: Limits | None = None) -> Any:
        """Validate a plain map and build the message within ``limits`` (default ``Limits()``); raises
        SchemaError naming the bad field (LimitError naming the bound)."""
        where = where or cls.TYPE
        limits = limits or _DEFAULT_LIMITS
        if not isinstance(obj, dict):
            raise SchemaError(f"{where}: expected a map, got {type(obj).__name__}")
        values: dict[str, Any] = {}
        for f in cls.wire_fields():
            if f.name not in obj:
                if f.required:
                    raise SchemaError(f"{where}: missing field {f.name!r}")
                continue
            values[f.name] = f.kind.check(obj[f.name], f"{where}.{f.name}", limits)
        msg = cls(**values)
        msg.validate()
        msg.check_limits(limits, where)
        return msg

    def validate(self) -> None:
        """Cross-field checks beyond each field's type (overridden where needed)."""

    def check_limits(self, limits: Limits, where: str) -> None:
        """Checks and clipping of a received message against ``limits`` (overridden where needed)."""

    def encode(self) -> bytes:
        """The msgpack bytes of the message with its envelope (``v``, ``type``)."""
        self.validate()
        return msgpack.packb({"v": SCHEMA_VERSION, "type": self.TYPE, **self.to_wire()}, use_bin_type=True)

    @classmethod
    def decode(cls, payload: bytes, limits: Limits | None = None) -> Any:
        """Parse and validate msgpack bytes as this message type within ``limits`` (see ``decode_any``)."""
        msg = _fast_decode(payload, limits or _DEFAULT_LIMITS)
        if type(msg) is cls:
            return msg
        obj = _unpack(payload)
        if obj.get("type") != cls.TYPE:
            raise SchemaError(f"expected a {cls.TYPE!r} message, got type {obj.get('type')!r}")
        return cls.from_wire({k: v for k, v in obj.items() if k not in ("v", "type")}, limits=limits)


def _check_size(payload: bytes) -> int:
    size = len(payload)
    if size > MAX_PAYLOAD_BYTES:
        raise SchemaError(f"payload of {size} bytes exceeds the limit of {MAX_PAYLOAD_BYTES} bytes")
    return size


def _unpack(payload: bytes) -> dict[str, Any]:
    """The envelope-checked map of a payload; SchemaError naming what is wrong (the checking path)."""
    size = _check_size(payload)
    if size == 0:
        raise SchemaError("empty payload")
    try:
        obj = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except (ValueError, TypeError, msgpack.UnpackException) as exc:
        raise SchemaError(f"malformed or truncated msgpack ({size} bytes): {exc}") from None
    if not isinstance(obj, dict):
        raise SchemaError(f"expected a msgpack map at top level, got {type(obj).__name__}")
    version = obj.get("v")
    if version != SCHEMA_VERSION:
        raise SchemaError(f"unsupported schema version {version!r} (this build speaks version {SCHEMA_VERSION})")
    return obj


@dataclass
class Frame(Message):
    """One camera image, JPEG-compressed or raw BGR."""

    TYPE: ClassVar[str] = "frame"
    camera: str = _f("name", "", "camera id, equal to the `<camera>` part of the key")
    seq: int = _f("int", "", "frame sequence number of this camera, +1 per captured frame (gaps = dropped frames)")
    stamp: float = _f("float", "s (Unix epoch)", "capture time")
    width: int = _f("int", "px", "image width")
    height: int = _f("int", "px", "image height")
    encoding: str = _f("str", "", "'jpeg' (JFIF bytes) or 'bgr8' (height*width*3 bytes, row-major, B,G,R)")
    data: bytes = _f("bytes", "", "the image bytes in `encoding`")

    def validate(self) -> None:
        if self.encoding not in ENCODINGS:
            raise SchemaError(f"frame.encoding: expected one of {ENCODINGS}, got {self.encoding!r}")
        if self.width <= 0 or self.height <= 0:
            raise SchemaError(f"frame: image size {self.width}x{self.height} is empty")
        if self.encoding == "bgr8" and len(self.data) != self.width * self.height * 3:
            raise SchemaError(
                f"frame.data: bgr8 {self.width}x{self.height} needs {self.width * self.height * 3} bytes, "
                f"got {len(self.data)}"
            )

    def check_limits(self, limits: Limits, where: str) -> None:
        check_pixels(self.width, self.height, limits.max_pixels, where)

    @classmethod
    def from_rgb(cls, camera: str, seq: int, stamp: float, rgb: np.ndarray, encoding: str = "jpeg",
                 quality: int = 90) -> Frame:
        """Build a frame from an RGB uint8 HxWx3 image, JPEG-compressed at ``quality`` or raw bgr8."""
        if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
            raise InputError(f"frame image: expected uint8 HxWx3 RGB, got {rgb.dtype} {rgb.shape}")
        if encoding == "jpeg":
            try:
                data = encode_jpeg(rgb, quality)
            except InputError as exc:
                raise InputError(f"frame image: {exc}") from None
        elif encoding == "bgr8":
            data = np.ascontiguousarray(rgb[:, :, ::-1]).tobytes()
        else:
            raise InputError(f"frame encoding: expected one of {ENCODINGS}, got {encoding!r}")
        return cls(camera, seq, stamp, rgb.shape[1], rgb.shape[0], encoding, data)

    def rgb(self, max_pixels: int = DEFAULT_MAX_PIXELS) -> np.ndarray:
        """The image as RGB uint8 HxWx3. Before decoding, LimitError when the declared size or the JPEG
        header's exceeds ``max_pixels`` or the two differ; SchemaError for a corrupt JPEG."""
        where = f"frame {self.camera}#{self.seq}"
        check_pixels(self.width, self.height, max_pixels, where)
        if self.encoding == "bgr8":
            bgr = np.frombuffer(self.data, np.uint8).reshape(self.height, self.width, 3)
            return np.ascontiguousarray(bgr[:, :, ::-1])
        try:
            header = jpeg_header(self.data)
        except InputError as exc:
            raise SchemaError(f"{where}: corrupt JPEG ({len(self.data)} bytes): {exc}") from None
        if (header.width, header.height) != (self.width, self.height):
            raise LimitError("frame_size_mismatch", f"{where}: JPEG header says {header.width}x{header.height}, "
                                                    f"message says {self.width}x{self.height}")
        try:
            return decode_jpeg(self.data)
        except InputError as exc:
            raise SchemaError(f"{where}: {exc}") from None


@dataclass
class CameraInfo(Message):
    """A camera's calibration (pinhole intrinsics, distortion, mount pose), as in the calibration file."""

    TYPE: ClassVar[str] = "camera_info"
    camera: str = _f("name", "", "camera id")
    stamp: float = _f("float", "s (Unix epoch)", "time of publication")
    width: int = _f("int", "px", "image width the calibration is for")
    height: int = _f("int", "px", "image height the calibration is for")
    intrinsics: dict = _f("float_map", "px", "{fx, fy, cx, cy}: focal lengths and principal point")
    distortion: np.ndarray = _f("vector", "", "OpenCV distortion coefficients k1 k2 p1 p2 [k3 ...] (may be empty)")
    mount: str = _f("str", "", "'static' (pose is map<-camera) or 'robot' (pose is base_link<-camera)")
    rotation: np.ndarray = _f("matrix3", "",
                              "3x3 rotation; columns = camera x (right), y (down), z (forward) in the parent")
    translation: np.ndarray = _f("vector", "m", "camera centre [x, y, z] in the parent frame (floor z = 0, z up)")

    def validate(self) -> None:
        if self.mount not in ("static", "robot"):
            raise SchemaError(f"camera_info.mount: expected 'static' or 'robot', got {self.mount!r}")
        missing = {"fx", "fy", "cx", "cy"} - set(self.intrinsics)
        if missing:
            raise SchemaError(f"camera_info.intrinsics: missing {sorted(missing)}")
        if np.asarray(self.translation).shape != (3,):
            raise SchemaError(f"camera_info.translation: expected 3 numbers, got {np.asarray(self.translation).shape}")

    def calibration(self) -> Calibration:
        """The camera's Calibration; ConfigError naming the camera when it is not a valid one (e.g. a singular
        rotation or a static camera below the floor)."""
        return make_calibration(self.width, self.height, {k: self.intrinsics[k] for k in ("fx", "fy", "cx", "cy")},
                                self.distortion, self.mount, self.rotation, self.translation,
                                f"camera_info {self.camera}")

    @classmethod
    def from_calibration(cls, camera: str, stamp: float, cal: Calibration) -> CameraInfo:
        """The message announcing ``cal`` as camera ``camera``."""
        c = cal.camera
        return cls(camera, stamp, c.width, c.height, {"fx": c.fx, "fy": c.fy, "cx": c.cx, "cy": c.cy},
                   c.distortion.copy(), cal.mount, cal.pose.rotation.copy(), cal.pose.translation.copy())


@dataclass
class Proposals(Message):
    """ACF candidate boxes of one frame, with the frame itself so a verifier needs no join."""

    TYPE: ClassVar[str] = "proposals"
    camera: str = _f("name", "", "camera id")
    seq: int = _f("int", "", "sequence number of the source frame")
    stamp: float = _f("float", "s (Unix epoch)", "capture time of the source frame")
    boxes: np.ndarray = _f("boxes", "px",
                           "n rows [x, y, w, h, score], 1-based top-left corner; ACF score (higher = more confident)")
    timing: dict = _f("float_map", "s", "time spent per stage so far, e.g. {'decode': .., 'acf': ..}", {})
    skipped: list = _f("int_list", "",
                       "sequence numbers of this worker's share that it dropped since its last message", [])
    frame: Frame | None = _f("frame", "", "the source Frame message (map without envelope), or nil", None)

    def check_limits(self, limits: Limits, where: str) -> None:
        if self.frame is not None:
            self.boxes = clip_boxes(self.boxes, self.frame.width, self.frame.height, f"{where}.boxes")


@dataclass
class Detections(Message):
    """Verified pedestrian boxes of one frame."""

    TYPE: ClassVar[str] = "detections"
    camera: str = _f("name", "", "camera id")
    seq: int = _f("int", "", "sequence number of the source frame")
    stamp: float = _f("float", "s (Unix epoch)", "capture time of the source frame")
    width: int = _f("int", "px", "source image width")
    height: int = _f("int", "px", "source image height")
    boxes: np.ndarray = _f("boxes", "px",
                           "n rows [x, y, w, h, score], 1-based top-left corner, kept by the verifier; score in "
                           "ACF units (paper mode: the ACF score; fused: ACF score + w * CNN logit)")
    timing: dict = _f("float_map", "s", "time spent per stage so far", {})
    skipped: list = _f("int_list", "", "sequence numbers known dropped upstream since the last message (no wait)", [])
    foot_refined: bool = _f("bool", "", "the boxes' bottom edges were moved onto the feet by the foot-row refinement "
                                        "(the verifier's, pdnav_core.tracking.foot_refine): the tracker takes them "
                                        "with its refined foot-row noise and never refines them again", False)

    def check_limits(self, limits: Limits, where: str) -> None:
        self.boxes = clip_boxes(self.boxes, self.width, self.height, f"{where}.boxes")


@dataclass
class RobotPose(Message):
    """The robot's pose on the floor."""

    TYPE: ClassVar[str] = "robot_pose"
    stamp: float = _f("float", "s (Unix epoch)", "time the pose was measured")
    x: float = _f("float", "m", "position in the map frame")
    y: float = _f("float", "m", "position in the map frame")
    theta: float = _f("float", "rad", "heading, counter-clockwise from the map +x axis")


@dataclass
class Track(Message):
    """One tracked person (an element of Tracks.tracks, not sent on its own)."""

    TYPE: ClassVar[str] = "track"

    id: int = _f("int", "", "track id, stable over the track's life")
    x: float = _f("float", "m", "position in the map frame")
    y: float = _f("float", "m", "position in the map frame")
    vx: float = _f("float", "m/s", "velocity in the map frame")
    vy: float = _f("float", "m/s", "velocity in the map frame")
    cov: np.ndarray = _f("matrix2", "m^2", "2x2 covariance of (x, y)")


@dataclass
class Tracks(Message):
    """All confirmed world tracks after the tracker took in one camera frame."""

    TYPE: ClassVar[str] = "tracks"
    stamp: float = _f("float", "s (Unix epoch)", "capture time of the frame that produced this update")
    camera: str = _f("name", "", "camera whose frame produced this update")
    seq: int = _f("int", "", "sequence number of that frame")
    tracks: list = _f("tracks", "", "list of track maps {id, x, y, vx, vy, cov}")
    timing: dict = _f("float_map", "s", "time spent per stage for that frame", {})


@dataclass
class Goal(Message):
    """Where the robot should go."""

    TYPE: ClassVar[str] = "goal"
    stamp: float = _f("float", "s (Unix epoch)", "time the goal was set")
    x: float = _f("float", "m", "goal position in the map frame")
    y: float = _f("float", "m", "goal position in the map frame")


@dataclass
class Plan(Message):
    """A human-aware path from the robot pose to the goal."""

    TYPE: ClassVar[str] = "plan"
    stamp: float = _f("float", "s (Unix epoch)", "time the plan was computed")
    tracks_stamp: float = _f("float", "s (Unix epoch)", "capture time of the tracks the plan used")
    status: str = _f("str", "", "'ok', 'no_path', 'goal_blocked' (planner statuses) or 'invalid_request' "
                                "(start or goal off the map or in an obstacle)")
    waypoints: np.ndarray = _f("points", "m", "n rows [x, y] in the map frame, start to goal")
    cost: float = _f("float", "", "path cost (planner units; 0 when no path)")
    reason: str = _f("str", "", "why the plan was made or failed, e.g. 'goal changed'")
    goal: np.ndarray = _f("points", "m", "1 row [x, y]: the goal this plan is for")


@dataclass
class ServiceStats(Message):
    """Health of one service instance, published every second."""

    TYPE: ClassVar[str] = "service_stats"
    service: str = _f("name", "", "service name (ingest, proposal, verifier, tracker, planner)")
    instance: str = _f("name", "", "instance id")
    stamp: float = _f("float", "s (Unix epoch)", "time of publication")
    uptime: float = _f("float", "s", "time since the service started")
    counters: dict = _f("int_map", "", "totals since start: received, processed, published, dropped, errors")
    rates: dict = _f("float_map", "1/s", "messages per second over the last period, same names as counters")
    latency: dict = _f("latency", "ms", "per stage {p50, p99, mean} over the last period; 'age' = capture->publish")
    errors: dict = _f("int_map", "", "error counts by kind since start, e.g. {'schema': 2, 'jpeg': 1}")


MESSAGE_TYPES: dict[str, type[Message]] = {
    cls.TYPE: cls
    for cls in (Frame, CameraInfo, Proposals, Detections, RobotPose, Tracks, Goal, Plan, ServiceStats)
}


def decode_any(payload: bytes, limits: Limits | None = None) -> Message:
    """Decode a message of whatever type its envelope names, within ``limits``."""
    msg = _fast_decode(payload, limits or _DEFAULT_LIMITS)
    if msg is not None:
        return msg
    obj = _unpack(payload)
    cls = MESSAGE_TYPES.get(obj.get("type"))  # type: ignore[arg-type]
    if cls is None:
        raise SchemaError(f"unknown message type {obj.get('type')!r}")
    return cls.from_wire({k: v for k, v in obj.items() if k not in ("v", "type")}, limits=limits)


# ------------------------------------------------------------------------------------- fast decoding
# msgspec decodes and type-checks a valid message in one C pass, against types generated from the declaration
# (``Kind.spec``) that accept no more than the checking path (``Kind.check``). Anything it refuses goes through
# the checking path, which accepts it or raises the SchemaError naming the problem: errors are the same
# either way, and a valid message never depends on which path read it.
@lru_cache(maxsize=None)
def _struct(cls: type[Message], limits: Limits, envelope: bool = False) -> type[msgspec.Struct]:
    """The msgspec type of ``cls``'s fields within ``limits`` (with the ``v``/``type`` envelope if asked)."""
    specs: list[tuple[Any, ...]] = [("v", Literal[SCHEMA_VERSION])] if envelope else []
    for f in cls.wire_fields():
        spec = f.kind.spec(limits)
        specs.append((f.name, spec) if f.required else (f.name, Union[spec, msgspec.UnsetType], msgspec.UNSET))
    tag = {"tag_field": "type", "tag": cls.TYPE} if envelope else {}
    return msgspec.defstruct(f"{cls.__name__}Wire", specs, kw_only=True, **tag)


@lru_cache(maxsize=None)
def _decoder(limits: Limits) -> msgspec.msgpack.Decoder:
    """One decoder for every message type (tagged by ``type``) within ``limits``."""
    return msgspec.msgpack.Decoder(Union[tuple(_struct(cls, limits, True) for cls in MESSAGE_TYPES.values())])


def _load(cls: type[Message], obj: msgspec.Struct, limits: Limits) -> Any:
    """The message of a decoded msgspec value, with its cross-field checks and limits applied."""
    values = {}
    for f in cls.wire_fields():
        value = getattr(obj, f.name)
        if value is not msgspec.UNSET:
            values[f.name] = f.kind.load(value, limits)
    msg = cls(**values)
    msg.validate()
    msg.check_limits(limits, cls.TYPE)
    return msg


def _fast_decode(payload: bytes, limits: Limits) -> Message | None:
    """The message of a valid payload, or None when the checking path must judge it."""
    _check_size(payload)
    try:
        obj = _decoder(limits).decode(payload)
        return _load(MESSAGE_TYPES[obj.__struct_config__.tag], obj, limits)
    except (msgspec.MsgspecError, SchemaError):
        return None


# ---------------------------------------------------------------------------------------- JSON schemas
JSON_SCHEMA_PREFIX = "pdnav."
"""Title prefix of the generated JSON schemas (``pdnav.<type>``), also the MCAP schema names."""


def fields_schema(cls: type[Message]) -> dict[str, Any]:
    """The JSON schema of a message's own fields (without the envelope), from their declared kinds and docs."""
    props: dict[str, Any] = {}
    for f in cls.wire_fields():
        prop = f.kind.json()
        prop["description"] = f.doc + (f" [{f.unit}]" if f.unit else "")
        props[f.name] = prop
    return {"type": "object", "title": f"{JSON_SCHEMA_PREFIX}{cls.TYPE}", "description": (cls.__doc__ or "").strip(),
            "properties": props, "required": [f.name for f in cls.wire_fields() if f.required]}


def json_schema(message_type: str) -> dict[str, Any]:
    """The JSON schema (draft 2020-12) of a wire message type, envelope fields ``v`` and ``type`` included."""
    cls = MESSAGE_TYPES.get(message_type)
    if cls is None:
        raise SchemaError(f"unknown message type {message_type!r}")
    schema = fields_schema(cls)
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["properties"] = {
        "v": {"const": SCHEMA_VERSION, "description": "schema version"},
        "type": {"const": message_type, "description": "message type"},
        **schema["properties"],
    }
    schema["required"] = ["v", "type", *schema["required"]]
    return schema


# ----------------------------------------------------------------------------------------------- keys
@dataclass(frozen=True)
class Keys:
    """The key-expression layout: everything lives under ``<prefix>/<site>/``."""

    site: str = "default"
    prefix: str = "pdnav"

    def __post_init__(self) -> None:
        for part in self.prefix.split("/"):
            _check_name(part, "key prefix")
        _check_name(self.site, "site")

    @property
    def root(self) -> str:
        return f"{self.prefix}/{self.site}"

    def cam(self, camera: str, kind: str) -> str:
        """``cam/<camera>/<kind>`` with kind in frame, info, proposals, detections; camera may be ``*``."""
        if kind not in CAMERA_KINDS:
            raise SchemaError(f"unknown camera key kind {kind!r} (expected one of {CAMERA_KINDS})")
        if camera != "*":
            _check_name(camera, "camera")
        return f"{self.root}/cam/{camera}/{kind}"

    @property
    def tracks(self) -> str:
        return f"{self.root}/tracks"

    @property
    def pose(self) -> str:
        return f"{self.root}/robot/pose"

    @property
    def goal(self) -> str:
        return f"{self.root}/robot/goal"

    @property
    def plan(self) -> str:
        return f"{self.root}/robot/plan"

    def stats(self, service: str = "*", instance: str = "*") -> str:
        return f"{self.root}/stats/{service}/{instance}"

    def alive(self, service: str = "*", instance: str = "*") -> str:
        return f"{self.root}/alive/{service}/{instance}"

    def camera_of(self, key: str) -> str:
        """The <camera> part of a ``cam/<camera>/<kind>`` key; SchemaError when the key is not one."""
        head = f"{self.root}/cam/"
        parts = key[len(head):].split("/") if key.startswith(head) else []
        if len(parts) != 2 or parts[1] not in CAMERA_KINDS:
            raise SchemaError(f"key {key!r} is not a {head}<camera>/<kind> key")
        return parts[0]


CAMERA_KINDS = ("frame", "info", "proposals", "detections")


@dataclass(frozen=True)
class KeySpec:
    """One key expression of the layout, under ``<prefix>/<site>/``: the message type on it (None for a
    liveliness token), who publishes it, and its QoS."""

    key: str
    message: str | None
    publisher: str
    qos: str


KEY_LAYOUT: tuple[KeySpec, ...] = (
    KeySpec("cam/<camera>/frame", "frame", "ingest", "BLOCK, express; subscribers keep the newest (latest-wins)"),
    KeySpec("cam/<camera>/info", "camera_info", "ingest (at start and every 1 s)", "reliable"),
    KeySpec("cam/<camera>/proposals", "proposals", "proposal workers", "BLOCK, express; latest-wins"),
    KeySpec("cam/<camera>/detections", "detections", "verifier workers", "BLOCK, express"),
    KeySpec("tracks", "tracks", "tracker (after every fused frame)", "BLOCK, express"),
    KeySpec("robot/pose", "robot_pose", "the robot (localisation)", "reliable, BLOCK"),
    KeySpec("robot/goal", "goal", "any client", "reliable, BLOCK"),
    KeySpec("robot/plan", "plan", "planner (on every replan, re-sent every 1 s)", "reliable, BLOCK"),
    KeySpec("stats/<service>/<instance>", "service_stats", "every service, every 1 s", "default"),
    KeySpec("alive/<service>/<instance>", None, "every service while it runs", "liveliness"),
)
"""Every key of the layout (``Keys`` builds them), in the order docs/WIRE_SCHEMA.md lists them."""


def check_camera_key(keys: Keys, key: str, msg: Any) -> None:
    """Reject a camera message whose key names another camera than the message does."""
    camera = keys.camera_of(key)
    if getattr(msg, "camera", camera) != camera:
        raise SchemaError(f"message on key {key!r} is for camera {msg.camera!r}")
