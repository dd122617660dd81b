"""The live Foxglove server (services/foxglove.py) as a process on a local router, read by a client speaking the
Foxglove WebSocket protocol: every channel is advertised, subscribed and decoded with its advertised schema, and
what it carries matches what was published on Zenoh (boxes = detections, people = tracks, path = plan)."""

from __future__ import annotations

import socket

import pytest

from foxglove_samples import MAP, TOPICS, check_decoded, messages
from helpers import wait_until
from pdnav.cli.main import main
from pdnav_core.bench.foxglove_client import FoxgloveClient
from pdnav.launch import Launcher
from services.common import free_port
from services.foxglove import FoxgloveConfig

pytest.importorskip("websockets")


def test_live_server_binds_loopback_by_default():
    assert FoxgloveConfig().host == "127.0.0.1"


def test_every_channel_decodes_with_its_advertised_schema_and_matches_the_wire(tmp_path):
    port = free_port()
    with Launcher(tmp_path / "logs", site="fxlive") as launcher:
        launcher.start("foxglove", ["--port", str(port), "--map", str(MAP), "--nice", "0"], "foxglove")
        launcher.wait_alive(["foxglove"], timeout=60)
        client = FoxgloveClient(f"ws://127.0.0.1:{port}")
        try:
            pubs = {key: launcher.session.declare_publisher(key) for key, _ in messages(launcher.keys)}

            def all_received() -> bool:
                for key, payload in messages(launcher.keys):
                    pubs[key].put(payload)
                return all(t in client.latest for t in TOPICS)

            assert wait_until(all_received, 30, period=0.3), f"missing {set(TOPICS) - set(client.latest)}"
            assert client.server_info is not None and client.failures == 0
            decoded = {t: client.decoded(t) for t in TOPICS}
        finally:
            client.close()

    check_decoded(decoded, launcher.keys)


def test_a_busy_port_is_a_clear_error(capsys):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        assert main(["serve", "foxglove", "--port", str(port), "--nice", "0", "--zenoh-mode", "peer"]) == 2
    assert f"cannot serve on 127.0.0.1:{port}" in capsys.readouterr().err
