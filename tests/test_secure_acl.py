"""The secured deploy's access control (deploy/zenoh/secure/), on 127.0.0.1 without network namespaces.

The robot and ceiling routers run in this process from the shipped configs (only their endpoints moved to free
ports, their relative paths made absolute), with TLS, user/password and freshly made test-only certificates.
Clients of both routers, one per user, put on every key of docs/WIRE_SCHEMA.md and on the wildcard keys that
bypassed the old deny rule (issue 11 item 2); a witness on each router, and the real planner on the robot router,
must get exactly what each user is allowed to publish. Liveliness tokens that impersonate a service are refused."""

from __future__ import annotations

import itertools
import json
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import json5
import pytest
import zenoh

from conftest import _in_ci
from netns import wait_for
from pdnav_core.schema import Goal, Plan, SchemaError, decode_any
from services.common import free_port

REPO = Path(__file__).resolve().parents[1]
SECURE = REPO / "deploy" / "zenoh" / "secure"
MAP = REPO / "pdnav_core" / "data" / "demo" / "tud_stadtmitte_map.yaml"
ROOT = "pdnav/lab"
DIRECT = ("cam/c/frame", "cam/c/info", "cam/c/proposals", "cam/c/detections", "tracks", "robot/pose", "robot/goal",
          "robot/plan", "stats/tracker/x", "stats/ingest/x", "stats/proposal/x")
"""One concrete key of every kind in docs/WIRE_SCHEMA.md, under ROOT."""
WILDCARDS = ("pdnav/lab/robot/*", "pdnav/lab/robot/**", "pdnav/lab/**", "pdnav/lab/robot/go$*", "pdnav/*/robot/*",
             "**")
"""Wildcard keys that intersect robot/goal (and more): none may be put by anybody."""
MAY_PUT = {
    "robot": {"cam/c/frame", "cam/c/info", "cam/c/proposals", "cam/c/detections", "tracks", "robot/pose",
              "robot/plan", "stats/tracker/x", "stats/ingest/x", "stats/proposal/x"},
    "ceiling": {"cam/c/frame", "cam/c/info", "cam/c/proposals", "stats/ingest/x", "stats/proposal/x"},
    "operator": {"robot/goal"},
    "viewer": set(),
}
"""What each user may publish (issue 11: the robot host's services, the ceiling services, goals from the operator
only, the viewer only subscribes)."""
SENDERS = (("robot", "robot"), ("ceiling", "ceiling"), ("ceiling", "robot"), ("operator", "robot"),
           ("operator", "ceiling"), ("viewer", "robot"), ("viewer", "ceiling"))
"""(user, router it connects to). Goals are accepted only from an operator on the robot router."""
OPERATOR_GOAL = (12.0, 8.0)


def users() -> dict[str, str]:
    """user -> password, from the shipped users file."""
    lines = (SECURE / "users.example.txt").read_text().splitlines()
    return dict(line.split(":", 1) for line in lines if line)


def may_arrive(user: str, router: str, key: str) -> bool:
    """Whether a put of ``user`` on ``key`` (under ROOT) through ``router`` must reach the other sessions."""
    return key in MAY_PUT[user] and not (user == "operator" and router == "ceiling")


def _absolute(cfg: dict, root: Path) -> dict:
    """The config with its certificate and users-file paths (relative to deploy/) made absolute."""
    tls = cfg.get("transport", {}).get("link", {}).get("tls", {})
    for name in ("root_ca_certificate", "listen_certificate", "listen_private_key"):
        if name in tls:
            tls[name] = str(root / tls[name])
    usrpwd = cfg.get("transport", {}).get("auth", {}).get("usrpwd", {})
    if "dictionary_file" in usrpwd:
        usrpwd["dictionary_file"] = str(root / usrpwd["dictionary_file"])
    return cfg


def _open(cfg: dict) -> zenoh.Session:
    return zenoh.open(zenoh.Config.from_json5(json.dumps(cfg)))


class Site:
    """Both secured routers and one client session per (user, router), opened from the shipped configs."""

    def __init__(self, work: Path) -> None:
        self.work = work
        self.ports = {"robot": free_port(), "ceiling": free_port()}
        self.sessions: list[zenoh.Session] = []
        robot = self.load("robot-router.json5")
        robot["listen"]["endpoints"] = [f"tls/127.0.0.1:{self.ports['robot']}"]
        self.sessions.append(_open(robot))
        ceiling = self.load("ceiling-router.json5")
        ceiling["listen"]["endpoints"] = [f"tls/127.0.0.1:{self.ports['ceiling']}"]
        ceiling["connect"]["endpoints"] = [self.endpoint("robot")]
        self.sessions.append(_open(ceiling))

    def load(self, name: str) -> dict:
        return _absolute(json5.loads((self.work / "zenoh" / "secure" / name).read_text()), self.work)

    def endpoint(self, router: str) -> str:
        return f"tls/localhost:{self.ports[router]}"

    def client_config(self, user: str | None, router: str, password: str | None = None) -> dict:
        """The shipped client config of ``user`` (the operator's for the viewer, which has none) for ``router``."""
        cfg = self.load(f"{user}-client.json5" if user in ("robot", "ceiling", "operator") else "operator-client.json5")
        cfg["connect"].update(endpoints=[self.endpoint(router)], timeout_ms=2000)
        auth = cfg["transport"]["auth"]
        if user is None:
            del auth["usrpwd"]
        else:
            auth["usrpwd"] = {"user": user, "password": users()[user] if password is None else password}
        return cfg

    def client(self, user: str, router: str) -> zenoh.Session:
        session = _open(self.client_config(user, router))
        self.sessions.append(session)
        return session

    def close(self) -> None:
        for session in reversed(self.sessions):
            session.close()


def tokens(session: zenoh.Session) -> set[str]:
    """The liveliness tokens under ROOT that ``session`` can see (a liveliness query, as ``--wait-for`` asks)."""
    replies = session.liveliness().get(f"{ROOT}/alive/**", timeout=1.0)
    return {str(r.ok.key_expr) for r in replies if r.ok is not None}


class Witness:
    """Every sample under ROOT on one session: Goal payloads by (x, y), plans by goal."""

    def __init__(self, session: zenoh.Session) -> None:
        self.session = session
        self.goals: set[tuple[float, float]] = set()
        self.plans: list[Plan] = []
        self.lock = threading.Lock()
        self.sub = session.declare_subscriber(f"{ROOT}/**", self.on_sample)

    def on_sample(self, sample) -> None:
        try:
            msg = decode_any(sample.payload.to_bytes())
        except SchemaError:
            return
        with self.lock:
            if isinstance(msg, Goal):
                self.goals.add((msg.x, msg.y))
            elif isinstance(msg, Plan):
                self.plans.append(msg)



def make_secure_dir(work: Path) -> Path:
    """``work`` made the secured configs' working directory: a copy of deploy/zenoh plus fresh test-only
    certificates in tls-example/certs (skipped without openssl, a failure in CI)."""
    if shutil.which("openssl") is None:
        if _in_ci():
            pytest.fail("openssl is missing: the secured-deploy tests must run in CI")
        pytest.skip("openssl is needed to make the test certificates")
    shutil.copytree(REPO / "deploy" / "zenoh", work / "zenoh")
    certs = work / "tls-example" / "certs"
    subprocess.run(["bash", str(REPO / "deploy" / "tls-example" / "make-certs.sh"), str(certs)], check=True,
                   capture_output=True)
    return work


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    return make_secure_dir(tmp_path_factory.mktemp("deploy"))


@pytest.fixture
def site(work):
    zenoh.init_log_from_env_or("error")
    s = Site(work)
    try:
        yield s
    finally:
        s.close()


def _planner(work: Path, port: int, log: Path) -> subprocess.Popen:
    """The real planner, a client of the robot router with the shipped robot-client config."""
    env = {**os.environ, "ZENOH_CONFIG": "zenoh/secure/robot-client.json5", "PDNAV_SITE": "lab",
           "PDNAV_ZENOH_CONNECT": f"tls/localhost:{port}"}
    pdnav = str(Path(sys.executable).with_name("pdnav"))
    with open(log, "wb") as out:
        return subprocess.Popen([pdnav, "serve", "planner", "--map", str(MAP), "--start=2,1,0"], cwd=work, env=env,
                                stdout=out, stderr=subprocess.STDOUT)


def _attempt_goal(i: int) -> tuple[float, float]:
    """A distinct on-map goal per attempt (never the operator's final one)."""
    return 3.0 + i % 10, 2.0 + 0.25 * (i // 10)


def _until_arrived(sender: zenoh.Session, key: str, witness: Witness, goal: tuple[float, float], what: str) -> None:
    def arrived() -> bool:
        sender.put(key, Goal(time.time(), *goal).encode())
        return goal in witness.goals

    wait_for(arrived, 20, what=what)


@pytest.mark.timeout(120)
def test_each_user_publishes_only_its_own_keys_and_nobody_bypasses_the_goal_rule(site, work, tmp_path):
    """Every user, on each router, puts a goal message on every key and every wildcard form: the witnesses on both
    routers get exactly the allowed direct puts, the real planner plans only for the operator's goals."""
    witnesses = {r: Witness(site.client(u, r)) for r, u in (("robot", "robot"), ("ceiling", "ceiling"))}
    planner = _planner(work, site.ports["robot"], tmp_path / "planner.log")
    try:
        def planner_up() -> bool:
            assert planner.poll() is None, (tmp_path / "planner.log").read_text()[-1500:]
            return any("/alive/planner/" in t for t in tokens(witnesses["robot"].session))

        wait_for(planner_up, 60, what="the planner's token")
        senders = {(u, r): site.client(u, r) for u, r in SENDERS}
        link = (99.0, 99.0)  # a ceiling service's frame crosses the ceiling router's link to the robot router
        _until_arrived(senders["ceiling", "ceiling"], f"{ROOT}/cam/c/frame", witnesses["robot"], link, "the link")
        expected, sent = {link, OPERATOR_GOAL}, {}
        attempts = itertools.product(SENDERS, [f"{ROOT}/{k}" for k in DIRECT] + list(WILDCARDS))
        for i, ((user, router), key) in enumerate(attempts):
            goal = _attempt_goal(i)
            sent[goal] = (user, router, key)
            senders[user, router].put(key, Goal(time.time(), *goal).encode())
            if key.startswith(ROOT + "/") and may_arrive(user, router, key[len(ROOT) + 1:]):
                expected.add(goal)
        time.sleep(1.5)  # a refused goal that got through would have reached the planner and been planned for
        senders["operator", "robot"].put(f"{ROOT}/robot/goal", Goal(time.time(), *OPERATOR_GOAL).encode())
        wait_for(lambda: any(tuple(p.goal[0]) == OPERATOR_GOAL for p in witnesses["robot"].plans), 30,
                 what="the planner's plan for the operator's goal")
        time.sleep(0.5)
        wrong = []
        for router, witness in witnesses.items():
            with witness.lock:
                got = set(witness.goals)
            wrong += [f"at the {router} router, {sent.get(g, g)} {'arrived' if g in got else 'is missing'}"
                      for g in got ^ expected]
        planned = {sent.get(tuple(p.goal[0]), ("operator", "robot", "final goal")) for p in witnesses["robot"].plans}
        wrong += [f"the planner planned for {s}" for s in planned if s[:2] != ("operator", "robot")]
        assert not wrong, "\n".join(sorted(wrong))
    finally:
        planner.terminate()
        code = planner.wait(20)
    assert code == 0, (tmp_path / "planner.log").read_text()[-1500:]


TOKENS = {
    ("robot", "robot"): {"alive/tracker/r": True, "alive/proposal/r": True},
    ("ceiling", "ceiling"): {"alive/proposal/c": True, "alive/ingest/c": True, "alive/tracker/c": False,
                             "alive/planner/c": False, "alive/*/*": False, "alive/**": False},
    ("ceiling", "robot"): {"alive/proposal/c2": True, "alive/verifier/c2": False},
    ("operator", "robot"): {"alive/planner/o": False, "alive/*/*": False},
    ("operator", "ceiling"): {"alive/proposal/o": False},
    ("viewer", "robot"): {"alive/planner/v": False, "alive/viewer/v": False},
    ("viewer", "ceiling"): {"alive/proposal/v": False},
}
"""Liveliness tokens each (user, router) declares, and whether others may see them: only the services' users hold
tokens, and the ceiling's only for its own services (ingest, proposal)."""


@pytest.mark.timeout(60)
def test_liveliness_tokens_that_impersonate_a_service_are_refused(site):
    """A viewer's or operator's token, a ceiling token named for a robot service and wildcard tokens never reach the
    witnesses (a liveliness query, as `--wait-for` asks, and a liveliness subscriber, as the workers watch)."""
    witnesses = {r: site.client(u, r) for r, u in (("robot", "robot"), ("ceiling", "ceiling"))}
    appeared: dict[str, set[str]] = {r: set() for r in witnesses}
    subs = [w.liveliness().declare_subscriber(f"{ROOT}/alive/**", lambda s, r=r: appeared[r].add(str(s.key_expr)),
                                              history=True) for r, w in witnesses.items()]
    held = [site.client(u, r).liveliness().declare_token(f"{ROOT}/{key}")
            for (u, r), keys in TOKENS.items() for key in keys]
    allowed = {f"{ROOT}/{key}" for keys in TOKENS.values() for key, ok in keys.items() if ok}
    for router, witness in witnesses.items():
        wait_for(lambda: allowed <= tokens(witness) and allowed <= appeared[router], 20, what=f"tokens on {router}")
    time.sleep(0.5)
    for router, witness in witnesses.items():
        assert tokens(witness) == allowed, (router, tokens(witness) - allowed)
        assert appeared[router] == allowed, (router, appeared[router] - allowed)
    for token in held:
        token.undeclare()
    for sub in subs:
        sub.undeclare()


@pytest.mark.parametrize("router", ["robot", "ceiling"])
def test_sessions_without_valid_credentials_or_tls_are_refused(site, router):
    """Anonymous, wrong-password and plain-TCP sessions are refused during the handshake, on either router."""
    attempts = {"anonymous": site.client_config(None, router),
                "wrong password": site.client_config("operator", router, password="guess"),
                "plain tcp": site.client_config("operator", router)}
    attempts["plain tcp"]["connect"]["endpoints"] = [f"tcp/127.0.0.1:{site.ports[router]}"]
    for what, cfg in attempts.items():
        cfg["connect"]["timeout_ms"] = 1000
        with pytest.raises(zenoh.ZError):
            _open(cfg).close()
            pytest.fail(f"{what} session opened on the {router} router")
    site.client("operator", router)  # the same config with the right credentials opens


@pytest.mark.parametrize("name", ["robot-router.json5", "ceiling-router.json5"])
def test_acl_denies_by_default_and_allows_named_users_no_wildcard_put(name):
    """Deny by default; every subject's user is in the users file (and on the robot router every user has a
    subject: one without can do nothing); no rule lets a named user put or hold a token on a key with `**` or `$*`,
    since Zenoh allows a message when a rule's key includes the message's, and `**` includes any wildcard put."""
    acl = json5.loads((SECURE / name).read_text())["access_control"]
    assert acl["enabled"] and acl["default_permission"] == "deny"
    named = {u for s in acl["subjects"] for u in s.get("usernames", [])}
    assert named <= set(users()), named - set(users())
    if name.startswith("robot"):
        assert named == set(users()), set(users()) - named
    rules = {r["id"]: r for r in acl["rules"]}
    user_subjects = {s["id"] for s in acl["subjects"] if s.get("usernames")}
    for policy in acl["policies"]:
        if not user_subjects & set(policy["subjects"]):
            continue
        for rule in (rules[r] for r in policy["rules"]):
            if rule["permission"] == "allow" and "ingress" in rule["flows"] \
                    and {"put", "delete", "liveliness_token"} & set(rule["messages"]):
                assert not [k for k in rule["key_exprs"] if "**" in k or "$*" in k], (policy["id"], rule["id"])
