"""Decoders of Foxglove channels from their own schemas, as a Foxglove client reads them: protobuf messages from
the schema's FileDescriptorSet, JSON messages as JSON. Used to read back what the live server and the
Foxglove recordings carry (``pdnav_core.bench.foxglove_client``, the tests)."""

from __future__ import annotations

import json
from functools import lru_cache
from typing import Any, Callable

from pdnav_core.errors import InputError


@lru_cache(maxsize=64)
def schema_decoder(name: str, encoding: str, data: bytes) -> Callable[[bytes], Any]:
    """A function decoding one message of schema ``name`` (``encoding`` ``protobuf``: ``data`` is a serialised
    FileDescriptorSet; ``jsonschema``: a JSON message); InputError for another encoding or a bad schema."""
    if encoding == "jsonschema":
        return json.loads
    if encoding != "protobuf":
        raise InputError(f"schema {name!r}: cannot decode schema encoding {encoding!r}")
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
    from google.protobuf.message import DecodeError

    try:
        files = descriptor_pb2.FileDescriptorSet.FromString(data)
        pool = descriptor_pool.DescriptorPool()
        for proto in files.file:
            pool.Add(proto)
        cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(name))
    except (DecodeError, KeyError, TypeError) as exc:
        raise InputError(f"schema {name!r}: not a usable protobuf FileDescriptorSet ({exc})") from None
    return cls.FromString
