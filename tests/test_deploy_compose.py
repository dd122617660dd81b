"""docker-compose.yml and deploy/Dockerfile, without a Docker engine.

The structure is checked (one image built once from deploy/Dockerfile for the router and every service, each
service a client of the router), then the compose file is *run*: every service's command,
with its arguments and environment exactly as written, becomes a local process (``pdnav`` is the image's
entrypoint); the router container becomes a router opened here from the same config file, and the ``zenoh``
hostname becomes 127.0.0.1. The proposal stage runs as two replicas, as ``docker compose up --scale proposal=2``
would start it, and tracks and a plan must come out with no frame proposed twice; the viewer's published
port is moved to a free one, like the router's, and its page must show the tracks."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import json5
import pytest
import yaml

from pdnav_core.schema import Keys, Plan, Proposals, ServiceStats, Tracks
from services.common import free_port

REPO = Path(__file__).resolve().parents[1]
class _StrictLoader(yaml.SafeLoader):
    """PyYAML keeps the last of two equal keys silently; docker compose rejects the file. So do we."""

    def construct_mapping(self, node, deep=False):
        keys = [k.value for k, _ in node.value if isinstance(k, yaml.ScalarNode) and not k.tag.endswith(":merge")]
        twice = sorted({k for k in keys if keys.count(k) > 1})
        if twice:
            raise yaml.constructor.ConstructorError(None, None, f"duplicate keys {twice}", node.start_mark)
        return super().construct_mapping(node, deep=deep)


def _interpolate(text: str) -> str:
    """Compose's ``${VAR:-default}`` / ``${VAR-default}`` with every variable unset: the defaults a user gets."""
    return re.sub(r"\$\{\w+:?-([^}]*)\}", r"\1", text)


COMPOSE = yaml.load(_interpolate((REPO / "docker-compose.yml").read_text()), Loader=_StrictLoader)
SERVICES = ("ingest", "proposal", "verifier", "tracker", "planner", "viewer")
ROUTER_HOST = "zenoh"
SCALE = {"proposal": 2}
"""Replicas per service, as `docker compose up --scale proposal=2`."""


def router_config_path() -> Path:
    """The router's config: the router runs from /app in the image, where deploy/ lies as in the checkout."""
    (config,) = COMPOSE["services"][ROUTER_HOST]["command"]
    return REPO / config


def test_router_is_the_projects_router_from_the_services_image():
    """The router is deploy/zenoh_router.py in the image every service runs, so it speaks the services' Zenoh;
    that one service builds the image, so one `docker compose build` builds it once."""
    router = COMPOSE["services"][ROUTER_HOST]
    assert router["entrypoint"] == ["python", "deploy/zenoh_router.py"]
    assert router["build"]["context"] == "."
    assert (REPO / router["build"]["dockerfile"]) == REPO / "deploy" / "Dockerfile"
    assert router["image"] == "pdnav:latest"
    builders = [name for name, svc in COMPOSE["services"].items() if "build" in svc]
    assert builders == [ROUTER_HOST], f"the image would be built by each of {builders}"


def test_router_config_is_a_router_listening_on_7447():
    import zenoh

    path = router_config_path()
    zenoh.Config.from_file(str(path))  # Zenoh itself accepts it
    cfg = json5.loads(path.read_text())
    assert cfg["mode"] == "router"
    assert any(ep.endswith(":7447") for ep in cfg["listen"]["endpoints"])
    assert COMPOSE["services"][ROUTER_HOST]["ports"] == ["127.0.0.1:7447:7447"]


@pytest.mark.parametrize("name", [ROUTER_HOST, *SERVICES])
def test_published_ports_are_on_the_host_loopback_only(name):
    """The compose router takes plain TCP without authentication and the viewer has no login: a port published on
    every interface would let any host send goals or read the cameras (deploy/README.md says how to open it)."""
    for port in COMPOSE["services"][name].get("ports", []):
        parts = str(port).split(":")  # HOST_IP:HOST_PORT:CONTAINER_PORT, or without the address: every interface
        assert len(parts) == 3 and parts[0] == "127.0.0.1", f"{name} publishes {port!r} on every interface"


@pytest.mark.parametrize("name", [ROUTER_HOST, *SERVICES])
def test_a_container_killed_by_a_signal_is_restarted(name):
    """What lets `docker kill --signal SIGQUIT` be recovered (tests/test_docker_compose.py does it on an engine):
    the policy `always` (Docker marks every `docker kill` a manual stop, which `unless-stopped` obeys), an init as
    PID 1 that hands the signal on (the kernel shields PID 1 from signals it has no handler for), and a named stop
    signal (without one, Docker cancels the policy for every signal)."""
    svc = COMPOSE["services"][name]
    assert svc["restart"] == "always" and svc["init"] is True, svc
    assert re.search(r"^STOPSIGNAL SIGTERM$", (REPO / "deploy" / "Dockerfile").read_text(), re.M)


@pytest.mark.parametrize("name", SERVICES)
def test_service_runs_the_router_image_and_connects_to_the_router(name):
    svc = COMPOSE["services"][name]
    assert svc["image"] == COMPOSE["services"][ROUTER_HOST]["image"] and "build" not in svc
    assert ROUTER_HOST in svc["depends_on"]
    assert svc["command"][:2] == ["serve", name]
    env = svc["environment"]
    assert env["PDNAV_ZENOH_MODE"] == "client"
    assert env["PDNAV_ZENOH_CONNECT"] == f"tcp/{ROUTER_HOST}:7447"
    assert (REPO / env["ZENOH_CONFIG"]).is_file()
    assert "container_name" not in svc, "a fixed container name breaks --scale"
    assert "ports" not in svc or name == "viewer", "a published host port breaks --scale"
    if name in ("proposal", "verifier"):  # replicas of a scaled stage learn K and i from liveliness
        assert svc["command"][svc["command"].index("--workers") + 1] == "auto"


def test_dockerfile_base_sources_and_entrypoint():
    """Base image and package sources are build arguments defaulting to an ordinary Docker host's; the versions
    come from constraints.txt, whose torch pin is the CPU build (no index can then hand pip a CUDA torch)."""
    text = (REPO / "deploy" / "Dockerfile").read_text()
    assert re.search(r"^ARG BASE_IMAGE=python:3\.11-slim$", text, re.M)
    assert len(re.findall(r"^FROM \$\{BASE_IMAGE\}", text, re.M)) == 2  # build stage, then a clean runtime stage
    assert re.search(r"^ARG PYTHON_INDEX=https://pypi\.org/simple$", text, re.M)
    assert re.search(r"^ARG TORCH_INDEX=https://download\.pytorch\.org/whl/cpu$", text, re.M)
    assert re.search(r"^ARG FIND_LINKS=$", text, re.M)
    assert "-c /src/constraints.txt" in text
    assert "torch==2.13.0+cpu" in (REPO / "constraints.txt").read_text().splitlines()
    assert re.search(r'^ENTRYPOINT \["pdnav"\]\s*$', text, re.M)


def test_build_context_holds_only_what_the_dockerfile_copies():
    """The root .dockerignore (read by the legacy builder and BuildKit alike) lets in only the COPY sources."""
    ignore = [line for line in (REPO / ".dockerignore").read_text().splitlines() if line and line[0] != "#"]
    assert ignore[0] == "*"
    allowed = {line[1:] for line in ignore if line.startswith("!")}
    text = (REPO / "deploy" / "Dockerfile").read_text()
    sources = {src for line in re.findall(r"^COPY (?!--from)(.+)$", text, re.M) for src in line.split()[:-1]}
    def under(path: str, folders: set[str]) -> bool:
        return any(path == f or path.startswith(f + "/") for f in folders)

    assert all(under(src, allowed) for src in sources), f"COPY sources {sorted(sources)} left out: {sorted(allowed)}"
    assert all(under(src, sources) for src in allowed), f"let in but never copied: {sorted(allowed - sources)}"
    assert not (REPO / "deploy" / "Dockerfile.dockerignore").exists(), "BuildKit would read it instead"


def _local_command(command: list[str], ports: dict[str, int]) -> list[str]:
    """The container command with each published port replaced by the free local port chosen for it."""
    return [str(ports.get(arg, arg)) for arg in command]


def _local_env(env: dict[str, str], port: int) -> dict[str, str]:
    """The container environment with the router's hostname and port replaced by the local router's."""
    pattern = re.compile(rf"\b{ROUTER_HOST}:7447\b")
    return {k: pattern.sub(f"127.0.0.1:{port}", str(v)) for k, v in env.items()}


def _wait_or_kill(proc: subprocess.Popen, timeout: float = 20.0) -> int:
    """The exit code after SIGTERM was sent; a process still running after ``timeout`` is killed."""
    try:
        return proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.wait()


def _get(url: str) -> bytes:
    from urllib.request import urlopen

    with urlopen(url, timeout=10) as reply:
        return reply.read()


def _require_inputs() -> None:
    """Files the commands name outside the repo (the image installs them): skip without them, fail in CI."""
    from conftest import _in_ci

    for name in SERVICES:
        for arg in COMPOSE["services"][name]["command"]:
            if arg.startswith("/") and not Path(arg).exists():
                msg = f"{arg} missing (deploy/Dockerfile installs it; here: bash scripts/system-deps.sh opencv-doc)"
                if _in_ci():
                    pytest.fail(msg)
                pytest.skip(msg)


@pytest.mark.timeout(300)
def test_compose_services_run_as_local_processes(tmp_path):
    """`docker compose up --scale proposal=2`, as local processes: tracks and plans come out."""
    import zenoh

    _require_inputs()
    port = free_port()
    viewer_port = COMPOSE["services"]["viewer"]["ports"][0].split(":")[-1]  # the container side
    http_ports = {viewer_port: free_port()}
    router_cfg = json5.loads(router_config_path().read_text())
    router_cfg["listen"]["endpoints"] = [f"tcp/127.0.0.1:{port}"]
    pdnav = str(Path(sys.executable).with_name("pdnav"))
    keys = Keys(site=COMPOSE["services"]["ingest"]["environment"]["PDNAV_SITE"])
    seen: dict[str, list] = {"tracks": [], "plans": [], "proposals": [], "stats": {}}
    lock = threading.Lock()

    def on_sample(sample) -> None:
        key, payload = str(sample.key_expr), sample.payload.to_bytes()
        with lock:
            if key == keys.tracks:
                seen["tracks"].append(Tracks.decode(payload))
            elif key == keys.plan:
                seen["plans"].append(Plan.decode(payload))
            elif key.endswith("/proposals"):
                seen["proposals"].append(Proposals.decode(payload).seq)
            elif "/stats/" in key:
                stats = ServiceStats.decode(payload)
                seen["stats"][(stats.service, stats.instance)] = stats

    procs: list[tuple[str, subprocess.Popen]] = []
    with zenoh.open(zenoh.Config.from_json5(json.dumps(router_cfg))) as router:
        subs = [router.declare_subscriber(f"{keys.root}/{k}", on_sample)
                for k in ("tracks", "robot/plan", "cam/*/proposals", "stats/**")]
        try:
            for name in SERVICES:
                svc = COMPOSE["services"][name]
                env = {**os.environ, **_local_env(svc["environment"], port)}
                for replica in range(1, SCALE.get(name, 1) + 1):
                    with open(tmp_path / f"{name}-{replica}.log", "wb") as log:
                        procs.append((f"{name}-{replica}", subprocess.Popen(
                            [pdnav, *_local_command(svc["command"], http_ports)], cwd=REPO, env=env, stdout=log,
                            stderr=subprocess.STDOUT)))
            deadline = time.time() + 240
            while time.time() < deadline:
                with lock:
                    if any(t.tracks for t in seen["tracks"]) and any(p.status == "ok" for p in seen["plans"]):
                        break
                dead = [n for n, p in procs if p.poll() is not None]
                assert not dead, "exited: " + "; ".join(
                    f"{n}: {(tmp_path / f'{n}.log').read_text(errors='replace')[-600:]}" for n in dead)
                time.sleep(0.5)
            time.sleep(2.0)  # one more stats period from everybody
            page = _get(f"http://127.0.0.1:{http_ports[viewer_port]}/")
            state = json.loads(_get(f"http://127.0.0.1:{http_ports[viewer_port]}/api/state"))
        finally:
            for _, proc in procs:
                if proc.poll() is None:
                    proc.send_signal(signal.SIGTERM)
            codes = {name: _wait_or_kill(proc) for name, proc in procs}
            for sub in subs:
                sub.undeclare()

    logs = {p.stem: p.read_text(errors="replace")[-1500:] for p in tmp_path.glob("*.log")}
    assert any(t.tracks for t in seen["tracks"]), f"no tracks came out; logs: {logs}"
    assert any(p.status == "ok" for p in seen["plans"]), f"no plan came out; logs: {logs}"
    assert codes == {name: 0 for name, _ in procs}, f"graceful stop failed: {codes}; logs: {logs}"
    assert b"<html" in page.lower() and state["floor"]["plan"] is not None and not state["waiting"], state
    # the two proposal replicas shared the stream: both worked, and no frame was proposed twice
    workers = [s for (service, _), s in seen["stats"].items() if service == "proposal"]
    assert len(workers) == SCALE["proposal"] and all(s.counters["processed"] > 0 for s in workers), workers
    twice = [seq for seq, n in Counter(seen["proposals"]).items() if n > 1]
    assert not twice, f"frames proposed twice: {twice[:10]}"
