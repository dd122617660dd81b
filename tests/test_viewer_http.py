"""The viewer's HTTP server against a hostile client, over real sockets (issue 11 item 7).

A DNS-rebinding page sends its own name as ``Host``; idle or stalled connections must not pin threads
forever; connections past the cap are refused; odd queries such as ``?seq=²`` get 400, never a
traceback; and after all of it the viewer still serves the right state and frames.
"""

from __future__ import annotations

import json
import re
import socket
import time
from collections import Counter
from typing import Iterator

import pytest

from pdnav.cli.main import main
from pdnav_core.schema import Frame
from services.common import free_port
from services.viewer_http import HttpHooks, HttpPolicy, ViewerHTTPServer, host_name, start_http
from test_viewer_state import fed_state, frame


class Recorder:
    """HttpHooks that remember what the server counted and refused."""

    def __init__(self) -> None:
        self.counts: Counter[str] = Counter()
        self.refusals: Counter[str] = Counter()

    def hooks(self) -> HttpHooks:
        return HttpHooks(count=lambda name: self.counts.update([name]),
                         report=lambda reason, _exc: self.refusals.update([reason]))


@pytest.fixture
def viewer(request) -> Iterator[tuple[ViewerHTTPServer, Recorder]]:
    """A viewer HTTP server on 127.0.0.1 over a fed state; ``request.param`` = (idle_timeout, max_connections)."""
    idle, cap = getattr(request, "param", (5.0, 8))
    rec = Recorder()
    policy = HttpPolicy.for_bind("127.0.0.1", idle_timeout=idle, max_connections=cap)
    server = start_http(fed_state(), "127.0.0.1", free_port(), None, policy, rec.hooks())
    yield server, rec
    server.shutdown()
    server.server_close()


def raw(server: ViewerHTTPServer, request: bytes, timeout: float = 5.0) -> tuple[int, bytes]:
    """Send ``request`` as is on a new connection; (status, body) of the reply (status 0: closed, no reply)."""
    with socket.create_connection(server.server_address[:2], timeout=timeout) as s:
        s.sendall(request)
        reply = _read_all(s)
    if not reply:
        return 0, b""
    if not reply.startswith(b"HTTP/"):  # the stdlib answers an unparsable request line HTTP/0.9-style: body only
        return int(re.search(rb"Error code: (\d+)", reply).group(1)), reply
    head, _, body = reply.partition(b"\r\n\r\n")
    return int(head.split(b" ", 2)[1]), body


def _read_all(s: socket.socket) -> bytes:
    chunks = []
    while chunk := s.recv(65536):
        chunks.append(chunk)
    return b"".join(chunks)


def get(server: ViewerHTTPServer, target: str, host: str | None = "default") -> tuple[int, bytes]:
    if host == "default":
        host = "127.0.0.1:%d" % server.server_address[1]
    header = f"Host: {host}\r\n" if host is not None else ""
    return raw(server, f"GET {target} HTTP/1.1\r\n{header}Connection: close\r\n\r\n".encode("utf-8"))


def assert_serves_correct_state(server: ViewerHTTPServer) -> None:
    """The state and frame of fed_state(): frame 3 shown (its tracks arrived) with its two boxes."""
    status, body = get(server, "/api/state")
    assert status == 200
    (cam,) = json.loads(body)["cameras"]
    assert cam["seq"] == 3 and len(cam["boxes"]) == 2 and cam["frame"] == "api/frame/cam0?seq=3"
    status, body = get(server, "/" + cam["frame"])
    assert status == 200 and body == Frame.decode(frame(3)).data


# ------------------------------------------------------------------------------------------------ Host
def test_host_header_of_another_name_is_refused(viewer):
    server, rec = viewer
    port = server.server_address[1]
    for host in ("evil.example", f"evil.example:{port}", "127.0.0.1.evil.example", "localhost@evil", "", None):
        for target in ("/api/state", "/api/frame/cam0?seq=3", "/"):
            status, body = get(server, target, host)
            assert status == 403, (host, target)
            assert b"cam0" not in body and b"\xff\xd8" not in body  # neither state nor JPEG leaks
    assert rec.refusals["http_host"] == 18
    for host in (f"127.0.0.1:{port}", f"localhost:{port}", "LOCALHOST.", f"[::1]:{port}", "127.0.0.1"):
        assert get(server, "/api/state", host)[0] == 200, host
    assert_serves_correct_state(server)


def test_host_policy_per_bind_address():
    assert host_name("LocalHost.:8765") == "localhost" and host_name("[::1]:80") == "::1"
    assert host_name("a b") is None and host_name("x:y") is None and host_name(None) is None
    loop = HttpPolicy.for_bind("127.0.0.1")
    assert loop.host_allowed("localhost:1") and not loop.host_allowed("10.0.0.5") and not loop.host_allowed("evil")
    lan = HttpPolicy.for_bind("10.0.0.5", ["robot.local"])
    assert lan.host_allowed("10.0.0.5:8765") and lan.host_allowed("ROBOT.local")
    assert not lan.host_allowed("localhost") and not lan.host_allowed("10.0.0.6")
    anywhere = HttpPolicy.for_bind("0.0.0.0")
    assert anywhere.host_allowed(f"{socket.gethostname()}:8765") and anywhere.host_allowed("localhost")
    assert anywhere.host_allowed("192.168.1.20:8765") and anywhere.host_allowed("[fe80::1]:8765")
    assert not anywhere.host_allowed("evil.example") and not anywhere.host_allowed(None)
    assert HttpPolicy.for_bind("127.0.0.1", ["*"]).host_allowed("evil.example")


# ---------------------------------------------------------------------------------------- connections
@pytest.mark.parametrize("viewer", [(0.5, 8)], indirect=True)
def test_idle_and_stalled_connections_are_closed_after_the_timeout(viewer):
    server, rec = viewer
    silent = socket.create_connection(server.server_address[:2], timeout=5)
    stalled = socket.create_connection(server.server_address[:2], timeout=5)
    stalled.sendall(b"GET /api/state HTTP/1.1\r\nHost: localhost\r\n")  # headers never finished
    t0 = time.monotonic()
    try:
        assert silent.recv(100) == b""  # closed by the server (a socket.timeout here: never closed)
        assert stalled.recv(100) == b""
    finally:
        silent.close()
        stalled.close()
    assert 0.4 < time.monotonic() - t0 < 3.0
    assert rec.counts["http_idle_closed"] == 2
    assert_serves_correct_state(server)


@pytest.mark.parametrize("viewer", [(3.0, 3)], indirect=True)
def test_connections_over_the_cap_are_refused_and_served_again_once_free(viewer):
    server, rec = viewer
    held = [socket.create_connection(server.server_address[:2], timeout=5) for _ in range(3)]
    try:
        status, body = raw(server, b"")  # the fourth: answered at once, without sending anything
        assert (status, body) == (503, b"too many connections\n")
        assert rec.refusals["http_busy"] == 1
    finally:
        for s in held:
            s.close()
    deadline = time.monotonic() + 5
    while not _served(server):  # the slots free up as the server sees the closes
        assert time.monotonic() < deadline, "the viewer never served again after the connections closed"
        time.sleep(0.05)
    assert_serves_correct_state(server)


def _served(server: ViewerHTTPServer) -> bool:
    try:
        return get(server, "/api/state")[0] == 200
    except ConnectionResetError:  # refused while our request was unread: the kernel resets instead of closing
        return False


# ---------------------------------------------------------------------------------------------- queries
BAD_QUERIES = ["/api/frame/cam0?seq=%C2%B2", "/api/frame/cam0?seq=²", "/api/frame/cam0?seq=-1",
               "/api/frame/cam0?seq=1e3", "/api/frame/cam0?seq=+3", "/api/frame/cam0?seq=",
               "/api/frame/cam0?seq=18446744073709551616", "/api/frame/cam0?seq=3&seq=3", "/api/frame/cam0?seq",
               "/api/frame/cam0?seq=%ff", "/api/frame/cam0?foo=1", "/api/frame/cam0?seq=3&&", "/api/state?x=1",
               "/?a=b", "/static/viewer.js?v=1", "http://[/api/state"]


def test_bad_queries_get_400_and_no_traceback(viewer, capfd):
    server, rec = viewer
    for target in BAD_QUERIES:
        status, body = get(server, target)
        assert status == 400, target
        assert body.strip() and b"Traceback" not in body, target
    assert rec.refusals["http_query"] == len(BAD_QUERIES)
    assert get(server, "/api/frame/cam0?seq=18446744073709551615")[0] == 404  # a valid number, not held
    assert get(server, "/api/frame/nope")[0] == 404 and get(server, "/nothing/here")[0] == 404
    assert get(server, "/api/frame/cam0?seq=3")[1] == Frame.decode(frame(3)).data
    assert "Traceback" not in capfd.readouterr().err
    assert_serves_correct_state(server)


def test_malformed_requests_and_other_methods_are_refused_by_status(viewer, capfd):
    server, rec = viewer
    assert raw(server, b"GARBAGE\r\n\r\n")[0] == 400
    assert raw(server, b"GET /api/state HTTP/1.x\r\n\r\n")[0] == 400
    assert raw(server, b"GET /api/state HTTP/1.1\r\n" + b"X: y\r\n" * 101 + b"\r\n")[0] == 431
    assert raw(server, b"POST /api/state HTTP/1.1\r\nHost: localhost\r\nContent-Length: 0\r\n\r\n")[0] == 501
    assert raw(server, b"GET /" + b"a" * 70000 + b" HTTP/1.1\r\n\r\n")[0] == 414
    assert rec.refusals["http_request"] == 5
    assert "Traceback" not in capfd.readouterr().err
    assert_serves_correct_state(server)


def test_viewer_options_are_checked_before_any_session(capsys):
    for bad in (["--max-connections", "0"], ["--idle-timeout", "0"], ["--max-cameras", "0"],
                ["--frame-memory", "0"]):
        assert main(["serve", "viewer", "--nice", "0", *bad]) == 2, bad
        assert "pdnav: error: viewer" in capsys.readouterr().err
