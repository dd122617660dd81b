"""A Foxglove WebSocket client (the SDK's protocol, subprotocol ``foxglove.sdk.v1``) that subscribes to every
channel the server advertises and keeps the newest message of each: a stand-in for one open Foxglove app, so
``pdnav bench pipeline --foxglove`` measures the live server under the load a viewer puts on it; the tests read
what it received with the channels' own schemas (``pdnav_core.foxglove.decode``).

Needs the ``websockets`` library (the project's test extra)."""

from __future__ import annotations

import base64
import json
import struct
import threading
from typing import Any

from pdnav_core.errors import InputError
from pdnav_core.foxglove.decode import schema_decoder

SUBPROTOCOL = "foxglove.sdk.v1"
"""The WebSocket subprotocol of the Foxglove SDK's server (formerly ``foxglove.websocket.v1``, which the SDK's
server no longer accepts)."""
MESSAGE_DATA = 0x01
"""Opcode of a server's binary message-data frame: uint32 subscription id, uint64 log time (ns), payload."""


class FoxgloveClient:
    """Connects to ``url``, subscribes to each advertised channel (subscription id = channel id) and records, per
    topic, how many messages came and the newest (log time in ns, payload), on a thread of its own."""

    def __init__(self, url: str, timeout: float = 10.0) -> None:
        try:
            from websockets.sync.client import connect
        except ImportError:
            raise InputError("the Foxglove client needs the websockets library (pip install 'pdnav[test]')") from None
        self._connect = connect(url, subprotocols=[SUBPROTOCOL], open_timeout=timeout, max_size=None)
        self._ws = self._connect.__enter__()
        self.server_info: dict[str, Any] | None = None
        self.channels: dict[int, dict[str, Any]] = {}
        self.counts: dict[str, int] = {}
        self.latest: dict[str, tuple[int, bytes]] = {}
        self.failures = 0
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._loop, name="foxglove:client", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        from websockets.exceptions import ConnectionClosed

        try:
            for frame in self._ws:
                if isinstance(frame, str):
                    self._on_text(json.loads(frame))
                elif frame[0] == MESSAGE_DATA:
                    sub, log_time = struct.unpack_from("<IQ", frame, 1)
                    self._on_message(sub, log_time, bytes(frame[13:]))
        except ConnectionClosed:
            return

    def _on_text(self, msg: dict[str, Any]) -> None:
        op = msg.get("op")
        if op == "serverInfo":
            self.server_info = msg
        elif op == "advertise":
            with self._lock:
                new = [c for c in msg["channels"] if c["id"] not in self.channels]
                self.channels.update({c["id"]: c for c in new})
            if new:
                self._ws.send(json.dumps({"op": "subscribe",
                                          "subscriptions": [{"id": c["id"], "channelId": c["id"]} for c in new]}))
        elif op == "unadvertise":
            with self._lock:
                for cid in msg["channelIds"]:
                    self.channels.pop(cid, None)

    def _on_message(self, sub: int, log_time: int, payload: bytes) -> None:
        with self._lock:
            channel = self.channels.get(sub)
            if channel is None:
                self.failures += 1
                return
            topic = channel["topic"]
            self.counts[topic] = self.counts.get(topic, 0) + 1
            self.latest[topic] = (log_time, payload)

    def channel(self, topic: str) -> dict[str, Any] | None:
        """The advertised channel of ``topic`` (None before it is advertised)."""
        with self._lock:
            return next((c for c in self.channels.values() if c["topic"] == topic), None)

    def decoded(self, topic: str) -> Any:
        """The newest message of ``topic`` decoded with its advertised schema (None before one came)."""
        with self._lock:
            got = self.latest.get(topic)
        channel = self.channel(topic)
        if got is None or channel is None:
            return None
        data = channel["schema"]
        raw = base64.b64decode(data) if channel["schemaEncoding"] == "protobuf" else data.encode()
        return schema_decoder(channel["schemaName"], channel["schemaEncoding"], raw)(got[1])

    def close(self) -> None:
        self._connect.__exit__(None, None, None)
        self._thread.join(timeout=5)
