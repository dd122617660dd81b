"""JPEG encoding and decoding of RGB images, and a JPEG's size read from its header without decoding, so a
frame's pixel count can be checked before any work.

The header is a chain of segments, each ``0xFF <marker>`` then (for most markers) a 2-byte big-endian length
that counts itself. The first start-of-frame segment (SOF0..SOF15, except DHT, JPG and DAC, which share the
range) holds precision (1 byte), height (2), width (2) and the number of components (1). Scanning stops there,
so the cost depends only on the header's length, not on the image.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pdnav_core.errors import InputError

_SOF = frozenset({0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF})
_STANDALONE = frozenset({0x01, *range(0xD0, 0xD8)})  # TEM and RST0..7 carry no length
_NO_FRAME = frozenset({0xD8, 0xD9, 0xDA})  # a second SOI, EOI or start-of-scan before any SOF


@dataclass(frozen=True)
class JpegHeader:
    """What the frame header says: image ``width`` x ``height`` in pixels and the number of ``components``."""

    width: int
    height: int
    components: int


def jpeg_header(data: bytes) -> JpegHeader:
    """The size in the first SOF segment of ``data``; InputError when it is not a JPEG or ends before one."""
    if data[:2] != b"\xff\xd8":
        raise InputError("not a JPEG: no start-of-image marker")
    pos, end = 2, len(data)
    while True:
        if pos >= end or data[pos] != 0xFF:
            raise InputError(f"corrupt JPEG header: no marker at byte {pos} of {end}")
        while pos < end and data[pos] == 0xFF:  # fill bytes may precede a marker
            pos += 1
        if pos >= end:
            raise InputError(f"truncated JPEG header: ends after a marker prefix at byte {end}")
        marker = data[pos]
        pos += 1
        if marker in _STANDALONE:
            continue
        if marker in _NO_FRAME or marker == 0x00:
            raise InputError(f"corrupt JPEG header: marker 0x{marker:02X} at byte {pos - 1} before any frame header")
        if pos + 2 > end:
            raise InputError(f"truncated JPEG header: segment 0x{marker:02X} at byte {pos - 1} has no length")
        length = int.from_bytes(data[pos:pos + 2], "big")
        if length < 2 or (marker in _SOF and length < 8) or pos + length > end:
            raise InputError(f"truncated or corrupt JPEG header: segment 0x{marker:02X} at byte {pos - 1} "
                             f"claims {length} bytes, {end - pos} left")
        if marker in _SOF:
            return _frame_header(data[pos + 2:pos + 8])
        pos += length


def _frame_header(sof: bytes) -> JpegHeader:
    """Parse the 6 fixed bytes of a SOF segment (after its length): precision, height, width, components."""
    height, width, components = int.from_bytes(sof[1:3], "big"), int.from_bytes(sof[3:5], "big"), sof[5]
    if width == 0 or height == 0 or components == 0:
        raise InputError(f"JPEG frame header gives size {width}x{height} with {components} components "
                         "(a height set later by a DNL marker is not supported)")
    return JpegHeader(width, height, components)


def encode_jpeg(rgb: np.ndarray, quality: int = 90) -> bytes:
    """JFIF bytes of an RGB uint8 ``H x W x 3`` image at ``quality`` (1-100); InputError when OpenCV fails."""
    bgr = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR)  # far faster than a negative-stride copy
    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise InputError("JPEG encoding failed")
    return buf.tobytes()


def decode_jpeg(data: bytes) -> np.ndarray:
    """The RGB uint8 ``H x W x 3`` image of JPEG bytes, EXIF orientation ignored (so it has the header's size);
    InputError when the bytes do not decode."""
    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION)
    if bgr is None:
        raise InputError(f"corrupt JPEG ({len(data)} bytes)")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)  # far faster than a negative-stride numpy copy
