"""Several hosts, for real: the ceiling and robot hosts as network namespaces joined by a veth link, each with
its own Zenoh router started from the shipped deploy configs (``deploy/zenoh/``), unchanged.

Needs root: skipped with the reason elsewhere, but a failure in CI (which runs as root). Namespaces,
processes and hosts files are removed by the fixture even when a test fails."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import _in_ci
from netns import TwoHosts, netns_available, wait_for
from test_secure_acl import make_secure_dir

REPO = Path(__file__).resolve().parents[1]
DEPLOY = REPO / "deploy"
PY = sys.executable
ROUTER = str(DEPLOY / "zenoh_router.py")
PROBE = str(Path(__file__).with_name("netns.py"))
DEMO = REPO / "pdnav_core" / "data" / "demo"
CLIENT_ENV = {"ZENOH_CONFIG": str(DEPLOY / "zenoh" / "client.json5"), "PDNAV_SITE": "lab"}
"""Every service is a client of its own host's router, exactly as deploy/README.md tells a site to run it."""
FPS = 4.0
OUTAGE_S = 3.0


@pytest.fixture
def hosts(tmp_path):
    reason = netns_available()
    if reason:
        if _in_ci():
            pytest.fail(reason + " -- the multi-host tests must run in CI")
        pytest.skip(reason)
    two = TwoHosts(tmp_path)
    try:
        yield two.up()
    finally:
        two.close()


@pytest.fixture
def secure_dir(tmp_path) -> Path:
    return make_secure_dir(tmp_path / "deploy")


def start_router(hosts: TwoHosts, host: str, config: str, cwd: Path | None = None):
    proc = hosts.spawn(host, f"router-{host}", [PY, ROUTER, config], cwd=cwd)
    wait_for(lambda: "listening" in proc.text() or not proc.alive(), 15, what=f"{host} router")
    assert proc.alive(), proc.text()
    return proc


def probe(hosts: TwoHosts, host: str, name: str, *args: str, cwd: Path) -> subprocess.CompletedProcess:
    """Run the probe client to completion inside ``host``'s namespace."""
    return subprocess.run(["ip", "netns", "exec", hosts.ns(host), PY, PROBE, *args], cwd=cwd,
                          capture_output=True, text=True, timeout=60)


def test_secured_deploy_only_the_operator_can_publish_a_goal(hosts, secure_dir):
    """TLS + usrpwd + deny-by-default ACL, two routers, the real planner on the robot: anonymous, wrong-password
    and plain-TCP sessions are refused; the ceiling host's camera messages pass but its goals, direct or on a
    wildcard key, are dropped; an authenticated viewer publishes nothing; the operator's goal is planned for.
    (tests/test_secure_acl.py tries every user, key and wildcard form on 127.0.0.1.)"""
    cwd = secure_dir
    robot_client, ceiling_client = "zenoh/secure/robot-client.json5", "zenoh/secure/ceiling-client.json5"
    operator = "zenoh/secure/operator-client.json5"
    start_router(hosts, "robot", "zenoh/secure/robot-router.json5", cwd)
    start_router(hosts, "ceiling", "zenoh/secure/ceiling-router.json5", cwd)
    witness = hosts.spawn("robot", "witness", [PY, PROBE, "monitor", robot_client, "pdnav/lab/**"], cwd=cwd)
    planner = hosts.spawn("robot", "planner", _pdnav("serve", "planner", "--map", str(DEMO / "tud_stadtmitte_map.yaml"),
                                                     "--start=2,1,0"),
                          env={"ZENOH_CONFIG": robot_client, "PDNAV_SITE": "lab"}, cwd=cwd)
    wait_for(lambda: "ready" in witness.text(), 15, what="witness subscriber")
    wait_for(lambda: any(m.get("type") == "service_stats" and m["service"] == "planner" for m in _messages(witness)),
             60, what="the planner, on its secured session")

    def arrived(raw: str) -> bool:
        return any(m.get("raw") == raw for m in _messages(witness))

    def put(name: str, config: str, *args: str) -> subprocess.CompletedProcess:
        return probe(hosts, "ceiling", name, "put", config, *args, cwd=cwd)

    # The ceiling host's services reach the robot through both routers (TLS, authenticated as `ceiling`) ...
    wait_for(lambda: put("ceiling", ceiling_client, "pdnav/lab/cam/ceil/info", "from-ceiling").returncode == 0
             and arrived("from-ceiling"), 30, interval=0.5, what="ceiling -> robot router link")
    # ... but a goal they send, on the goal key or a wildcard key that includes it, is dropped.
    goal_key = "pdnav/lab/robot/goal"
    for key, goal in ((goal_key, "11,5"), ("pdnav/lab/robot/*", "11,6"), ("pdnav/lab/**", "11,7")):
        assert put("ceiling", ceiling_client, key, "--goal", goal).returncode == 0

    refused = {
        "anonymous": put("anon", operator, goal_key, "--goal", "9,5", "--anonymous"),
        "wrong password": put("badpw", operator, goal_key, "--goal", "9,5", "--user", "operator",
                              "--password", "guess"),
        "plain tcp": put("tcp", operator, goal_key, "--goal", "9,5", "--connect", "tcp/pdnav-robot:7447"),
        "anonymous via ceiling": put("anon2", ceiling_client, goal_key, "--goal", "9,5", "--anonymous"),
    }
    for what, result in refused.items():
        assert result.returncode == 3 and "open-failed" in result.stdout, (what, result.stdout, result.stderr)

    viewer = ["--user", "viewer", "--password", "EXAMPLE-viewer-pw-change-me", "--connect", "tls/pdnav-robot:7447"]
    for key, goal in ((goal_key, "10,6"), ("pdnav/lab/robot/go$*", "10,7")):
        assert put("viewer", operator, key, "--goal", goal, *viewer).returncode == 0
    assert put("viewer2", operator, "pdnav/lab/tracks", "from-viewer", *viewer).returncode == 0

    assert put("operator", operator, goal_key, "--goal", "12,8").returncode == 0
    wait_for(lambda: any(m.get("type") == "plan" and m["goal"] == [12.0, 8.0] for m in _messages(witness)), 30,
             what="the planner's plan for the operator's goal")
    goals = {(m["x"], m["y"]) for m in _messages(witness) if m.get("type") == "goal"}
    planned = {tuple(m["goal"]) for m in _messages(witness) if m.get("type") == "plan"}
    assert goals == {(12.0, 8.0)} and planned == {(12.0, 8.0)}, (goals, planned)
    assert not arrived("from-viewer"), "the viewer published tracks"
    assert hosts.stop(planner) == 0, planner.text()[-800:]


def _pdnav(*args: str) -> list[str]:
    return [str(Path(PY).with_name("pdnav")), *args]


def _messages(monitor) -> list[dict]:
    out = []
    for line in monitor.text().splitlines():
        if line.startswith("{"):
            out.append(json.loads(line))
    return out


def _missing_tracks(messages: list[dict], camera: str, t_down: float, t_up: float) -> int:
    """Sequence numbers of ``camera`` with no tracks update, between the last before ``t_down`` and the first
    after ``t_up``."""
    seqs = sorted({m["seq"] for m in messages if m.get("type") == "tracks" and m["camera"] == camera})
    times = {m["seq"]: m["t"] for m in messages if m.get("type") == "tracks" and m["camera"] == camera}
    lo = max(q for q in seqs if times[q] < t_down)
    hi = min(q for q in seqs if times[q] > t_up)
    return (hi - lo - 1) - sum(1 for q in seqs if lo < q < hi)


def _dropped(messages: list[dict], before: float) -> dict[str, int]:
    """The last `dropped` total of every service instance among the stats received before ``before``."""
    last: dict[str, int] = {}
    for m in messages:
        if m.get("type") == "service_stats" and m["t"] < before:
            last[f"{m['service']}/{m['instance']}"] = m["counters"]["dropped"]
    return last


@pytest.mark.timeout(240)
def test_two_hosts_track_end_to_end_and_survive_a_link_outage(hosts, shared):
    """Ceiling host: ingest (camera `ceil`) + proposal (both cameras). Robot host: ingest (camera `front`),
    verifier, tracker, planner. A router on each, from deploy/zenoh/. Tracks and plans flow; the veth link goes
    down for 3 s; afterwards both cameras are tracked again, and the frames lost meanwhile are counted."""
    ceil_seq = shared / "datasets" / "mot15" / "TUD-Stadtmitte"
    front_seq = shared / "datasets" / "mot15" / "TUD-Campus"
    calibration = str(DEMO / "tud_stadtmitte_calibration.yaml")
    start_router(hosts, "robot", str(DEPLOY / "zenoh" / "robot-router.json5"))
    start_router(hosts, "ceiling", str(DEPLOY / "zenoh" / "ceiling-router.json5"))
    monitor = hosts.spawn("robot", "monitor", [PY, PROBE, "monitor", str(DEPLOY / "zenoh" / "client.json5"),
                                               "pdnav/lab/**"])
    wait_for(lambda: "ready" in monitor.text(), 15, what="monitor")

    def ingest(camera: str, seq: Path) -> list[str]:
        return _pdnav("serve", "ingest", str(seq), "--camera", camera, "--calibration", calibration,
                      "--calibration-camera", "cam0", "--fps", str(FPS), "--loop",
                      "--wait-for", "proposal,verifier,tracker", "--wait-timeout", "120")

    services = {
        ("robot", "verifier"): _pdnav("serve", "verifier"),
        ("robot", "tracker"): _pdnav("serve", "tracker"),
        ("robot", "planner"): _pdnav("serve", "planner", "--map", str(DEMO / "tud_stadtmitte_map.yaml"),
                                     "--start=2,1,0", "--goal=18,12"),
        ("ceiling", "proposal"): _pdnav("serve", "proposal"),
        ("ceiling", "ingest-ceil"): ingest("ceil", ceil_seq),
        ("robot", "ingest-front"): ingest("front", front_seq),
    }
    procs = {name: hosts.spawn(host, name, argv, env=CLIENT_ENV) for (host, name), argv in services.items()}

    def tracked(camera: str, after: float):
        return [m for m in _messages(monitor)
                if m.get("type") == "tracks" and m["camera"] == camera and m["n"] > 0 and m["t"] > after]

    def check_alive() -> None:
        dead = {n: p.popen.returncode for n, p in procs.items() if not p.alive()}
        assert not dead, f"exited: {dead}: " + "; ".join(procs[n].text()[-800:] for n in dead)

    def both_tracked(after: float) -> bool:
        check_alive()
        return bool(tracked("ceil", after)) and bool(tracked("front", after))

    wait_for(lambda: both_tracked(0.0), 120, interval=0.5, what="tracks from both cameras")
    wait_for(lambda: any(m.get("type") == "plan" and m["status"] == "ok" for m in _messages(monitor)), 30,
             what="a plan")
    time.sleep(2.0)  # a stats period with the link up
    t_down = time.time()
    hosts.set_link(False)
    time.sleep(OUTAGE_S)
    hosts.set_link(True)
    t_up = time.time()
    during = [m for m in _messages(monitor) if m.get("type") == "tracks" and t_down + 0.5 < m["t"] < t_up]
    assert not [m for m in during if m["camera"] == "ceil"], "ceiling frames crossed a link that was down"

    wait_for(lambda: both_tracked(t_up), 60, interval=0.2, what="tracking to resume after the outage")
    resumed = {cam: tracked(cam, t_up)[0]["t"] - t_up for cam in ("ceil", "front")}
    time.sleep(2.5)  # the stats of the outage period, from both hosts
    messages = _messages(monitor)
    before, after = _dropped(messages, t_down), _dropped(messages, time.time())
    counted = {k.split("/")[0]: after[k] - before.get(k, 0) for k in after}
    missing = {cam: _missing_tracks(messages, cam, t_down, t_up) for cam in ("ceil", "front")}
    print(json.dumps({"outage_s": round(t_up - t_down, 2), "resumed_after_s": resumed,
                      "dropped_counted": counted, "frames_without_tracks": missing}))
    # Frames published during the outage never crossed the link. Each stage counts, as sequence gaps, the
    # drops it saw first: the proposal worker the `front` frames, the verifier the `ceil` proposals (each at
    # least most of the outage's worth); the tracker counts every frame it never got, so at least every
    # frame the tracks lack.
    assert counted["proposal"] >= FPS * (OUTAGE_S - 1), counted
    assert counted["verifier"] >= FPS * (OUTAGE_S - 1), counted
    assert counted["tracker"] >= sum(missing.values()), (counted, missing)
    for name, proc in procs.items():
        assert hosts.stop(proc) == 0, f"{name} did not stop cleanly: {proc.text()[-800:]}"
