"""The viewer (services/viewer.py) on a live pipeline, looked at in headless Chromium.

The pipeline is real services on a local router (ingest of TUD-Stadtmitte, tracker, planner, viewer), with
one stand-in: the detector stage is ``GtDetector``, which answers every frame with its MOTChallenge ground-truth
boxes, so the test does not depend on trained models and knows what must be drawn. Chromium is driven over
the DevTools protocol on a pipe (``--remote-debugging-pipe``: no extra library, no port); what the page drew
is read from its data-* counters and checked in the screenshot, which is kept under artifacts/.
"""

from __future__ import annotations

import base64
import json
import os
import shutil
import subprocess
import tempfile
import threading
import time
import urllib.request
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from pdnav_core.io.mot import read_detections
from helpers import wait_until
from pdnav_core.schema import Detections, Frame, Keys
from services.common import free_port
from pdnav.launch import Launcher
from pdnav.pipeline import DEMO_DIR

REPO = Path(__file__).resolve().parents[1]
ARTIFACTS = REPO / "artifacts"
CHROMIUM = "/usr/bin/chromium"
CALIBRATION = DEMO_DIR / "tud_stadtmitte_calibration.yaml"
MAP = DEMO_DIR / "tud_stadtmitte_map.yaml"
PLANNER_ARGS = ["--map", str(MAP), "--start=2,1,0", "--goal=18,12"]
BOX_BGR = (60, 220, 60)  # the page's box colour #3cdc3c
PLAN_BGR = (53, 57, 229)  # the page's plan colour #e53935


# ------------------------------------------------------------------------------------------- helpers
class GtDetector:
    """Stand-in for the proposal + verifier stages: publishes each frame's ground-truth boxes as Detections."""

    def __init__(self, session: Any, keys: Keys, sequence: Path, cameras: tuple[str, ...] = ()) -> None:
        """``cameras``: publishers declared now, before any frame: a put right after a publisher's declaration
        reached the tracker but not a wildcard subscriber (the recorder) once, so streams that a test counts
        exactly declare theirs ahead."""
        import zenoh

        self.gt = read_detections(sequence / "gt" / "gt.txt")
        self.n_frames = len(list((sequence / "img1").glob("*.jpg")))
        self.keys = keys
        self.session = session
        self.published = 0
        self.pubs: dict[str, Any] = {cam: session.declare_publisher(keys.cam(cam, "detections")) for cam in cameras}
        self.sub = session.declare_subscriber(keys.cam("*", "frame"), zenoh.handlers.FifoChannel(256))
        self.thread = threading.Thread(target=self._loop, daemon=True)
        self.thread.start()

    def _loop(self) -> None:
        import zenoh

        while True:
            try:
                sample = self.sub.handler.recv()
            except zenoh.ZError:
                return
            frame = Frame.decode(sample.payload.to_bytes())
            boxes = self.gt.get(frame.seq % self.n_frames + 1, np.zeros((0, 5)))
            pub = self.pubs.get(frame.camera)
            if pub is None:
                key = self.keys.cam(frame.camera, "detections")
                pub = self.pubs[frame.camera] = self.session.declare_publisher(key)
            pub.put(Detections(frame.camera, frame.seq, frame.stamp, frame.width, frame.height, boxes,
                               {"gt": 0.0}).encode())
            self.published += 1

    def close(self) -> None:
        self.sub.undeclare()
        self.thread.join(timeout=5)


class Chromium:
    """Headless Chromium driven over the DevTools protocol on a pipe (fds 3 and 4, NUL-separated JSON)."""

    def __init__(self, url: str, size: tuple[int, int] = (1400, 1100)) -> None:
        if not Path(CHROMIUM).is_file():
            if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
                pytest.fail(f"{CHROMIUM} missing in CI (make test installs the chromium package)")
            pytest.skip(f"{CHROMIUM} missing (apt-get install chromium)")
        self.profile = tempfile.mkdtemp(prefix="pdnav-chromium-")
        ours_r, theirs_w = os.pipe()
        theirs_r, ours_w = os.pipe()

        def child() -> None:  # Chromium reads commands on fd 3 and writes replies on fd 4
            a, b = os.dup(theirs_r), os.dup(theirs_w)
            os.dup2(a, 3)
            os.dup2(b, 4)

        args = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                "--disable-background-networking", "--disable-component-update", "--disable-sync",
                f"--user-data-dir={self.profile}", "--remote-debugging-pipe", f"--window-size={size[0]},{size[1]}",
                "--hide-scrollbars", url]
        self.log = open(Path(self.profile) / "chromium.log", "wb")
        self.proc = subprocess.Popen(args, preexec_fn=child, close_fds=False, stdout=self.log, stderr=self.log)
        os.close(theirs_r)
        os.close(theirs_w)
        self._rd = os.fdopen(ours_r, "rb", buffering=0)
        self._wr = os.fdopen(ours_w, "wb", buffering=0)
        self._buf = b""
        self._id = 0
        targets = self.send("Target.getTargets")["targetInfos"]
        page = next(t for t in targets if t["type"] == "page")
        self.session = self.send("Target.attachToTarget", {"targetId": page["targetId"], "flatten": True})["sessionId"]

    def send(self, method: str, params: dict | None = None, session: str | None = None) -> dict:
        self._id += 1
        msg: dict[str, Any] = {"id": self._id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        self._wr.write(json.dumps(msg).encode() + b"\0")
        while True:
            while b"\0" not in self._buf:
                chunk = self._rd.read(1 << 16)
                if not chunk:
                    raise RuntimeError(f"chromium closed the DevTools pipe; log in {self.profile}")
                self._buf += chunk
            raw, self._buf = self._buf.split(b"\0", 1)
            reply = json.loads(raw)
            if reply.get("id") == self._id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply["result"]

    def eval(self, expression: str) -> Any:
        """The value of a JavaScript expression in the page (None while it throws, e.g. before load)."""
        result = self.send("Runtime.evaluate", {"expression": expression, "returnByValue": True}, self.session)
        return None if "exceptionDetails" in result else result["result"].get("value")

    def wait_for(self, expression: str, timeout: float, what: str) -> Any:
        deadline = time.time() + timeout
        while time.time() < deadline:
            value = self.eval(expression)
            if value:
                return value
            time.sleep(0.2)
        raise AssertionError(f"page never showed {what} within {timeout:.0f} s; page state: {self.page_state()}")

    def page_state(self) -> Any:
        return self.eval(PAGE_STATE)

    def screenshot(self, path: Path) -> np.ndarray:
        data = base64.b64decode(self.send("Page.captureScreenshot", {"format": "png"}, self.session)["data"])
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
        return cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)

    def close(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.log.close()
        self._rd.close()
        self._wr.close()
        shutil.rmtree(self.profile, ignore_errors=True)


PAGE_STATE = """(() => {
  const cam = document.querySelector('figure.camera');
  const floor = document.getElementById('floor').dataset;
  const stats = document.getElementById('stats').dataset;
  return {state: document.body.dataset.state, waiting: document.getElementById('waiting').textContent,
          waitingShown: !document.getElementById('waiting').classList.contains('hidden'),
          camera: cam ? {...cam.dataset} : null, floor: {...floor}, stats: {...stats},
          rows: [...document.querySelectorAll('#stats tbody tr')].map(r => [...r.cells].map(c => c.textContent))};
})()"""


def get_json(url: str) -> Any:
    with urllib.request.urlopen(url, timeout=5) as r:
        return json.loads(r.read())


def colour_pixels(img: np.ndarray, bgr: tuple[int, int, int], tol: int = 12) -> int:
    return int(np.all(np.abs(img.astype(int) - np.array(bgr)) <= tol, axis=2).sum())


def start_viewer(launcher: Launcher, port: int, extra: list[str] | None = None) -> str:
    launcher.start("viewer", ["--port", str(port), *(extra or [])])
    launcher.wait_alive(["viewer"], timeout=60)
    url = f"http://127.0.0.1:{port}/"
    assert wait_until(lambda: _reachable(url + "api/state"), 20), "timed out waiting for the viewer's HTTP server"
    return url


def _reachable(url: str) -> bool:
    try:
        get_json(url)
        return True
    except OSError:
        return False


# --------------------------------------------------------------------------------------------- tests
@pytest.mark.timeout(90)
def test_viewer_without_data_shows_waiting_state(tmp_path):
    with Launcher(tmp_path / "logs", site="viewer-empty") as launcher:
        heard: set[str] = set()
        sub = launcher.session.declare_subscriber(f"{launcher.keys.root}/**", lambda s: heard.add(str(s.key_expr)))
        url = start_viewer(launcher, free_port())
        state = get_json(url + "api/state")
        assert state["waiting"] == ["frames", "tracks", "plan"]
        browser = Chromium(url)
        try:
            browser.wait_for("document.body.dataset.state === 'waiting'", 20, "the waiting state")
            page = browser.page_state()
            assert page["waitingShown"]
            assert page["waiting"] == "waiting for frames, tracks, plan…"
            assert "waiting for frames" in browser.eval("document.getElementById('cameras').textContent")
            assert "waiting for tracks" in browser.eval("document.getElementById('floor-note').textContent")
            # its own liveliness token and stats make the viewer the one row of the services table
            browser.wait_for("document.getElementById('stats').dataset.alive === '1'", 10, "the viewer's own row")
            shot = browser.screenshot(ARTIFACTS / "viewer-waiting.png")
        finally:
            browser.close()
        own_stats = launcher.keys.stats("viewer", "viewer")
        assert wait_until(lambda: own_stats in heard, 10), \
            "timed out waiting for the viewer's own stats (published every second)"
        sub.undeclare()
    assert heard == {launcher.keys.stats("viewer", "viewer")}  # it publishes its own stats and nothing else
    assert shot.shape[0] > 300 and shot.std() > 5  # something is drawn, not a blank page
    assert colour_pixels(shot, BOX_BGR) == 0  # no boxes drawn


@pytest.mark.timeout(150)
def test_viewer_shows_live_pipeline(tmp_path, shared):
    sequence = shared / "datasets" / "mot15" / "TUD-Stadtmitte"
    from conftest import require_path

    require_path(sequence)
    port = free_port()
    with Launcher(tmp_path / "logs", site="viewer-live") as launcher:
        launcher.start("tracker", ["--calibration", str(CALIBRATION)])
        launcher.start("planner", PLANNER_ARGS)
        url = start_viewer(launcher, port, ["--map", str(MAP)])  # calibration comes from cam0/info
        launcher.wait_alive(["tracker", "planner"], timeout=90)
        detector = GtDetector(launcher.session, launcher.keys, sequence)
        try:
            launcher.start("ingest", [str(sequence), "--camera", "cam0", "--calibration",
                                      str(CALIBRATION), "--pace", "realtime", "--loop"])
            browser = Chromium(url)
            try:
                browser.wait_for(
                    "(() => { const c = document.querySelector('figure.camera'); const f = "
                    "document.getElementById('floor').dataset; return c && +c.dataset.boxes > 0 && "
                    "+c.dataset.labels > 0 && +f.tracks > 0 && +f.ellipses > 0 && +f.arrows > 0 && "
                    "+f.pathPoints >= 2 && f.robot === '1' && f.goal === '1' && f.map === '1'; })()",
                    60, "boxes, track ids, tracks, ellipses, arrows, the path, the robot and the map")
                browser.wait_for("+document.getElementById('stats').dataset.alive >= 4", 20,
                                 "ingest, tracker, planner and viewer alive")
                before = browser.page_state()
                time.sleep(2.5)
                after = browser.page_state()
                shot = browser.screenshot(ARTIFACTS / "viewer-live.png")
                state = get_json(url + "api/state")
            finally:
                browser.close()
            cam = state["cameras"][0]
            with urllib.request.urlopen(url + cam["frame"], timeout=5) as r:
                jpeg = r.read()
        finally:
            detector.close()

    assert after["state"] == "live" and not after["waitingShown"]
    assert int(after["stats"]["updates"]) > int(before["stats"]["updates"])  # stats keep coming
    assert int(after["camera"]["framesDrawn"]) > int(before["camera"]["framesDrawn"])
    assert int(after["camera"]["seq"]) != int(before["camera"]["seq"])
    services = {row[0] for row in after["rows"] if row[2] == "yes"}
    assert {"ingest", "tracker", "planner", "viewer"} <= services
    # boxes in the picture are the ground truth of the frame shown; the frame is ingest's JPEG, byte for byte
    seq = cam["seq"]
    frame_file = sequence / "img1" / f"{seq % detector.n_frames + 1:06d}.jpg"
    assert jpeg == frame_file.read_bytes()
    np.testing.assert_allclose(cam["boxes"], detector.gt[seq % detector.n_frames + 1])
    assert state["floor"]["plan"]["status"] == "ok"
    # the screenshot shows box outlines (green) and the planned path (red)
    assert colour_pixels(shot, BOX_BGR) > 200
    assert colour_pixels(shot, PLAN_BGR) > 200  # the legend's red glyphs are < 50 px
