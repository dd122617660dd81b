"""Wire schema: every message round-trips, every kind of bad input raises a SchemaError naming the problem,
and every field is documented in docs/WIRE_SCHEMA.md."""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path

import msgpack
import numpy as np
import pytest

from pdnav_core.errors import ConfigError, InputError
from pdnav_core.schema import (
    CAMERA_KINDS,
    KEY_LAYOUT,
    MAX_PAYLOAD_BYTES,
    MESSAGE_TYPES,
    SCHEMA_VERSION,
    CameraInfo,
    Detections,
    Frame,
    Goal,
    Keys,
    Plan,
    Proposals,
    RobotPose,
    SchemaError,
    ServiceStats,
    Track,
    Tracks,
    check_camera_key,
    decode_any,
)

DOC = Path(__file__).resolve().parents[1] / "docs" / "WIRE_SCHEMA.md"


def _image() -> np.ndarray:
    rng = np.random.default_rng(0)
    return rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)


def _examples() -> list:
    frame = Frame.from_rgb("cam0", 7, 1700000000.5, _image())
    boxes = np.array([[1.0, 2.0, 30.0, 60.0, 0.9]])
    return [
        frame,
        Frame.from_rgb("cam0", 8, 1700000000.6, _image(), encoding="bgr8"),
        CameraInfo("cam0", 1.0, 64, 48, {"fx": 50.0, "fy": 50.0, "cx": 32.0, "cy": 24.0}, np.zeros(5), "static",
                   np.eye(3), np.array([0.0, 0.0, 2.5])),
        Proposals("cam0", 7, 1.0, boxes, {"acf": 0.01}, [5], frame=frame),
        Proposals("cam0", 7, 1.0, np.zeros((0, 5))),
        Detections("cam0", 7, 1.0, 64, 48, boxes, {"acf": 0.01, "verify": 0.02}),
        RobotPose(1.0, 0.5, -1.0, 0.3),
        Tracks(1.0, "cam0", 7, [Track(3, 1.0, 2.0, 0.1, -0.2, np.eye(2) * 0.04)], {"track": 0.001}),
        Goal(1.0, 4.0, 5.0),
        Plan(1.0, 0.9, "ok", np.array([[0.0, 0.0], [1.0, 1.0]]), 1.41, "goal changed", np.array([[1.0, 1.0]])),
        ServiceStats("tracker", "a1", 1.0, 5.0, {"received": 3}, {"received": 3.0}, {"age": {"p50": 1.0}}, {}),
    ]


def _same(a, b) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.allclose(np.asarray(a, float), np.asarray(b, float))
    if isinstance(a, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if hasattr(a, "__dataclass_fields__"):
        return all(_same(getattr(a, f.name), getattr(b, f.name)) for f in fields(a))
    return a == b


@pytest.mark.parametrize("msg", _examples(), ids=lambda m: m.TYPE)
def test_round_trip(msg) -> None:
    back = type(msg).decode(msg.encode())
    assert _same(msg, back)
    assert _same(decode_any(msg.encode()), msg)


@pytest.mark.parametrize("msg", _examples(), ids=lambda m: m.TYPE)
def test_fast_path_reads_every_valid_message_as_the_checking_path_does(msg) -> None:
    from pdnav_core.schema import _DEFAULT_LIMITS, _fast_decode, _unpack

    payload = msg.encode()
    fast = _fast_decode(payload, _DEFAULT_LIMITS)
    assert fast is not None, "a valid message fell back to the checking path"
    checked = type(msg).from_wire({k: v for k, v in _unpack(payload).items() if k not in ("v", "type")})
    assert _same(fast, checked) and type(fast) is type(checked)


def test_what_only_the_checking_path_accepts_still_decodes() -> None:
    from pdnav_core.schema import _DEFAULT_LIMITS, _fast_decode

    odd = _raw({"v": 1.0, "type": "detections", "camera": "c", "seq": 1, "stamp": 1.0, "width": 64, "height": 48,
                "boxes": [[1, 2, 30, 40, True]]})  # v as a float, a bool score: the msgspec types refuse both
    assert _fast_decode(odd, _DEFAULT_LIMITS) is None
    det = Detections.decode(odd)
    assert det.boxes.tolist() == [[1.0, 2.0, 30.0, 40.0, 1.0]] and decode_any(odd).boxes.shape == (1, 5)


def test_frame_image_round_trip() -> None:
    img = _image()
    assert np.array_equal(Frame.from_rgb("c", 0, 0.0, img, encoding="bgr8").rgb(), img)
    red = np.zeros((48, 64, 3), np.uint8)
    red[:, :, 0] = 200
    jpeg = Frame.decode(Frame.from_rgb("c", 0, 0.0, red, quality=95).encode()).rgb()
    assert jpeg.shape == red.shape and np.abs(jpeg.astype(int) - red).max() < 8


def _raw(obj: dict) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def _frame_map(**change) -> dict:
    obj = {"v": SCHEMA_VERSION, "type": "frame", **Frame.from_rgb("cam0", 1, 1.0, _image()).to_wire()}
    obj.update(change)
    return obj


@pytest.mark.parametrize(
    ("payload", "needle"),
    [
        (b"", "empty payload"),
        (_raw(_frame_map())[:-100], "truncated msgpack"),
        (b"\xc1\xc1\xc1", "malformed"),
        (_raw([1, 2, 3]), "map at top level"),
        (_raw(_frame_map(v=SCHEMA_VERSION + 1)), "unsupported schema version"),
        (_raw({k: v for k, v in _frame_map().items() if k != "v"}), "unsupported schema version None"),
        (_raw(_frame_map(type="goal")), "expected a 'frame' message"),
        (_raw({k: v for k, v in _frame_map().items() if k != "seq"}), "missing field 'seq'"),
        (_raw(_frame_map(seq=-1)), "frame.seq"),
        (_raw(_frame_map(seq=True)), "frame.seq"),
        (_raw(_frame_map(stamp=float("nan"))), "finite"),
        (_raw(_frame_map(camera="a/b")), "frame.camera"),
        (_raw(_frame_map(encoding="png")), "frame.encoding"),
        (_raw(_frame_map(encoding="bgr8")), "needs 9216 bytes"),
        (_raw(_frame_map(data="text")), "binary data"),
        (b"\x00" * (MAX_PAYLOAD_BYTES + 1), "exceeds the limit"),
    ],
)
def test_bad_frames(payload: bytes, needle: str) -> None:
    with pytest.raises(SchemaError, match=needle):
        Frame.decode(payload)


def test_fifty_megabytes_rejected_before_unpacking() -> None:
    with pytest.raises(SchemaError, match="exceeds the limit"):
        decode_any(b"\x00" * 50_000_000)


def test_corrupt_jpeg_is_a_schema_error() -> None:
    frame = Frame.from_rgb("cam0", 1, 1.0, _image())
    frame.data = frame.data[:20] + b"\x00" * 50
    with pytest.raises(SchemaError, match="corrupt JPEG"):
        Frame.decode(frame.encode()).rgb()
    assert issubclass(SchemaError, InputError)


@pytest.mark.parametrize(
    ("msg", "needle"),
    [
        ({"type": "detections", "camera": "c", "seq": 1, "stamp": 1.0, "width": 4, "height": 4,
          "boxes": [[1, 2, 3]]}, "n x 5"),
        ({"type": "detections", "camera": "c", "seq": 1, "stamp": 1.0, "width": 4, "height": 4,
          "boxes": [[1, 2, 3, 4, float("inf")]]}, "NaN or infinite"),
        ({"type": "tracks", "stamp": 1.0, "camera": "c", "seq": 1, "tracks": [{"id": 1}]}, r"tracks\[0\]: missing"),
        ({"type": "camera_info", "camera": "c", "stamp": 1.0, "width": 4, "height": 4, "intrinsics": {"fx": 1.0},
          "distortion": [], "mount": "static", "rotation": np.eye(3).tolist(), "translation": [0, 0, 1]},
         "missing"),
        ({"type": "nonsense"}, "unknown message type"),
        ({"type": "goal", "stamp": 1.0, "x": "1", "y": 2.0}, "goal.x"),
    ],
)
def test_bad_fields(msg: dict, needle: str) -> None:
    with pytest.raises(SchemaError, match=needle):
        decode_any(_raw({"v": SCHEMA_VERSION, **msg}))


def test_camera_info_carries_a_calibration() -> None:
    from pdnav_core.geometry.calibration import make_calibration

    cal = make_calibration(64, 48, {"fx": 50.0, "fy": 51.0, "cx": 32.0, "cy": 24.0}, [0.1, 0.0, 0.0, 0.0, 0.0],
                           "robot", [[0, 0, 1], [-1, 0, 0], [0, -1, 0]], [0.2, 0.0, 1.1])
    back = CameraInfo.decode(CameraInfo.from_calibration("cam0", 1.0, cal).encode()).calibration()
    assert back.mount == "robot" and np.array_equal(back.camera.matrix, cal.camera.matrix)
    assert (back.camera.width, back.camera.height) == (64, 48)
    assert np.array_equal(back.camera.distortion, cal.camera.distortion)
    assert np.array_equal(back.pose.rotation, cal.pose.rotation)
    assert np.array_equal(back.pose.translation, cal.pose.translation)
    singular = CameraInfo("cam0", 1.0, 64, 48, {"fx": 50.0, "fy": 50.0, "cx": 32.0, "cy": 24.0}, np.zeros(0),
                          "static", np.zeros((3, 3)), np.array([0.0, 0.0, 2.5]))
    with pytest.raises(ConfigError, match="camera_info cam0"):
        CameraInfo.decode(singular.encode()).calibration()


def test_keys_layout_and_wrong_key() -> None:
    keys = Keys(site="lab", prefix="pdnav")
    assert keys.cam("c1", "frame") == "pdnav/lab/cam/c1/frame"
    assert keys.cam("*", "detections") == "pdnav/lab/cam/*/detections"
    assert keys.tracks == "pdnav/lab/tracks"
    assert (keys.pose, keys.goal, keys.plan) == ("pdnav/lab/robot/pose", "pdnav/lab/robot/goal", "pdnav/lab/robot/plan")
    assert keys.stats("tracker", "a") == "pdnav/lab/stats/tracker/a"
    assert keys.alive("tracker", "a") == "pdnav/lab/alive/tracker/a"
    assert keys.camera_of("pdnav/lab/cam/c1/info") == "c1"
    with pytest.raises(SchemaError, match="not a"):
        keys.camera_of("pdnav/lab/cam/c1/bogus")
    frame = Frame.from_rgb("c2", 1, 1.0, _image())
    with pytest.raises(SchemaError, match="for camera 'c2'"):
        check_camera_key(keys, "pdnav/lab/cam/c1/frame", frame)
    with pytest.raises(SchemaError):
        Keys(site="a*b")
    with pytest.raises(SchemaError):
        keys.cam("c1", "video")


def test_every_field_is_documented() -> None:
    text = DOC.read_text(encoding="utf-8")
    for name, cls in {**MESSAGE_TYPES, "track": Track}.items():
        assert f"`{name}`" in text, f"message type {name} not documented"
        for f in fields(cls):
            assert f"| `{f.name}` |" in text, f"{name}.{f.name} not documented in {DOC.name}"


def test_committed_doc_is_the_generated_one() -> None:
    from pdnav_core.schema_doc import DOC_PATH, render

    assert DOC_PATH == DOC
    assert DOC.read_text(encoding="utf-8") == render(), "docs/WIRE_SCHEMA.md is stale: run python -m pdnav_core.schema_doc"


def test_key_layout_matches_the_keys() -> None:
    keys = Keys()
    built = {keys.cam("c", kind).replace("/cam/c/", "/cam/<camera>/") for kind in CAMERA_KINDS}
    built |= {keys.tracks, keys.pose, keys.goal, keys.plan, keys.stats("<service>", "<instance>"),
              keys.alive("<service>", "<instance>")}
    assert {f"{keys.root}/{spec.key}" for spec in KEY_LAYOUT} == built
    assert all(spec.message is None or spec.message in MESSAGE_TYPES for spec in KEY_LAYOUT)
