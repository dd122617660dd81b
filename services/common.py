"""What every pdnav service shares: Zenoh configuration and session, the key layout, stats, liveliness,
frame consumers (latest-wins) and control consumers (reliable), error counting, graceful stop.

A service's liveliness token (``alive/<service>/<instance>``) is declared when it starts running, after it
declared every consumer: once a client sees it alive, a message it publishes is received.

Zenoh configuration, lowest to highest precedence:
  1. a JSON5 file: ``--zenoh-config PATH`` or the ``ZENOH_CONFIG`` environment variable;
  2. the environment: ``PDNAV_ZENOH_MODE`` (peer|client|router), ``PDNAV_ZENOH_CONNECT`` and
     ``PDNAV_ZENOH_LISTEN`` (comma-separated endpoints such as ``tcp/10.0.0.2:7447``);
  3. the options ``--zenoh-mode``, ``--connect``, ``--listen`` (repeatable) of ZenohOptions.
Multicast scouting is OFF unless the file sets ``scouting.multicast.enabled`` (or ``PDNAV_ZENOH_MULTICAST=1``):
services find each other through explicit endpoints, so test runs and sites never see each other by accident.
"""

from __future__ import annotations

import json
import logging
import os
import re
import signal
import socket
import threading
import time
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import json5
import numpy as np

from pdnav_core.errors import ConfigError, DataNotFoundError, PdnavError
from pdnav_core.schema import Keys, SchemaError, ServiceStats
from services.config import option

ENV_CONFIG = "ZENOH_CONFIG"
ENV_MODE = "PDNAV_ZENOH_MODE"
ENV_CONNECT = "PDNAV_ZENOH_CONNECT"
ENV_LISTEN = "PDNAV_ZENOH_LISTEN"
ENV_MULTICAST = "PDNAV_ZENOH_MULTICAST"
ENV_SITE = "PDNAV_SITE"
ENV_PREFIX = "PDNAV_PREFIX"
MODES = ("peer", "client", "router")
STATS_PERIOD_S = 1.0
CLOSE_JOIN_S = 3.0
"""Time all of a service's threads get, together, to finish at shutdown (a launcher waits 10 s for the exit)."""
LOG_EVERY = 100
"""After the first 10 errors of a kind, only every LOG_EVERY-th one is logged (all are counted)."""
COUNTER_MAX = 2**63 - 1
"""Stats counters saturate here (int64's largest value), so stats always encode, for int64 readers too."""
LATENCY_MAX_S = 1e9
"""Latency samples are clipped to +-this (s), so that a wild capture stamp cannot make a percentile infinite."""

log = logging.getLogger("pdnav.services")


# ---------------------------------------------------------------------------------------- configuration
def _split(value: str | None) -> list[str]:
    return [v.strip() for v in (value or "").split(",") if v.strip()]


def zenoh_config_dict(
    path: str | Path | None = None,
    mode: str | None = None,
    connect: list[str] | None = None,
    listen: list[str] | None = None,
    env: dict[str, str] | None = None,
) -> dict[str, Any]:
    """The Zenoh configuration as a plain dict: file, then environment, then explicit arguments (see module doc)."""
    env = dict(os.environ) if env is None else env
    cfg: dict[str, Any] = {}
    path = path or env.get(ENV_CONFIG)
    if path:
        p = Path(path)
        if not p.is_file():
            raise DataNotFoundError(f"Zenoh config file not found: {p}")
        try:
            cfg = json5.loads(p.read_text(encoding="utf-8"))
        except ValueError as exc:
            raise ConfigError(f"{p}: not valid JSON5: {exc}") from None
        if not isinstance(cfg, dict):
            raise ConfigError(f"{p}: expected a JSON5 object at top level")
    mode = mode or env.get(ENV_MODE) or cfg.get("mode") or "peer"
    if mode not in MODES:
        raise ConfigError(f"Zenoh mode must be one of {MODES}, got {mode!r}")
    cfg["mode"] = mode
    for name, explicit, var in (("connect", connect, ENV_CONNECT), ("listen", listen, ENV_LISTEN)):
        endpoints = list(explicit or []) or _split(env.get(var))
        if endpoints:
            cfg.setdefault(name, {})["endpoints"] = endpoints
    multicast = cfg.setdefault("scouting", {}).setdefault("multicast", {})
    if ENV_MULTICAST in env:
        multicast["enabled"] = env[ENV_MULTICAST].lower() in ("1", "true", "yes")
    multicast.setdefault("enabled", False)
    return cfg


def open_session(cfg: dict[str, Any]) -> Any:
    """Open a Zenoh session from a config dict (ConfigError naming the reason when Zenoh refuses it)."""
    import zenoh

    try:
        return zenoh.open(zenoh.Config.from_json5(json.dumps(cfg)))
    except zenoh.ZError as exc:
        raise ConfigError(f"cannot open Zenoh session ({cfg.get('mode')}): {exc}") from None


def free_port() -> int:
    """A TCP port on 127.0.0.1 that is free right now (for test routers and the embedded demo)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def open_router(endpoint: str) -> Any:
    """A Zenoh router inside this process, listening on ``endpoint`` (no zenohd needed; multicast off)."""
    return open_session(zenoh_config_dict(mode="router", listen=[endpoint], env={}))


def token_exists(session: Any, key: str, timeout: float = 1.0) -> bool:
    """Whether some liveliness token matches ``key`` (a liveliness query, waiting up to ``timeout`` s)."""
    return any(reply.ok is not None for reply in session.liveliness().get(key, timeout=timeout))


def lower_priority(service: str, nice: int) -> None:
    """Lower this process's CPU priority by ``nice`` (an observer's ``--nice``: on a busy machine the pipeline goes
    first); ConfigError when the system refuses (a negative increment needs privileges)."""
    if nice:
        try:
            os.nice(nice)
        except OSError as exc:
            raise ConfigError(f"{service} --nice {nice}: {exc}") from None


def default_instance() -> str:
    """``<hostname>-<pid>``, restricted to key-safe characters."""
    return re.sub(r"[^A-Za-z0-9_.\-]", "_", f"{socket.gethostname()}-{os.getpid()}")


@dataclass
class ZenohOptions:
    """How a service reaches Zenoh and names its keys. The Zenoh settings are taken from a JSON5 file, then the
    environment, then these options; multicast scouting is off unless the file or $PDNAV_ZENOH_MULTICAST turns
    it on."""

    zenoh_config: str | None = option(help=f"Zenoh JSON5 config file, from ${ENV_CONFIG}", metavar="PATH",
                                      factory=lambda: os.environ.get(ENV_CONFIG))
    zenoh_mode: str | None = option(help=f"Zenoh mode, from ${ENV_MODE}; unset: the file's, else peer",
                                    choices=MODES, factory=lambda: os.environ.get(ENV_MODE))
    connect: tuple[str, ...] = option(help=f"endpoint to connect to, e.g. tcp/127.0.0.1:7447; repeatable; from "
                                           f"${ENV_CONNECT} (comma-separated)", metavar="ENDPOINT",
                                      factory=lambda: tuple(_split(os.environ.get(ENV_CONNECT))))
    listen: tuple[str, ...] = option(help=f"endpoint to listen on; repeatable; from ${ENV_LISTEN} (comma-separated)",
                                     metavar="ENDPOINT", factory=lambda: tuple(_split(os.environ.get(ENV_LISTEN))))
    site: str = option(help=f"site name, the second key level, from ${ENV_SITE}",
                       factory=lambda: os.environ.get(ENV_SITE, "default"))
    prefix: str = option(help=f"key prefix, from ${ENV_PREFIX}", factory=lambda: os.environ.get(ENV_PREFIX, "pdnav"))
    instance: str = option(help="instance id in stats/liveliness keys: <host>-<pid>", factory=default_instance)

    def session_config(self) -> dict[str, Any]:
        """The Zenoh configuration these options give (zenoh_config_dict)."""
        return zenoh_config_dict(self.zenoh_config, self.zenoh_mode, list(self.connect), list(self.listen))


@dataclass
class WaitOptions:
    """Services that must be running (a liveliness token of each present) before the first message goes out."""

    wait_for: str | None = option(None, "comma-separated services, e.g. proposal,verifier,tracker",
                                  metavar="SERVICES")
    wait_timeout: float = option(60.0, "seconds to wait for --wait-for")

    def wait(self, rt: ServiceRuntime) -> None:
        """Block until a liveliness token of every --wait-for service exists (ConfigError after --wait-timeout)."""
        deadline = time.time() + self.wait_timeout
        missing = {s for s in (self.wait_for or "").split(",") if s}
        while missing and not rt.stop.is_set():
            missing = {s for s in missing if not token_exists(rt.session, rt.keys.alive(s, "*"))}
            if missing and time.time() > deadline:
                raise ConfigError(f"{rt.service}: services not alive after {self.wait_timeout:.0f} s: "
                                  f"{sorted(missing)}")
            if missing:
                time.sleep(0.2)


# -------------------------------------------------------------------------------------------------- stats
def saturate(n: int) -> int:
    """``n`` bounded to the range a stats counter may hold, 0..COUNTER_MAX."""
    return min(max(int(n), 0), COUNTER_MAX)


class Stats:
    """Thread-safe counters, per-stage latencies (of the current period) and error counts of one service.

    Counters saturate at COUNTER_MAX and latencies are clipped to LATENCY_MAX_S (NaN is ignored), so a
    snapshot always encodes whatever the input was."""

    COUNTERS = ("received", "processed", "published", "dropped", "errors")

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.counters: dict[str, int] = {name: 0 for name in self.COUNTERS}
        self.errors: dict[str, int] = defaultdict(int)
        self._latency: dict[str, list[float]] = defaultdict(list)
        self._last_counters = dict(self.counters)
        self._last_time = time.time()
        self.started = self._last_time

    def count(self, name: str, n: int = 1) -> None:
        with self._lock:
            self.counters[name] = saturate(self.counters.get(name, 0) + n)

    def set_totals(self, totals: dict[str, int]) -> None:
        """Set counters from running totals kept elsewhere (e.g. a reorder buffer's drops); never lowers one."""
        with self._lock:
            for name, total in totals.items():
                self.counters[name] = saturate(max(self.counters.get(name, 0), total))

    def latency(self, stage: str, seconds: float) -> None:
        if seconds == seconds:  # not NaN
            with self._lock:
                self._latency[stage].append(min(max(seconds, -LATENCY_MAX_S), LATENCY_MAX_S))

    def error(self, kind: str) -> int:
        """Count one error of ``kind``; returns how many of that kind so far."""
        with self._lock:
            self.counters["errors"] = saturate(self.counters["errors"] + 1)
            self.errors[kind] = saturate(self.errors[kind] + 1)
            return self.errors[kind]

    def snapshot(self, service: str, instance: str) -> ServiceStats:
        """Stats of the period since the last snapshot (rates, latency percentiles) plus totals."""
        with self._lock:
            now = time.time()
            dt = max(now - self._last_time, 1e-6)
            rates = {k: (v - self._last_counters.get(k, 0)) / dt for k, v in self.counters.items()}
            latency = {
                stage: {
                    "p50": float(np.percentile(v, 50) * 1e3),
                    "p99": float(np.percentile(v, 99) * 1e3),
                    "mean": float(np.mean(v) * 1e3),
                    "n": float(len(v)),
                }
                for stage, v in self._latency.items()
                if v
            }
            self._latency.clear()
            self._last_counters = dict(self.counters)
            self._last_time = now
            return ServiceStats(service, instance, now, now - self.started, dict(self.counters), rates, latency,
                                dict(self.errors))


# ------------------------------------------------------------------------------------------------ runtime
class ServiceRuntime:
    """One running service instance: session, keys, stats publishing, liveliness token, consumers, stop.

    Declare the consumers (``consume``, ``watch_alive``), then ``run``: it declares the liveliness token, so
    "alive" means ready.

    Consumers run each on their own thread; a handler that raises a PdnavError (bad input) has it logged
    and counted under its kind, any other exception is logged with its traceback and counted as
    ``internal``; the service keeps going either way."""

    def __init__(self, service: str, zenoh: ZenohOptions) -> None:
        self.service = service
        self.instance = zenoh.instance
        self.keys = Keys(site=zenoh.site, prefix=zenoh.prefix)
        self.stats = Stats()
        self.stop = threading.Event()
        self.log = logging.getLogger(f"pdnav.{service}")
        cfg = zenoh.session_config()
        self.session = open_session(cfg)
        self._subscribers: list[Any] = []
        self._threads: list[threading.Thread] = []
        self._token: Any = None
        self._stats_pub = self.session.declare_publisher(self.keys.stats(service, self.instance))
        self.log.info("%s %s up (zenoh %s, keys under %s)", service, self.instance, cfg["mode"], self.keys.root)

    # -- publishing
    def data_publisher(self, key: str) -> Any:
        """Publisher for frames and derived data: BLOCK (never silently dropped at the sender), express."""
        import zenoh

        return self.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK, express=True)

    def control_publisher(self, key: str) -> Any:
        """Publisher for control messages (pose, goal, plan): reliable, BLOCK, interactive priority."""
        import zenoh

        return self.session.declare_publisher(
            key, congestion_control=zenoh.CongestionControl.BLOCK, reliability=zenoh.Reliability.RELIABLE,
            priority=zenoh.Priority.INTERACTIVE_HIGH,
        )

    # -- consuming
    def consume(self, key: str, handle: Callable[[str, bytes], None], latest: int | None = None,
                fifo: int = 256) -> None:
        """Call ``handle(key, payload)`` on a thread for every sample on ``key``.

        ``latest=n`` keeps only the newest n samples (a RingChannel: latest-wins for frames, the drops
        show up as sequence gaps downstream); otherwise a FifoChannel of ``fifo`` samples (reliable
        control messages: Zenoh holds back rather than dropping)."""
        import zenoh

        channel = zenoh.handlers.RingChannel(latest) if latest else zenoh.handlers.FifoChannel(fifo)
        sub = self.session.declare_subscriber(key, channel)
        self._subscribers.append(sub)
        thread = threading.Thread(target=self._loop, args=(sub, handle), name=f"{self.service}:{key}", daemon=True)
        self._threads.append(thread)
        thread.start()

    def watch_alive(self, key: str, on_token: Callable[[Any], None]) -> None:
        """Call ``on_token(sample)`` on a Zenoh thread for every liveliness token matching ``key`` that is
        present now (history) or appears or goes later (``sample.kind``); keep it to bookkeeping."""
        self._subscribers.append(self.session.liveliness().declare_subscriber(key, on_token, history=True))

    def _loop(self, sub: Any, handle: Callable[[str, bytes], None]) -> None:
        import zenoh

        while not self.stop.is_set():
            try:
                sample = sub.handler.recv()
            except zenoh.ZError:
                return  # subscriber undeclared: shutting down
            self.stats.count("received")
            self.guarded(handle, str(sample.key_expr), sample.payload.to_bytes())

    def guarded(self, fn: Callable[..., None], *args: Any) -> None:
        """Run ``fn(*args)``; log and count any error, never raise."""
        try:
            fn(*args)
        except SchemaError as exc:
            self.report(exc.reason, exc)  # "schema", or the bound a LimitError names
        except PdnavError as exc:
            self.report(type(exc).__name__, exc)
        except Exception as exc:  # a bug: keep serving, but say so loudly
            n = self.stats.error("internal")
            if n <= 10 or n % LOG_EVERY == 0:
                self.log.exception("internal error #%d: %s", n, exc)

    def report(self, kind: str, exc: BaseException) -> None:
        """Count an error of ``kind`` and log it (rate-limited)."""
        n = self.stats.error(kind)
        if n <= 10 or n % LOG_EVERY == 0:
            self.log.warning("%s error #%d: %s", kind, n, exc)

    # -- lifecycle
    def every(self, period: float, fn: Callable[[], None], name: str) -> None:
        """Call ``fn`` every ``period`` seconds on a thread until stopped (errors counted like handlers)."""

        def loop() -> None:
            while not self.stop.wait(period):
                self.guarded(fn)

        thread = threading.Thread(target=loop, name=f"{self.service}:{name}", daemon=True)
        self._threads.append(thread)
        thread.start()

    def count_cpu(self, period: float = 0.5) -> None:
        """Count this process's CPU time (all threads) from now on as the ``cpu_ms`` counter, every ``period`` s
        (what an observer such as the viewer costs the machine; ``pdnav bench pipeline`` reads it)."""
        cpu = {"start": time.process_time(), "counted": 0}

        def count() -> None:
            total = int((time.process_time() - cpu["start"]) * 1e3)
            self.stats.count("cpu_ms", total - cpu["counted"])
            cpu["counted"] = total

        self.every(period, count, "cpu")

    def publish_stats(self) -> ServiceStats:
        snap = self.stats.snapshot(self.service, self.instance)
        self._stats_pub.put(snap.encode())
        return snap

    def run(self, until: Callable[[], bool] | None = None, poll: float = 0.05) -> int:
        """Publish stats every second until SIGTERM/SIGINT (or ``until()`` is true), then shut down cleanly.

        ``until`` is called every ``poll`` seconds (continuously with ``poll=0``: it paces itself). The
        liveliness token is declared first: every consumer is declared by now, so "alive" means ready."""
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGTERM, signal.SIGINT):
                signal.signal(sig, lambda *_: self.stop.set())
        self._token = self.session.liveliness().declare_token(self.keys.alive(self.service, self.instance))
        self.every(STATS_PERIOD_S, self.publish_stats, "stats")
        try:
            while not self.stop.is_set():
                if until is not None and until():
                    break
                if poll:
                    self.stop.wait(poll)
        finally:
            self.close()
        return 0

    def close(self) -> None:
        """Undeclare subscribers first (unblocks the consumer threads), then the token (if running), then the
        session."""
        self.stop.set()
        for sub in self._subscribers:
            sub.undeclare()
        deadline = time.monotonic() + CLOSE_JOIN_S
        for thread in self._threads:
            if thread is not threading.current_thread():
                thread.join(timeout=max(deadline - time.monotonic(), 0.0))
                if thread.is_alive():  # a daemon thread: it ends with the process, but say which one hung
                    self.log.warning("%s %s: thread %s still busy at shutdown", self.service, self.instance,
                                     thread.name)
        try:
            self.publish_stats()
        finally:
            if self._token is not None:
                self._token.undeclare()
            self.session.close()
        self.log.info("%s %s stopped: %s errors=%s", self.service, self.instance, self.stats.counters,
                      dict(self.stats.errors))
