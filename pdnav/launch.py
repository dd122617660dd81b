"""Starts a local pipeline: a Zenoh router inside this process and services as separate processes.

Used by ``pdnav run``, ``pdnav bench pipeline`` and the tests. Each service is ``python -m pdnav.launch
<launcher pid> serve <service> ...`` in its own process (a fresh interpreter, so no Zenoh state is
inherited), connected in client mode to the router on ``tcp/127.0.0.1:<port>``; its log goes to
``<log_dir>/<name>.log``.

Services die with the launcher however it dies (kill -9, a crash, the OOM killer): each child runs a
parent watchdog (:func:`watch_parent`) that stops it once its parent process is gone. Chosen over Linux's
PR_SET_PDEATHSIG because that signal fires when the *thread* that started the child ends, so a Launcher
used from a short-lived thread would kill its own services, and it exists on Linux only; ``getppid()``
belongs to the process and is portable, and the watchdog stops the service with SIGTERM, so it shuts down
cleanly (final stats, a recorder closes its file) before a hard exit after :data:`EXIT_GRACE_S`.
"""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from pdnav_core.errors import PdnavError
from pdnav_core.schema import Keys
from services.common import free_port, open_router, token_exists

PARENT_POLL_S = 0.25
"""How often a service started by a Launcher checks that the launcher is still its parent."""
EXIT_GRACE_S = 5.0
"""Seconds a service whose launcher died gets to shut down cleanly after SIGTERM before it exits hard."""


class Launcher:
    """A router in this process plus named service processes; use as a context manager."""

    def __init__(self, log_dir: str | Path, site: str = "default", port: int | None = None) -> None:
        self.port = port or free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.keys = Keys(site=site)
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.session = open_router(self.endpoint)
        self.procs: dict[str, subprocess.Popen] = {}
        self.services: dict[str, str] = {}

    def __enter__(self) -> Launcher:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def command(self, service: str, name: str, args: list[str]) -> list[str]:
        """The command line of one service instance connected to this router."""
        return [sys.executable, "-m", "pdnav.launch", str(os.getpid()), "serve", service, *args,
                "--zenoh-mode", "client", "--connect", self.endpoint, "--site", self.keys.site, "--instance", name]

    def start(self, service: str, args: list[str], name: str | None = None,
              env: dict[str, str] | None = None) -> subprocess.Popen:
        """Start ``pdnav serve <service> <args>`` as process ``name`` (default: the service name)."""
        name = name or service
        if name in self.procs and self.procs[name].poll() is None:
            raise PdnavError(f"service {name} is already running")
        log = open(self.log_dir / f"{name}.log", "ab")
        proc = subprocess.Popen(self.command(service, name, args), stdout=log, stderr=subprocess.STDOUT,
                                env={**os.environ, **(env or {})})
        log.close()
        self.procs[name] = proc
        self.services[name] = service
        return proc

    def wait_alive(self, names: list[str], timeout: float = 60.0) -> None:
        """Block until each named instance's liveliness token is visible; PdnavError naming the missing."""
        deadline = time.time() + timeout
        missing = set(names)
        while missing:
            for name in list(missing):
                proc = self.procs.get(name)
                if proc is not None and proc.poll() is not None:
                    raise PdnavError(f"service {name} exited with status {proc.returncode}; see "
                                     f"{self.log_dir / (name + '.log')}")
                if token_exists(self.session, self.keys.alive(self.services.get(name, name), name), 0.5):
                    missing.discard(name)
            if missing and time.time() > deadline:
                raise PdnavError(f"services not alive after {timeout:.0f} s: {sorted(missing)}; logs in {self.log_dir}")
            if missing:
                time.sleep(0.1)

    def stop(self, name: str, sig: int = signal.SIGTERM, timeout: float = 10.0) -> int | None:
        """Send ``sig`` to instance ``name`` and wait for it; returns its exit status."""
        proc = self.procs[name]
        if proc.poll() is None:
            proc.send_signal(sig)
            try:
                proc.wait(timeout)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        return proc.returncode

    def close(self) -> None:
        """Stop every service (SIGTERM, then SIGKILL after 10 s) and close the router."""
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        for name in self.procs:
            self.stop(name)
        self.session.close()


# ------------------------------------------------------------------------------------------ child side
def watch_parent(parent: int, poll: float = PARENT_POLL_S, grace: float = EXIT_GRACE_S) -> threading.Thread:
    """Start a daemon thread that sends SIGTERM to this process once ``parent`` is no longer its parent
    (it died: the child was re-parented), then exits hard with status 1 if still alive ``grace`` s later."""

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(poll)
        logging.getLogger("pdnav.launch").warning("launcher (pid %d) is gone: stopping", parent)
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(grace)
        os._exit(1)

    thread = threading.Thread(target=watch, name="parent-watchdog", daemon=True)
    thread.start()
    return thread


def child_main(argv: list[str]) -> int:
    """``python -m pdnav.launch PARENT_PID ARGS...``: ``pdnav ARGS...`` that dies with process PARENT_PID."""
    parent = int(argv[0])
    if os.getppid() != parent:
        return 1  # the launcher died before this process got going
    watch_parent(parent)
    from pdnav.cli.main import main

    return main(argv[1:])


if __name__ == "__main__":
    sys.exit(child_main(sys.argv[1:]))
