"""The viewer's state and HTTP endpoints without Zenoh: messages in through the handlers, JSON and JPEG out."""

from __future__ import annotations

import json
import urllib.error
import urllib.request

import cv2
import msgpack
import numpy as np
import pytest

from pdnav_core.geometry.calibration import load_calibrations
from pdnav_core.schema import (CameraInfo, Detections, Frame, Goal, Keys, LimitError, Plan, RobotPose, SchemaError,
                               Track, Tracks)
from pdnav_core.stream.display import (DEFAULT_MAX_CAMERAS, HELD_FRAMES, MAX_SERVICE_ROWS, ViewerLimits,
                                       ViewerState, load_floor_map)
from services.common import Stats, free_port
from pdnav.pipeline import DEMO_DIR
from services.viewer_http import HttpHooks, start_http

KEYS = Keys(site="unit")
CAL = DEMO_DIR / "tud_stadtmitte_calibration.yaml"
MAP = DEMO_DIR / "tud_stadtmitte_map.yaml"
RGB = np.dstack([*np.meshgrid(np.arange(64) * 4, np.arange(48) * 5), np.full((48, 64), 90)]).astype(np.uint8)


def frame(seq: int, encoding: str = "jpeg") -> bytes:
    return Frame.from_rgb("cam0", seq, 100.0 + seq, RGB, encoding).encode()


def dets(seq: int, n: int = 2) -> bytes:
    boxes = np.array([[10.0 + i, 5.0, 8.0, 20.0, 0.9] for i in range(n)])
    return Detections("cam0", seq, 100.0 + seq, 64, 48, boxes).encode()


def tracks(seq: int) -> bytes:
    return Tracks(100.0 + seq, "cam0", seq, [Track(7, 12.0, 4.0, 0.5, -0.2, np.diag([0.04, 0.01]))]).encode()


def fed_state() -> ViewerState:
    state = ViewerState(KEYS)
    cam = KEYS.cam("cam0", "frame")
    for seq in range(5):
        state.on_frame(cam, frame(seq))
    state.on_detections(KEYS.cam("cam0", "detections"), dets(3))
    state.on_detections(KEYS.cam("cam0", "detections"), dets(4, 1))
    state.on_tracks(KEYS.tracks, tracks(3))
    return state


def test_empty_state_waits_for_frames_tracks_and_plan():
    snap = ViewerState(KEYS).snapshot()
    assert snap["waiting"] == ["frames", "tracks", "plan"]
    assert snap["cameras"] == [] and snap["services"] == [] and snap["floor"]["tracks"] == []


def test_camera_shows_the_newest_frame_its_tracks_belong_to():
    state = fed_state()
    cam = state.snapshot()["cameras"][0]
    # frame 4 and its detections arrived, but the newest tracks are of frame 3: frame 3 is shown, with its boxes
    assert cam["seq"] == 3 and len(cam["boxes"]) == 2 and cam["frame"] == "api/frame/cam0?seq=3"
    assert state.snapshot()["waiting"] == ["plan"]
    assert state.frame_bytes("cam0", 3) == Frame.decode(frame(3)).data  # the published JPEG, untouched
    assert state.frame_bytes("cam0", None) == Frame.decode(frame(4)).data
    assert state.frame_bytes("cam0", 99) is None and state.frame_bytes("nope", None) is None


def test_held_frames_are_bounded_and_a_restarted_source_starts_afresh():
    state = ViewerState(KEYS)
    for seq in range(HELD_FRAMES + 10):
        state.on_frame(KEYS.cam("cam0", "frame"), frame(seq))
    assert len(state.cameras["cam0"].frames) == HELD_FRAMES
    state.on_frame(KEYS.cam("cam0", "frame"), frame(0))
    assert list(state.cameras["cam0"].frames) == [0]


def test_bgr8_frames_are_encoded_to_jpeg_on_request():
    state = ViewerState(KEYS)
    state.on_frame(KEYS.cam("cam0", "frame"), frame(0, "bgr8"))
    jpeg = state.frame_bytes("cam0", 0)
    img = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
    assert img.shape == (48, 64, 3) and np.abs(img[:, :, ::-1].astype(int) - RGB).mean() < 40


def test_track_ids_are_placed_at_the_feet_with_the_camera_info():
    from pdnav_core.geometry.floor import project_boxes

    cal = load_calibrations(CAL)["cam0"]
    feet = project_boxes(cal.camera, cal.pose, np.array([[300.0, 200.0, 40.0, 200.0], [0.0, 0.0, 10.0, 10.0]]))
    assert feet.valid[0] and not feet.valid[1]  # the second box's feet are above the horizon
    state = ViewerState(KEYS)
    state.on_frame(KEYS.cam("cam0", "frame"), frame(0))
    people = [Track(4, *feet.xy[0], 0.0, 0.0, np.eye(2)), Track(5, -100.0, 0.0, 0.0, 0.0, np.eye(2))]
    state.on_tracks(KEYS.tracks, Tracks(100.0, "cam0", 0, people).encode())
    assert state.snapshot()["cameras"][0]["labels"] == []  # no calibration yet
    info = CameraInfo.from_calibration("cam0", 1.0, cal)
    state.on_info(KEYS.cam("cam0", "info"), info.encode())
    (label,) = state.snapshot()["cameras"][0]["labels"]  # track 5 is out of the picture
    assert label["id"] == 4
    np.testing.assert_allclose([label["u"], label["v"]], [320.0, 400.0], atol=0.5)


def test_floor_plan_pose_goal_and_stats():
    state = fed_state()
    path = np.array([[2.0, 1.0], [10.0, 6.0], [18.0, 12.0]])
    state.on_plan(KEYS.plan, Plan(1.0, 1.0, "ok", path, 4.2, "goal changed", np.array([[18.0, 12.0]])).encode())
    state.on_pose(KEYS.pose, RobotPose(1.0, 2.0, 1.0, 0.3).encode())
    state.on_goal(KEYS.goal, Goal(1.0, 18.0, 12.0).encode())
    stats = Stats()
    stats.count("processed", 5)
    state.on_stats(KEYS.stats("tracker", "t0"), stats.snapshot("tracker", "t0").encode())
    state.on_alive(KEYS.alive("tracker", "t0"), True)
    state.on_alive(KEYS.alive("planner", "p0"), True)
    state.on_alive(KEYS.alive("planner", "p0"), False)
    snap = state.snapshot()
    floor = snap["floor"]
    assert snap["waiting"] == []
    assert floor["plan"]["status"] == "ok" and len(floor["plan"]["waypoints"]) == 3
    assert floor["pose"] == {"x": 2.0, "y": 1.0, "theta": 0.3} and floor["goal"] == {"x": 18.0, "y": 12.0}
    assert floor["tracks"] == [{"id": 7, "x": 12.0, "y": 4.0, "vx": 0.5, "vy": -0.2, "cov": [[0.04, 0.0], [0.0, 0.01]]}]
    (row,) = snap["services"]
    assert (row["service"], row["instance"], row["alive"], row["counters"]["processed"]) == ("tracker", "t0", True, 5)
    json.dumps(snap)  # plain JSON


def test_bad_messages_are_schema_errors_and_change_nothing():
    state = fed_state()
    before = state.snapshot()
    with pytest.raises(SchemaError):
        state.on_frame(KEYS.cam("cam0", "frame"), b"\xc1garbage")
    with pytest.raises(SchemaError):  # a frame of cam0 on cam1's key
        state.on_frame(KEYS.cam("cam1", "frame"), frame(9))
    with pytest.raises(SchemaError):
        state.on_tracks(KEYS.tracks, msgpack.packb({"v": 1, "type": "tracks", "stamp": 1.0}))
    with pytest.raises(SchemaError):
        state.on_alive("pdnav/unit/alive/only-one-part", True)
    after = state.snapshot()
    for snap in (before, after):  # ages move with the clock
        del snap["floor"]["tracks_age_ms"]
        for cam in snap["cameras"]:
            del cam["age_ms"]
    assert after["cameras"] == before["cameras"] and after["floor"] == before["floor"]


def test_http_endpoints_and_no_path_escape():
    floor_map, png = load_floor_map(str(MAP))
    state = fed_state()
    state.floor_map = floor_map
    port = free_port()
    served = []
    server = start_http(state, "127.0.0.1", port, png, hooks=HttpHooks(count=served.append))
    base = f"http://127.0.0.1:{port}/"

    def get(path: str) -> tuple[int, str, bytes]:
        try:
            with urllib.request.urlopen(base + path, timeout=5) as r:
                return r.status, r.headers["Content-Type"], r.read()
        except urllib.error.HTTPError as exc:
            return exc.code, "", b""

    try:
        status, ctype, body = get("")
        assert status == 200 and ctype.startswith("text/html") and b"static/viewer.js" in body
        assert get("static/viewer.js")[0] == 200 and get("static/viewer.css")[0] == 200
        status, ctype, body = get("api/state")
        assert status == 200 and ctype == "application/json"
        assert json.loads(body)["floor"]["map"]["width"] == floor_map["width"]
        status, ctype, body = get("api/frame/cam0?seq=3")
        assert (status, ctype) == (200, "image/jpeg") and body == Frame.decode(frame(3)).data
        assert get("api/frame/cam0?seq=77")[0] == 404
        status, ctype, body = get("api/map.png")
        assert status == 200 and ctype == "image/png" and body == png
        for bad in ("static/../viewer.py", "static/%2e%2e/recording.py", "static/nothere.js", "etc/passwd"):
            assert get(bad)[0] == 404, bad
        assert served.count("served") >= 10
    finally:
        server.shutdown()
        server.server_close()


# ------------------------------------------------------------------------------------ bounded memory
def junk_frame(camera: str, seq: int = 0, size: int = 16) -> bytes:
    return Frame.from_rgb(camera, seq, 1.0, np.zeros((size, size, 3), np.uint8), "bgr8").encode()


def test_camera_names_are_capped_and_the_real_camera_keeps_its_state():
    """Issue 11 item 3: the viewer kept 48 frames for every camera name it ever saw, with no cap on names."""
    counted = Stats()
    state = ViewerState(KEYS, count=counted.count)
    for i in range(300):  # a flood of new names among the real camera's messages
        state.on_frame(KEYS.cam(f"junk{i}", "frame"), junk_frame(f"junk{i}"))
        if i % 10 == 0:
            state.on_frame(KEYS.cam("cam0", "frame"), frame(i // 10))
    state.on_detections(KEYS.cam("cam0", "detections"), dets(29))
    state.on_tracks(KEYS.tracks, tracks(29))
    assert len(state.cameras) == DEFAULT_MAX_CAMERAS
    assert counted.counters["cameras_evicted"] == 300 + 1 - DEFAULT_MAX_CAMERAS
    assert state.frame_bytes_held == sum(c.frame_bytes for c in state.cameras.values())
    cam = next(c for c in state.snapshot()["cameras"] if c["camera"] == "cam0")
    assert cam["seq"] == 29 and len(cam["boxes"]) == 2 and state.frame_bytes("cam0", 29) == Frame.decode(frame(29)).data


def test_frame_memory_is_capped_over_all_cameras_and_each_keeps_its_newest_frame():
    counted = Stats()
    size = 40  # bgr8 frames of 40x40x3 = 4800 bytes
    limits = ViewerLimits(max_cameras=4, frame_memory=4 * 3 * 4800)  # a share of 3 frames per camera
    state = ViewerState(KEYS, limits=limits, count=counted.count)
    for seq in range(30):
        state.on_frame(KEYS.cam("big", "frame"), junk_frame("big", seq, size))  # one camera may use it all
    assert state.frame_bytes_held == 12 * 4800 and list(state.cameras["big"].frames) == list(range(18, 30))
    for seq in range(5):
        for name in ("a", "b", "c"):
            state.on_frame(KEYS.cam(name, "frame"), junk_frame(name, seq, size))
    assert state.frame_bytes_held <= limits.frame_memory
    assert state.frame_bytes_held == sum(len(f.data) for c in state.cameras.values() for f in c.frames.values())
    for name, cam in state.cameras.items():  # shared fairly, and every camera's newest frame is still there
        assert len(cam.frames) == 3 and next(reversed(cam.frames)) == (29 if name == "big" else 4)
    assert counted.counters["frames_evicted"] == 30 + 15 - 12  # 45 frames came, 12 fit
    with pytest.raises(LimitError, match="frame_memory|per camera") as err:  # larger than a camera's share
        state.on_frame(KEYS.cam("a", "frame"), junk_frame("a", 5, 80))
    assert err.value.reason == "frame_memory" and next(reversed(state.cameras["a"].frames)) == 4


def test_service_rows_are_capped_and_the_newest_stay():
    counted = Stats()
    state = ViewerState(KEYS, count=counted.count)
    for i in range(MAX_SERVICE_ROWS + 20):
        state.on_stats(KEYS.stats("tracker", f"t{i}"), Stats().snapshot("tracker", f"t{i}").encode())
        state.on_alive(KEYS.alive("tracker", f"t{i}"), True)
    rows = state.snapshot()["services"]
    assert len(rows) == MAX_SERVICE_ROWS and counted.counters["services_evicted"] == 40
    assert {r["instance"] for r in rows} == {f"t{i}" for i in range(20, MAX_SERVICE_ROWS + 20)}
    assert all(r["alive"] and "counters" in r for r in rows)
