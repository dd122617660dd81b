"""`docker compose up`, for real: docker-compose.yml built and run on a Docker engine, checked from the host.

scripts/docker-engine.sh starts an engine when none answers (as root: Debian's docker.io, compose v2 from PyPI)
and scripts/docker-build.sh builds the image from a local Debian base, since Docker Hub is out of reach here.
Then, from the host: every container runs; the viewer answers on 127.0.0.1; examples/outside_client.py gets
tracks and a plan for its goal; `--scale proposal=2` adds a worker without recreating the others, and the two
split the frames with none proposed twice; `docker kill --signal SIGQUIT` of the verifier is recovered by the
restart policy and tracking resumes; `docker compose down` stops everything with status 0 within 15 s. Everything the
test started goes at the end: the containers and network (a project of its own), the image it built (a tag of
its own), the base image if it made it, in CI the build cache (kept elsewhere for the next run), the engine if
it started it; the host's network settings are checked unchanged. Skipped, with the reason, only where no
engine can be started (not root and none running); in CI, never."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path
from urllib.request import urlopen

import pytest
import zenoh

from conftest import _in_ci
from helpers import wait_until
from pdnav_core.schema import Keys, Proposals, ServiceStats, Tracks
from services.common import free_port

REPO = Path(__file__).resolve().parents[1]
PROJECT = f"pdnavtest{os.getpid()}"
IMAGE = f"pdnav-test:{os.getpid()}"
BASE = "pdnav-base:bookworm"
SITE = "demo"
SERVICES = ("zenoh", "ingest", "proposal", "verifier", "tracker", "planner", "viewer")
IMAGE_LIMIT = 1.2e9
"""bytes: issue 16's target, with CPU torch (README, *Measured results*, has the measured size)."""
DOWN_LIMIT_S = 15.0

pytestmark = pytest.mark.timeout(900)


def _run(cmd: list[str], env: dict[str, str] | None = None, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=timeout)


def _host_network() -> dict[str, str]:
    """What an engine could change on the host: firewall rules, forwarding and bridge sysctls, bridge links."""
    state = {}
    for name in ("net/ipv4/ip_forward", "net/bridge/bridge-nf-call-iptables", "net/bridge/bridge-nf-call-ip6tables"):
        path = Path("/proc/sys") / name
        state[name] = path.read_text().strip() if path.exists() else "absent"
    for tool in ("iptables-save", "ip6tables-save"):
        try:
            out = _run([tool]).stdout
        except FileNotFoundError:
            out = "absent"
        state[tool] = "\n".join(line.split(" [")[0] for line in out.splitlines() if not line.startswith("#"))
    links = _run(["ip", "-o", "link", "show"]).stdout.splitlines()
    state["links"] = "\n".join(sorted(line.split(":")[1].strip() for line in links
                                      if line.split(":")[1].strip().startswith(("docker", "br-"))))
    return state


class Stack:
    """The compose project under test: its environment, and `docker compose` / `docker` commands on it."""

    def __init__(self) -> None:
        self.router_port, self.viewer_port = free_port(), free_port()
        self.env = {**os.environ, "PDNAV_IMAGE": IMAGE, "PDNAV_ROUTER_PORT": str(self.router_port),
                    "PDNAV_VIEWER_PORT": str(self.viewer_port)}

    def compose(self, *args: str, timeout: float = 600) -> subprocess.CompletedProcess:
        return _run(["docker", "compose", "-f", "docker-compose.yml", "-p", PROJECT, *args], self.env, timeout)

    def ids(self, service: str) -> list[str]:
        """Container ids of ``service``, stopped ones included."""
        return self.compose("ps", "-a", "-q", service).stdout.split()

    def state(self, container: str) -> dict:
        return json.loads(_run(["docker", "inspect", "-f", "{{json .State}}", container]).stdout)

    def logs(self) -> str:
        return self.compose("logs", "--no-color", "--tail", "30").stdout[-6000:]


def _check(proc: subprocess.CompletedProcess, what: str) -> str:
    assert proc.returncode == 0, f"{what} failed ({proc.returncode}): {proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc.stdout


@pytest.fixture(scope="module")
def stack():
    """The project built and started with `docker compose up -d`; everything it started is removed after."""
    installed = _run(["bash", "scripts/docker-engine.sh", "install"])  # iptables comes with docker.io
    if installed.returncode == 3 and not _in_ci():
        pytest.skip(f"no Docker engine can be started here: {installed.stderr.strip()}")
    _check(installed, "scripts/docker-engine.sh install")
    network_before = _host_network()
    started = _check(_run(["bash", "scripts/docker-engine.sh", "start"]), "scripts/docker-engine.sh start")
    had_base = _run(["docker", "image", "inspect", BASE]).returncode == 0
    stack = Stack()
    try:
        t0 = time.time()
        _check(_run(["bash", "scripts/docker-build.sh"], stack.env, timeout=1200), "scripts/docker-build.sh")
        print(f"\nimage built in {time.time() - t0:.0f} s")
        _check(stack.compose("up", "-d", "--no-build"), "docker compose up -d")
        yield stack
    finally:
        stack.compose("down", "--remove-orphans", "--timeout", "15")
        _run(["docker", "rmi", IMAGE])
        if not had_base:
            _run(["docker", "rmi", BASE])
        if _in_ci():  # a CI machine starts empty: the build cache (several GB) would serve no later run
            _run(["docker", "builder", "prune", "-af"])
        if started.strip() == "started":
            _check(_run(["bash", "scripts/docker-engine.sh", "stop"]), "scripts/docker-engine.sh stop")
            assert _run(["docker", "info"]).returncode != 0, "the engine this test started still runs"
        assert _host_network() == network_before, "the host's network settings changed"


class Listener:
    """A Zenoh client on the docker host (the router's published loopback port) collecting pdnav messages."""

    def __init__(self, port: int) -> None:
        conf = zenoh.Config()
        conf.insert_json5("mode", '"client"')
        conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
        conf.insert_json5("scouting/multicast/enabled", "false")
        self.keys = Keys(site=SITE)
        self.lock = threading.Lock()
        self.tracks: list[tuple[float, Tracks]] = []
        self.proposals: list[tuple[str, int]] = []
        self.stats: dict[tuple[str, str], ServiceStats] = {}
        self.session = zenoh.open(conf)
        self.subs = [self.session.declare_subscriber(f"{self.keys.root}/{k}", self._on)
                     for k in ("tracks", "cam/*/proposals", "stats/**")]

    def _on(self, sample) -> None:
        key, payload = str(sample.key_expr), sample.payload.to_bytes()
        with self.lock:
            if key == self.keys.tracks:
                self.tracks.append((time.time(), Tracks.decode(payload)))
            elif key.endswith("/proposals"):
                msg = Proposals.decode(payload)
                self.proposals.append((msg.camera, msg.seq))
            elif "/stats/" in key:
                msg = ServiceStats.decode(payload)
                self.stats[(msg.service, msg.instance)] = msg

    def tracked_since(self, t: float) -> bool:
        with self.lock:
            return any(stamp > t and msg.tracks for stamp, msg in self.tracks)

    def close(self) -> None:
        for sub in self.subs:
            sub.undeclare()
        self.session.close()


@pytest.fixture(scope="module")
def listener(stack):
    lis = Listener(stack.router_port)
    yield lis
    lis.close()


def test_image_is_small_and_carries_no_tests(stack):
    size = int(_check(_run(["docker", "image", "inspect", "-f", "{{.Size}}", IMAGE]), "docker image inspect"))
    print(f"\nimage {IMAGE}: {size / 1e9:.2f} GB")
    assert size <= IMAGE_LIMIT, f"image is {size / 1e9:.2f} GB, target {IMAGE_LIMIT / 1e9:.1f} GB"
    listing = _check(_run(["docker", "run", "--rm", "--entrypoint", "sh", IMAGE, "-c",
                           "ls /app; find /opt/pdnav -type d -name tests; ls /opt/pdnav/bin"]), "docker run ls")
    assert listing.split()[:2] == ["deploy", "pdnav_core"], listing  # /app: only what the commands name
    assert "/tests" not in listing and "pip" not in listing.split(), listing


def test_every_container_runs_and_the_viewer_answers(stack, listener):
    assert wait_until(lambda: listener.tracked_since(0.0), 180, 1.0), f"no tracks; logs:\n{stack.logs()}"
    for name in SERVICES:
        ids = stack.ids(name)
        assert len(ids) == 1, f"{name}: {ids}"
        state = stack.state(ids[0])
        assert state["Running"] and not state["Restarting"], f"{name}: {state}"
    base = f"http://127.0.0.1:{stack.viewer_port}"
    with urlopen(f"{base}/", timeout=10) as reply:
        assert b"<html" in reply.read().lower()
    assert wait_until(lambda: _viewer_state(base)["floor"]["plan"] is not None, 30, 1.0), _viewer_state(base)


def _viewer_state(base: str) -> dict:
    with urlopen(f"{base}/api/state", timeout=10) as reply:
        return json.loads(reply.read())


def test_outside_client_gets_tracks_and_a_plan(stack, listener):
    proc = _run([sys.executable, "examples/outside_client.py", "--connect", f"tcp/127.0.0.1:{stack.router_port}",
                 "--site", SITE, "--goal", "8,12", "--timeout", "60"], timeout=120)
    assert proc.returncode == 0, f"{proc.stdout}\n{proc.stderr}"
    result = json.loads(proc.stdout.splitlines()[-1])
    assert result["track_ids"] > 0 and result["plan_for_goal"]["status"] == "ok", result
    assert result["bad_messages"] == 0, result


def test_scale_proposal_splits_frames_without_recreating_the_stack(stack, listener):
    before = {name: stack.ids(name) for name in SERVICES}
    with listener.lock:
        listener.proposals.clear()
        processed_before = {i: s.counters["processed"] for (svc, i), s in listener.stats.items() if svc == "proposal"}
    _check(stack.compose("up", "-d", "--no-build", "--scale", "proposal=2"), "docker compose up --scale proposal=2")
    after = {name: stack.ids(name) for name in SERVICES}
    assert len(after["proposal"]) == 2 and before["proposal"][0] in after["proposal"], after
    assert {n: i for n, i in after.items() if n != "proposal"} == {n: i for n, i in before.items() if n != "proposal"}

    def both_working() -> bool:
        with listener.lock:
            workers = [s for (service, _), s in listener.stats.items() if service == "proposal"]
        return len(workers) == 2 and all(s.counters["processed"] > 20 for s in workers)

    assert wait_until(both_working, 120, 1.0), f"{listener.stats.keys()}; logs:\n{stack.logs()}"
    with listener.lock:
        counts = Counter(listener.proposals)
        split = {i: s.counters["processed"] - processed_before.get(i, 0)
                 for (svc, i), s in listener.stats.items() if svc == "proposal"}
    print(f"\nproposal workers: frames processed since the scale-up {split}, {len(counts)} proposed")
    twice = [seq for seq, n in counts.items() if n > 1]
    assert not twice, f"frames proposed twice: {twice[:10]}"


def test_killed_verifier_is_restarted_and_tracking_resumes(stack, listener):
    """`docker kill --signal SIGQUIT` of the verifier container (a crash that Docker delivers: the service dies
    of the signal, exit 131): the restart policy brings it back and tracks come out again. SIGQUIT, not the
    default SIGKILL: Docker cancels the restart policy for SIGKILL and for the image's STOPSIGNAL."""
    (verifier,) = stack.ids("verifier")
    restarts = _restart_count(verifier)
    _check(_run(["docker", "kill", "--signal", "SIGQUIT", verifier]), "docker kill --signal SIGQUIT")
    killed = time.time()
    assert wait_until(lambda: stack.state(verifier)["Running"] and _restart_count(verifier) > restarts, 60, 0.5), \
        f"not restarted: {stack.state(verifier)}"
    assert wait_until(lambda: listener.tracked_since(killed + 1.0), 90, 0.5), f"no tracks after; {stack.logs()}"
    print(f"\nverifier restarted, tracks again {time.time() - killed:.1f} s after the kill")


def _restart_count(container: str) -> int:
    return int(_run(["docker", "inspect", "-f", "{{.RestartCount}}", container]).stdout.strip() or 0)


def test_compose_down_stops_everything_cleanly(stack):
    ids = [i for name in SERVICES for i in stack.ids(name)]
    # one `docker wait` each: a waiter of several gives up at the first container that `down` removes
    waiters = [subprocess.Popen(["docker", "wait", i], stdout=subprocess.PIPE, text=True) for i in ids]
    time.sleep(1.0)  # every waiter attached
    t0 = time.time()
    down = stack.compose("down", "--timeout", "15")
    took = time.time() - t0
    codes = [w.communicate(timeout=30)[0].strip() for w in waiters]
    print(f"\ndocker compose down: {took:.1f} s, exit codes {codes}")
    _check(down, "docker compose down")
    assert codes == ["0"] * len(ids), f"exit codes {dict(zip(ids, codes))}"
    assert took <= DOWN_LIMIT_S, f"down took {took:.1f} s"
    assert not stack.compose("ps", "-a", "-q").stdout.split()
