"""Process lifecycle (issue 11 item 6): services started by ``pdnav run`` die with it however it dies, ingest
exits non-zero when its source cannot be opened, and a live stream that drops is reopened with backoff,
counted, until frames flow again (or it gives up after N tries, exiting non-zero)."""

from __future__ import annotations

import http.server
import itertools
import os
import signal
import socket
import socketserver
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Iterator

import numpy as np
import pytest

from helpers import wait_until
from pdnav_core.errors import DataNotFoundError
from pdnav_core.io.live import SOURCE_LOST, SOURCE_OPEN, Backoff, SourceGaveUp, reconnecting
from pdnav_core.schema import Frame
from services.common import free_port
from pdnav.launch import Launcher
from pdnav.probe import Probe

REPO = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------------------------ the pure loop
class FakeSource:
    """A source factory scripted per attempt: a list of frames (then the stream ends), or an exception."""

    def __init__(self, attempts: list[list[int] | Exception]) -> None:
        self.attempts = list(attempts)
        self.opened = 0
        self.reports: list[tuple[str, str]] = []
        self.waits: list[float] = []
        self.retries = 0

    def open(self) -> Iterator[int]:
        self.opened += 1
        script = self.attempts.pop(0) if self.attempts else DataNotFoundError("camera unplugged")
        if isinstance(script, Exception):
            raise script
        return iter(script)

    def frames(self, max_tries: int = 0, stop_after: int = 10**9) -> Iterator[int]:
        def wait(delay: float) -> bool:
            self.waits.append(delay)
            return len(self.waits) >= stop_after

        def retrying(_delay: float) -> None:
            self.retries += 1

        return reconnecting(self.open, "source cam", wait, lambda kind, exc: self.reports.append((kind, str(exc))),
                            retrying, Backoff(0.5, 2.0, 3.0), max_tries)


def test_backoff_doubles_and_is_capped() -> None:
    policy = Backoff(0.5, 2.0, 3.0)
    assert [policy.delay(n) for n in range(6)] == [0.5, 1.0, 2.0, 3.0, 3.0, 3.0]
    assert Backoff(1.0, 1e10, 5.0).delay(10**6) == 5.0  # no overflow on a long outage
    with pytest.raises(Exception, match="initial > 0"):
        Backoff(0.0)


def test_stream_that_drops_and_fails_to_reopen_comes_back() -> None:
    """Frames, a drop, two failed reopens, frames again: every frame comes out, each failure is reported by
    reason, the backoff grows over the failed attempts and starts over once frames flowed again."""
    src = FakeSource([[0, 1, 2], DataNotFoundError("refused"), DataNotFoundError("refused"), [10, 11], [20]])
    got = list(itertools.islice(src.frames(), 6))
    assert got == [0, 1, 2, 10, 11, 20]
    assert [kind for kind, _ in src.reports] == [SOURCE_LOST, SOURCE_OPEN, SOURCE_OPEN, SOURCE_LOST]
    assert "refused" in src.reports[1][1] and "ended" in src.reports[0][1]
    assert src.waits == [0.5, 0.5, 1.0, 0.5] and src.retries == 4


def test_gives_up_after_n_consecutive_failed_attempts() -> None:
    """Three tries: three failed opens (a source that opens but delivers nothing counts as failed), then an
    error naming the source and the last reason; the tries already made before a success do not count."""
    src = FakeSource([[1], DataNotFoundError("refused"), [], DataNotFoundError("no route")])
    with pytest.raises(SourceGaveUp, match=r"source cam: gave up after 3 failed attempt\(s\).*no route"):
        list(src.frames(max_tries=3))
    assert src.opened == 4 and src.waits == [0.5, 0.5, 1.0]
    assert [kind for kind, _ in src.reports] == [SOURCE_LOST, SOURCE_OPEN, SOURCE_OPEN, SOURCE_OPEN]


def test_stop_while_waiting_ends_the_frames() -> None:
    src = FakeSource([DataNotFoundError("refused")] * 5)
    assert list(src.frames(stop_after=2)) == []
    assert src.opened == 2


# ------------------------------------------------------------------------------ ingest as a process
def _ingest(args: list[str]) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "pdnav.cli.main", "serve", "ingest", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=60, cwd=REPO)


def test_unopenable_files_exit_nonzero_naming_the_file(tmp_path: Path) -> None:
    import cv2

    empty = tmp_path / "empty.avi"  # a valid container without a single frame
    cv2.VideoWriter(str(empty), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (64, 48)).release()
    garbage = tmp_path / "garbage.mp4"
    garbage.write_bytes(b"not a video" * 100)
    (tmp_path / "no_images").mkdir()
    cases = {empty: "no decodable frames", garbage: "cannot open video", tmp_path / "missing.mp4": "not found",
             tmp_path / "no_images": "no images"}
    for path, reason in cases.items():
        proc = _ingest([str(path), "--pace", "max"])
        assert proc.returncode == 2, (path, proc.returncode, proc.stderr[-2000:])
        assert reason in proc.stderr and str(path) in proc.stderr, proc.stderr[-2000:]


class MjpegServer:
    """A local HTTP MJPEG camera: the first connection sends ``first`` dark frames and hangs up, the next
    ``refusals`` connections get 503, later ones send bright frames until closed."""

    def __init__(self, first: int = 8, refusals: int = 2, fps: float = 30.0) -> None:
        import cv2

        self.jpeg = {v: cv2.imencode(".jpg", np.full((48, 64, 3), v, np.uint8))[1].tobytes() for v in (30, 220)}
        self.connections = 0
        self.closed = threading.Event()
        server = self

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_GET(self) -> None:
                server.connections += 1
                n = server.connections
                if 1 < n <= 1 + refusals:
                    self.send_error(503)
                    return
                self.send_response(200)
                self.send_header("Content-Type", "multipart/x-mixed-replace; boundary=frame")
                self.end_headers()
                jpeg = server.jpeg[30 if n == 1 else 220]
                for _ in range(first) if n == 1 else itertools.count():
                    if server.closed.is_set():
                        return
                    self.wfile.write(b"--frame\r\nContent-Type: image/jpeg\r\nContent-Length: %d\r\n\r\n"
                                     % len(jpeg) + jpeg + b"\r\n")
                    self.wfile.flush()
                    time.sleep(1 / fps)

            def log_message(self, *_args: object) -> None:
                pass

        self.httpd = socketserver.ThreadingTCPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/stream.mjpg"
        threading.Thread(target=self.httpd.serve_forever, daemon=True).start()

    def close(self) -> None:
        self.closed.set()
        self.httpd.shutdown()
        self.httpd.server_close()


def _ingest_stats(probe: Probe, group: str, name: str) -> int:
    with probe.lock:
        return sum(int(getattr(s, group).get(name, 0)) for (svc, _), s in probe.stats.items() if svc == "ingest")


def test_http_stream_that_drops_is_reopened_and_frames_flow_again(tmp_path: Path) -> None:
    server = MjpegServer(first=8, refusals=2)
    site = f"life{os.getpid()}"
    frames: list[Frame] = []
    try:
        with Launcher(tmp_path / "logs", site=site) as launcher:
            launcher.session.declare_subscriber(launcher.keys.cam("live", "frame"),
                                                lambda s: frames.append(Frame.decode(s.payload.to_bytes())))
            probe = Probe(launcher.endpoint, site)
            try:
                launcher.start("ingest", [server.url, "--camera", "live", "--pace", "max",
                                          "--reconnect-delay", "0.2"])

                def bright() -> int:
                    return sum(1 for f in frames if f.rgb().mean() > 128)

                assert wait_until(lambda: bright() >= 10 and _ingest_stats(probe, "counters", "reconnects") >= 3,
                                  60), ((tmp_path / "logs" / "ingest.log").read_text()[-3000:], len(frames))
                assert launcher.procs["ingest"].poll() is None
                assert _ingest_stats(probe, "errors", "source_lost") == 1
                assert _ingest_stats(probe, "errors", "source_open") == 2
                assert _ingest_stats(probe, "counters", "reconnects") == 3
            finally:
                probe.close()
            assert launcher.stop("ingest") == 0
    finally:
        server.close()
    dark = [f.seq for f in frames if f.rgb().mean() < 128]
    assert dark == list(range(8))  # every frame before the drop
    seqs = [f.seq for f in frames]
    assert seqs == sorted(set(seqs)) and seqs[len(dark)] == 8  # numbering goes on after the reconnect
    assert server.connections == 4


def test_live_source_gives_up_after_n_tries_with_nonzero_exit(tmp_path: Path) -> None:
    """An unreachable stream and a missing camera device: N failed attempts, then exit status 2 and an error
    that names the source (a supervisor that restarts on failure now restarts it)."""
    dead_url = f"http://127.0.0.1:{free_port()}/stream.mjpg"
    with Launcher(tmp_path / "logs", site=f"giveup{os.getpid()}") as launcher:
        for name, source in (("ingest_url", dead_url), ("ingest_dev", "97")):
            launcher.start("ingest", [source, "--camera", name, "--reconnect-tries", "3",
                                      "--reconnect-delay", "0.05"], name)
        for name, source in (("ingest_url", dead_url), ("ingest_dev", "97")):
            assert launcher.procs[name].wait(60) == 2
            log = (tmp_path / "logs" / f"{name}.log").read_text()
            assert f"source {source}: gave up after 3 failed attempt(s)" in log, log[-2000:]
            assert "source_open error #3" in log and "source_open error #4" not in log


# ------------------------------------------------------------------------------------ pdnav run, kill -9
def _children(pid: int) -> dict[int, str]:
    """pid -> command line of the live (non-zombie) processes whose parent is ``pid``."""
    out = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            fields = stat[stat.rindex(")") + 2:].split()
            if int(fields[1]) == pid and fields[0] != "Z":
                out[int(entry.name)] = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except (OSError, ValueError):
            continue  # exited while we looked
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return state[state.rindex(")") + 2] != "Z"  # a zombie has exited; only its exit status is left


def _read(path: Path) -> str:
    return path.read_text() if path.is_file() else ""


def _port_free(port: int) -> bool:
    """Whether a server can listen on 127.0.0.1:``port`` as the viewer does (SO_REUSEADDR, bind, listen)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
            s.listen()
        except OSError:
            return False
    return True


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc to find the child processes")
def test_services_die_with_a_killed_pdnav_run(tmp_path: Path) -> None:
    """kill -9 of ``pdnav run`` while all six services run: every one of them is gone within a few seconds
    and the viewer port is free again for the next run."""
    import cv2

    video = tmp_path / "walk.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (320, 240))
    for i in range(600):
        writer.write(np.full((240, 320, 3), i % 200, np.uint8))
    writer.release()
    port = free_port()
    cmd = [sys.executable, "-m", "pdnav.cli.main", "run", str(video), "--out-dir",
           str(tmp_path / "demo"), "--no-video", "--viewer-port", str(port)]
    run = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    children: dict[int, str] = {}
    try:
        logs = tmp_path / "demo" / "logs"
        playing = wait_until(lambda: "pacing" in _read(logs / "ingest.log"), 180, period=0.5)  # all six up
        assert playing and run.poll() is None, [p.read_text()[-1500:] for p in logs.glob("*.log")]
        children = _children(run.pid)
        names = ("proposal", "verifier", "tracker", "planner", "viewer", "ingest")
        assert sorted(n for n in names for c in children.values() if f"serve {n} " in c) == sorted(names)
        assert wait_until(lambda: not _port_free(port), 30)
        run.send_signal(signal.SIGKILL)
        run.wait(10)
        assert wait_until(lambda: not any(_alive(pid) for pid in children), 10), \
            {pid: cmd for pid, cmd in children.items() if _alive(pid)}
        assert _port_free(port)
        stopped = [p.stem for p in logs.glob("*.log") if "launcher (pid" in p.read_text()]
        assert sorted(stopped) == sorted(["proposal0", "verifier0", "tracker", "planner", "viewer", "ingest"])
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()
        for pid in children or _children(run.pid):
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
