"""The viewer's HTTP side (services/viewer.py): a stdlib ``ThreadingHTTPServer`` that refuses, cleanly and
counted, what a hostile page or client may send it.

- **Host check** (DNS rebinding): a page on another site whose name is made to resolve to this machine
  reaches the viewer with that site's name in ``Host``; only the names the viewer answers to are served
  (see ``HttpPolicy.for_bind``), anything else gets 403.
- **Idle timeout**: a connection that sends nothing (or stalls mid-request) for ``idle_timeout`` seconds is
  closed, so idle sockets do not pin threads forever.
- **Connection cap**: at most ``max_connections`` connections are served at once (one thread each); one
  more is answered 503 at once and closed.
- **Strict queries**: each endpoint takes only its own parameters (``seq`` of ``api/frame``, ASCII digits
  up to 2^64-1); anything else is 400, an unknown path 404, and no request ever gets a traceback.

Refusals are reported by reason (the service's stats ``errors``): ``http_host`` (403), ``http_query`` (400),
``http_busy`` (503), ``http_request`` (the stdlib's own refusals: a malformed request line or headers, an
unsupported method) and ``http_internal`` (500, a bug). Counters: ``served`` (requests),
``http_idle_closed`` (connections closed by the idle timeout), ``http_reset`` (connections that failed
outside a request, e.g. reset by the client).
"""

from __future__ import annotations

import ipaddress
import json
import re
import socket
import threading
from dataclasses import dataclass, field
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import TYPE_CHECKING, Any, Callable, Iterable
from urllib.parse import parse_qs, urlsplit

from pdnav_core.errors import ConfigError, InputError
from pdnav_core.paths import PACKAGE_DIR

if TYPE_CHECKING:
    from pdnav_core.stream.display import ViewerState

STATIC_DIR = PACKAGE_DIR / "data" / "viewer"
STATIC_TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
                ".css": "text/css; charset=utf-8"}
LOOPBACK_HOSTS = frozenset({"localhost", "127.0.0.1", "::1"})
WILDCARD_BINDS = frozenset({"", "0.0.0.0", "::"})
ANY_HOST = "*"
MAX_SEQ = 2**64 - 1
DEFAULT_IDLE_TIMEOUT_S = 10.0
DEFAULT_MAX_CONNECTIONS = 32
_HOST_RE = re.compile(r"(?:\[([0-9a-f:.]+)\]|([a-z0-9._-]+))(?::[0-9]{1,5})?")
_SEQ_RE = re.compile(r"[0-9]{1,20}")
BUSY_REPLY = (b"HTTP/1.0 503 Service Unavailable\r\nContent-Type: text/plain\r\nContent-Length: 21\r\n"
              b"Retry-After: 1\r\nConnection: close\r\n\r\ntoo many connections\n")


class Refused(InputError):
    """A request answered with an error status, counted under ``reason``."""

    def __init__(self, status: int, reason: str, message: str) -> None:
        super().__init__(message)
        self.status = status
        self.reason = reason


# --------------------------------------------------------------------------------------------- policy
def host_name(header: str | None) -> str | None:
    """The name of a ``Host`` header, lower case, without port, brackets or a final dot; None when malformed."""
    m = _HOST_RE.fullmatch((header or "").strip().lower())
    if m is None:
        return None
    return m.group(1) or m.group(2).rstrip(".") or None


def _is_ip(name: str) -> bool:
    try:
        ipaddress.ip_address(name)
    except ValueError:
        return False
    return True


def _is_loopback(name: str) -> bool:
    return name == "localhost" or (_is_ip(name) and ipaddress.ip_address(name).is_loopback)


@dataclass(frozen=True)
class HttpPolicy:
    """What the HTTP server accepts: the Host names, how long a connection may idle, how many may be open.

    ``allowed_hosts`` None accepts any Host; ``any_ip`` also accepts any IP literal (a DNS-rebinding page
    always sends a name: its own)."""

    allowed_hosts: frozenset[str] | None = LOOPBACK_HOSTS
    any_ip: bool = False
    idle_timeout: float = DEFAULT_IDLE_TIMEOUT_S
    max_connections: int = DEFAULT_MAX_CONNECTIONS

    def __post_init__(self) -> None:
        if not self.idle_timeout > 0:
            raise ConfigError(f"viewer idle timeout must be > 0 s, got {self.idle_timeout}")
        if self.max_connections < 1:
            raise ConfigError(f"viewer max connections must be >= 1, got {self.max_connections}")

    @classmethod
    def for_bind(cls, bind: str, extra: Iterable[str] = (), idle_timeout: float = DEFAULT_IDLE_TIMEOUT_S,
                 max_connections: int = DEFAULT_MAX_CONNECTIONS) -> HttpPolicy:
        """The policy of a server bound to ``bind``: it answers to the bound name or address; bound to loopback
        also to localhost, 127.0.0.1 and ::1; bound to all interfaces (0.0.0.0, ::) to those, this machine's
        host names and any IP address; plus the names in ``extra`` (``*`` = any Host, no check)."""
        extra = [e.strip().lower() for e in extra]
        if ANY_HOST in extra:
            return cls(None, True, idle_timeout, max_connections)
        bind = bind.strip().lower().strip("[]")
        names = {bind, *extra}
        wildcard = bind in WILDCARD_BINDS
        if wildcard or _is_loopback(bind):
            names |= LOOPBACK_HOSTS
        if wildcard:
            names |= {socket.gethostname().lower(), socket.getfqdn().lower()}
        names.discard("")
        return cls(frozenset(names), wildcard, idle_timeout, max_connections)

    def host_allowed(self, header: str | None) -> bool:
        """Whether a request with this ``Host`` header is one to answer."""
        if self.allowed_hosts is None:
            return True
        name = host_name(header)
        return name is not None and (name in self.allowed_hosts or (self.any_ip and _is_ip(name)))


def parse_query(query: str, allowed: Iterable[str]) -> dict[str, str]:
    """The parameters of a query string, each at most once and among ``allowed``; Refused (400) otherwise."""
    try:
        params = parse_qs(query, keep_blank_values=True, strict_parsing=True, errors="strict")
    except ValueError as exc:  # UnicodeDecodeError included
        raise Refused(HTTPStatus.BAD_REQUEST, "http_query", f"malformed query {query!r}: {exc}") from None
    unknown = sorted(set(params) - set(allowed))
    if unknown:
        raise Refused(HTTPStatus.BAD_REQUEST, "http_query", f"unknown query parameter(s) {unknown} "
                                                            f"(this path takes {sorted(allowed) or 'none'})")
    repeated = sorted(k for k, v in params.items() if len(v) > 1)
    if repeated:
        raise Refused(HTTPStatus.BAD_REQUEST, "http_query", f"query parameter(s) {repeated} given more than once")
    return {k: v[0] for k, v in params.items()}


def parse_seq(value: str | None) -> int | None:
    """A frame number from a query (None when absent); Refused (400) unless ASCII digits up to 2^64-1."""
    if value is None:
        return None
    if not _SEQ_RE.fullmatch(value) or int(value) > MAX_SEQ:
        raise Refused(HTTPStatus.BAD_REQUEST, "http_query",
                      f"seq must be a frame number (ASCII digits, at most {MAX_SEQ}), got {value!r}")
    return int(value)


# --------------------------------------------------------------------------------------------- server
def _ignore(*_args: Any) -> None:
    pass


@dataclass
class HttpHooks:
    """How the server tells its service what happened: ``count(name)`` for counters, ``report(reason, exc)``
    for refusals (the service logs and counts them, e.g. ``ServiceRuntime.report``)."""

    count: Callable[[str], Any] = field(default=_ignore)
    report: Callable[[str, BaseException], Any] = field(default=_ignore)


class ViewerHTTPServer(ThreadingHTTPServer):
    """A thread per connection, at most ``policy.max_connections`` at once (one more is answered 503)."""

    daemon_threads = True

    def __init__(self, address: tuple[str, int], handler: type[BaseHTTPRequestHandler], policy: HttpPolicy,
                 hooks: HttpHooks) -> None:
        self.policy = policy
        self.hooks = hooks
        self._slots = threading.BoundedSemaphore(policy.max_connections)
        super().__init__(address, handler)

    def process_request(self, request: Any, client_address: Any) -> None:
        if not self._slots.acquire(blocking=False):
            self.hooks.report("http_busy", InputError(
                f"connection from {client_address[0]} refused: {self.policy.max_connections} connections "
                "already open (--max-connections)"))
            try:
                request.setblocking(False)  # never wait on a client here: this is the accepting thread
                request.send(BUSY_REPLY)
            except OSError:
                pass
            self.shutdown_request(request)
            return
        try:
            super().process_request(request, client_address)
        except BaseException:
            self._slots.release()  # no thread started to release it
            raise

    def process_request_thread(self, request: Any, client_address: Any) -> None:
        try:
            super().process_request_thread(request, client_address)
        finally:
            self._slots.release()

    def handle_error(self, request: Any, client_address: Any) -> None:
        """A connection that failed outside a request (e.g. reset by the client): counted, no traceback."""
        self.hooks.count("http_reset")


def make_handler(state: ViewerState, map_png: bytes | None) -> type[BaseHTTPRequestHandler]:
    """The request handler class serving the page, its static files and the API over ``state``."""

    class Handler(BaseHTTPRequestHandler):
        server: ViewerHTTPServer
        server_version = "pdnav-viewer"

        def setup(self) -> None:
            self.timeout = self.server.policy.idle_timeout  # the socket timeout of every read and write
            super().setup()

        def log_message(self, fmt: str, *args: Any) -> None:  # requests are counted, not logged
            pass

        def log_error(self, fmt: str, *args: Any) -> None:
            """The stdlib's own refusals (``send_error``) and its idle timeout, counted."""
            if fmt.startswith("Request timed out"):
                self.server.hooks.count("http_idle_closed")
            else:
                self.server.hooks.report("http_request", InputError(f"{self.client_address[0]}: {fmt % args}"))

        def _send(self, status: int, body: bytes, ctype: str) -> None:
            self.send_response(status)
            self.send_header("Content-Type", ctype)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            self.wfile.write(body)

        def do_GET(self) -> None:  # noqa: N802 (http.server's naming)
            hooks = self.server.hooks
            hooks.count("served")
            try:
                self._route()
            except Refused as exc:
                hooks.report(exc.reason, exc)
                self._send(exc.status, f"{exc}\n".encode(), "text/plain; charset=utf-8")
            except ConnectionError:
                hooks.count("http_reset")  # the page went away mid-response
            except Exception as exc:  # a bug: answer 500 and keep serving
                hooks.report("http_internal", exc)
                self._send(HTTPStatus.INTERNAL_SERVER_ERROR, b"internal error\n", "text/plain")

        def _route(self) -> None:
            host = self.headers.get("Host")
            if not self.server.policy.host_allowed(host):
                raise Refused(HTTPStatus.FORBIDDEN, "http_host", f"Host {host!r} is not a name this viewer answers "
                                                                 "to (see --allow-host)")
            try:
                url = urlsplit(self.path)
            except ValueError as exc:
                raise Refused(HTTPStatus.BAD_REQUEST, "http_query", f"malformed request target: {exc}") from None
            path, query = url.path, url.query
            if path.startswith("/api/frame/"):
                seq = parse_seq(parse_query(query, ("seq",)).get("seq"))
                data = state.frame_bytes(path[len("/api/frame/"):], seq)
                if data is None:
                    self._send(HTTPStatus.NOT_FOUND, b"frame not held", "text/plain")
                else:
                    self._send(HTTPStatus.OK, data, "image/jpeg")
                return
            parse_query(query, ())
            if path in ("/", "/index.html"):
                self._static("index.html")
            elif path.startswith("/static/"):
                self._static(path[len("/static/"):])
            elif path == "/api/state":
                self._send(HTTPStatus.OK, json.dumps(state.snapshot()).encode(), "application/json")
            elif path == "/api/map.png" and map_png is not None:
                self._send(HTTPStatus.OK, map_png, "image/png")
            else:
                self._send(HTTPStatus.NOT_FOUND, b"not found", "text/plain")

        def _static(self, name: str) -> None:
            target = (STATIC_DIR / name).resolve()
            if target.parent != STATIC_DIR.resolve() or target.suffix not in STATIC_TYPES or not target.is_file():
                self._send(HTTPStatus.NOT_FOUND, b"not found", "text/plain")
                return
            self._send(HTTPStatus.OK, target.read_bytes(), STATIC_TYPES[target.suffix])

    return Handler


def start_http(state: ViewerState, host: str, port: int, map_png: bytes | None, policy: HttpPolicy | None = None,
               hooks: HttpHooks | None = None) -> ViewerHTTPServer:
    """Start the HTTP server on a daemon thread (``policy`` default: ``HttpPolicy.for_bind(host)``);
    ConfigError naming the address when it cannot bind."""
    policy = policy or HttpPolicy.for_bind(host)
    try:
        server = ViewerHTTPServer((host, port), make_handler(state, map_png), policy, hooks or HttpHooks())
    except OSError as exc:
        raise ConfigError(f"viewer cannot listen on {host}:{port}: {exc}") from None
    threading.Thread(target=server.serve_forever, name="viewer:http", daemon=True).start()
    return server
