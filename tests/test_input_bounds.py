"""Bounds before work (issue 11, item 3): a frame's size is read from its JPEG header and checked before it is
decoded; a proposals or detections message with too many boxes is refused before its boxes (or frame) are
parsed; boxes outside the image are refused or clipped; every refusal is counted by reason; the verifier's
memory does not grow with the number of proposals; and the real proposal and verifier services keep making
the same output for a real frame after each kind of refusal."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import cv2
import msgpack
import numpy as np
import pytest

from pdnav_core import schema
from pdnav_core.errors import ConfigError, InputError
from pdnav_core.io.jpeg import jpeg_header
from pdnav_core.paths import MODELS_DIR
from pdnav_core.schema import (
    DEFAULT_MAX_BOXES,
    Detections,
    Frame,
    Limits,
    LimitError,
    Proposals,
    SchemaError,
)

REPO = Path(__file__).resolve().parents[1]


def _jpeg(width: int, height: int, *params: int, gray: bool = False) -> bytes:
    rng = np.random.default_rng(width * 7 + height)
    img = rng.integers(0, 255, (height, width) if gray else (height, width, 3), dtype=np.uint8)
    ok, buf = cv2.imencode(".jpg", img, list(params))
    assert ok
    return buf.tobytes()


def _with_size(jpeg: bytes, width: int, height: int) -> bytes:
    """The JPEG with its baseline frame header claiming ``width`` x ``height`` (the scan data unchanged)."""
    sof = jpeg.index(b"\xff\xc0")
    return jpeg[:sof + 5] + height.to_bytes(2, "big") + width.to_bytes(2, "big") + jpeg[sof + 9:]


def _frame(data: bytes, width: int, height: int, seq: int = 1) -> Frame:
    return Frame("cam0", seq, 1.0, width, height, "jpeg", data)


# ----------------------------------------------------------------------------------------- JPEG header
@pytest.mark.parametrize(
    ("width", "height", "params", "gray"),
    [
        (64, 48, (), False),
        (641, 479, (cv2.IMWRITE_JPEG_PROGRESSIVE, 1), False),
        (33, 1000, (cv2.IMWRITE_JPEG_OPTIMIZE, 1, cv2.IMWRITE_JPEG_RST_INTERVAL, 2), False),
        (17, 9, (), True),
    ],
    ids=["baseline", "progressive", "optimized-restarts", "gray"],
)
def test_jpeg_header_gives_the_decoded_size(width: int, height: int, params: tuple, gray: bool) -> None:
    data = _jpeg(width, height, *params, gray=gray)
    header = jpeg_header(data)
    decoded = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    assert (header.height, header.width) == decoded.shape[:2] == (height, width)
    assert header.components == (1 if gray else 3)


def test_jpeg_header_skips_other_segments_and_fill_bytes() -> None:
    data = _jpeg(40, 30)
    exif = b"\xff\xe1" + (2 + 5000).to_bytes(2, "big") + b"Exif\x00\x00" + bytes(4994)  # holds 0xFF 0xC0 nowhere
    comment = b"\xff\xfe" + (2 + 6).to_bytes(2, "big") + b"\xff\xc0\x01\x02\x03\x04"  # a fake SOF inside a comment
    padded = data[:2] + exif + comment + b"\xff\xff\xff" + data[2:]  # fill bytes before APP0's marker
    header = jpeg_header(padded)
    assert (header.width, header.height) == (40, 30)
    assert cv2.imdecode(np.frombuffer(padded, np.uint8), cv2.IMREAD_COLOR).shape == (30, 40, 3)


def test_jpeg_header_errors_are_input_errors_for_every_truncation() -> None:
    data = _jpeg(64, 48)
    sof = data.index(b"\xff\xc0")
    sof_end = sof + 2 + int.from_bytes(data[sof + 2:sof + 4], "big")
    for n in range(sof_end):  # every prefix that ends before the frame header segment is complete
        with pytest.raises(InputError):
            jpeg_header(data[:n])
    assert jpeg_header(data[:sof_end]).width == 64
    with pytest.raises(InputError, match="not a JPEG"):
        jpeg_header(b"\x89PNG\r\n\x1a\n" + bytes(100))
    with pytest.raises(InputError, match="before any frame header"):
        jpeg_header(b"\xff\xd8\xff\xda\x00\x08" + bytes(20))  # scan data with no SOF
    with pytest.raises(InputError, match="DNL"):
        jpeg_header(_with_size(data, 64, 0))


# ------------------------------------------------------------------------------------ frames, pixels
@pytest.fixture
def no_decoding(monkeypatch: pytest.MonkeyPatch) -> None:
    """Fail the test if a JPEG gets decoded: refusals must come before any decoding work."""

    def refuse(*_args: object) -> None:
        raise AssertionError("the JPEG was decoded")

    monkeypatch.setattr(cv2, "imdecode", refuse)


def test_an_8000_pixel_jpeg_claiming_64x64_is_refused_before_decoding(no_decoding: None) -> None:
    big = _with_size(_jpeg(64, 64), 8000, 8000)
    frame = Frame.decode(_frame(big, 64, 64).encode())  # the declared size is fine
    with pytest.raises(LimitError, match="JPEG header says 8000x8000, message says 64x64") as err:
        frame.rgb()
    assert err.value.reason == "frame_size_mismatch"


def test_a_frame_declared_over_the_pixel_limit_is_refused_at_decode(no_decoding: None) -> None:
    big = _with_size(_jpeg(64, 64), 8000, 8000)
    payload = _frame(big, 8000, 8000).encode()
    with pytest.raises(LimitError, match="64000000 pixels exceeds the limit of 8847360") as err:
        Frame.decode(payload)
    assert err.value.reason == "frame_too_large"
    with pytest.raises(LimitError, match="exceeds the limit"):  # a frame built without decoding: rgb() checks too
        _frame(big, 8000, 8000).rgb()
    props = Proposals("cam0", 1, 1.0, np.zeros((0, 5)), frame=_frame(big, 8000, 8000))
    with pytest.raises(LimitError, match="proposals.frame: image of 8000x8000"):  # a frame inside proposals too
        Proposals.decode(props.encode())


def test_pixel_limit_is_configurable_and_real_cameras_fit_the_default() -> None:
    uhd = Frame.from_rgb("cam0", 1, 1.0, np.full((2160, 3840, 3), 90, np.uint8), quality=50)
    assert Frame.decode(uhd.encode()).rgb().shape == (2160, 3840, 3)
    small = Frame.from_rgb("cam0", 2, 1.0, np.zeros((48, 64, 3), np.uint8))
    assert Frame.decode(small.encode(), Limits(max_pixels=64 * 48)).rgb(64 * 48).shape == (48, 64, 3)
    with pytest.raises(LimitError, match="3072 pixels exceeds the limit of 3071"):
        Frame.decode(small.encode(), Limits(max_pixels=64 * 48 - 1))
    raw = Frame.from_rgb("cam0", 3, 1.0, np.zeros((48, 64, 3), np.uint8), encoding="bgr8")
    with pytest.raises(LimitError, match="exceeds the limit"):  # raw frames are bounded the same way
        raw.rgb(max_pixels=1000)
    for bad in (0, -5, 2.5, True):
        with pytest.raises(ConfigError, match="positive integer"):
            Limits(max_pixels=bad)


def test_corrupt_jpeg_behind_a_correct_header_is_still_a_schema_error() -> None:
    data = _jpeg(64, 48)
    sos = data.index(b"\xff\xda")
    frame = _frame(data[:sos], 64, 48)  # header fine, no image data
    with pytest.raises(SchemaError, match="corrupt JPEG"):
        frame.rgb()
    with pytest.raises(SchemaError, match="corrupt JPEG") as err:
        _frame(b"\xff\xd8garbage", 64, 48).rgb()
    assert err.value.reason == "schema"


# ----------------------------------------------------------------------------------------------- boxes
def _boxes(n: int, width: float = 640, height: float = 480) -> np.ndarray:
    rng = np.random.default_rng(n)
    return np.column_stack([rng.uniform(1, width - 60, n), rng.uniform(1, height - 120, n),
                            np.full(n, 40.0), np.full(n, 100.0), rng.uniform(0, 100, n)])


def test_ten_thousand_boxes_are_refused_before_parsing_them(monkeypatch: pytest.MonkeyPatch) -> None:
    frame = Frame.from_rgb("cam0", 1, 1.0, np.zeros((480, 640, 3), np.uint8))
    payload = Proposals("cam0", 1, 1.0, _boxes(10_000), frame=frame).encode()
    assert len(payload) < 600_000  # a small message
    parsed: list[str] = []
    real = schema._check_matrix
    monkeypatch.setattr(schema, "_check_matrix", lambda v, w, *a: parsed.append(w) or real(v, w, *a))
    with pytest.raises(LimitError, match="10000 boxes, more than the limit of 500") as err:
        Proposals.decode(payload)
    assert err.value.reason == "too_many_boxes" and parsed == []  # neither the boxes nor the frame were parsed
    dets = Detections("cam0", 1, 1.0, 640, 480, _boxes(DEFAULT_MAX_BOXES + 1)).encode()
    with pytest.raises(LimitError, match="detections.boxes: 501 boxes"):
        Detections.decode(dets)
    at_limit = Detections.decode(Detections("cam0", 1, 1.0, 640, 480, _boxes(DEFAULT_MAX_BOXES)).encode())
    assert np.array_equal(at_limit.boxes, _boxes(DEFAULT_MAX_BOXES))
    with pytest.raises(LimitError, match="4 boxes, more than the limit of 3"):
        Detections.decode(Detections("cam0", 1, 1.0, 640, 480, _boxes(4)).encode(), Limits(max_boxes=3))


def test_boxes_outside_the_image_are_refused_and_far_reaching_ones_clipped() -> None:
    inside = np.array([[600.0, 400.0, 60.0, 120.0, 50.0],  # a person at the corner, box reaching past it: kept
                       [-4000.0, -3000.0, 9000.0, 7000.0, 20.0]])  # overlapping, reaching far: clipped
    got = Detections.decode(Detections("cam0", 1, 1.0, 640, 480, inside).encode()).boxes
    assert np.array_equal(got[0], inside[0])
    assert np.allclose(got[1], [1 - 640, 1 - 480, 3 * 640, 3 * 480, 20.0])
    for box in ([641.0, 10.0, 30.0, 60.0], [-29.0, 10.0, 30.0, 60.0], [10.0, 481.0, 30.0, 60.0],
                [10.0, -1e300, 30.0, 60.0]):  # no pixel inside the 640x480 image
        outside = np.array([[100.0, 100.0, 40.0, 100.0, 50.0], [*box, 50.0]])
        with pytest.raises(LimitError, match=r"detections.boxes\[1\]: box .* entirely outside the 640x480") as err:
            Detections.decode(Detections("cam0", 1, 1.0, 640, 480, outside).encode())
        assert err.value.reason == "box_outside"
    frame = Frame.from_rgb("cam0", 1, 1.0, np.zeros((48, 64, 3), np.uint8))
    with pytest.raises(LimitError, match="outside the 64x48 image"):  # proposals: the attached frame's size
        Proposals.decode(Proposals("cam0", 1, 1.0, np.array([[100.0, 1.0, 5.0, 5.0, 1.0]]), frame=frame).encode())
    far = np.array([[100.0, 1.0, 5.0, 5.0, 1.0]])
    assert np.array_equal(Proposals.decode(Proposals("cam0", 1, 1.0, far).encode()).boxes, far)  # no frame: no size


def test_proposal_stage_keeps_its_best_boxes_up_to_the_limit() -> None:
    boxes = _boxes(12)
    kept, cut = Limits(max_boxes=5).best_boxes(boxes)
    assert cut == 7 and len(kept) == 5
    assert set(kept[:, 4]) == set(np.sort(boxes[:, 4])[-5:])
    assert np.all(np.diff(np.flatnonzero(np.isin(boxes[:, 4], kept[:, 4]))) > 0)  # original order kept
    same, none_cut = Limits(max_boxes=12).best_boxes(boxes)
    assert none_cut == 0 and same is boxes


def test_refusals_are_counted_by_reason_and_the_service_goes_on() -> None:
    from services.common import ServiceRuntime, ZenohOptions

    zenoh = ZenohOptions(instance="bounds", site=f"bounds{os.getpid()}", prefix="pdnav", zenoh_mode="peer",
                         listen=("tcp/127.0.0.1:0",))
    rt = ServiceRuntime("proposal", zenoh)
    try:
        big = _with_size(_jpeg(64, 64), 8000, 8000)
        bad = [
            lambda: Frame.decode(_frame(big, 8000, 8000).encode()),
            lambda: Frame.decode(_frame(big, 64, 64).encode()).rgb(),
            lambda: Detections.decode(Detections("c", 1, 1.0, 640, 480, _boxes(600)).encode()),
            lambda: Detections.decode(Detections("c", 1, 1.0, 640, 480, np.array([[700.0, 1, 5, 5, 1]])).encode()),
            lambda: Frame.decode(b"\x00\x01"),
        ]
        for fn in bad:
            rt.guarded(fn)
        good = Frame.from_rgb("cam0", 2, 1.0, np.full((48, 64, 3), 128, np.uint8))
        out: list[np.ndarray] = []
        rt.guarded(lambda: out.append(Frame.decode(good.encode()).rgb()))
        assert dict(rt.stats.errors) == {"frame_too_large": 1, "frame_size_mismatch": 1, "too_many_boxes": 1,
                                         "box_outside": 1, "schema": 1}
        assert len(out) == 1 and np.abs(out[0].astype(int) - 128).max() < 4
    finally:
        rt.close()


# -------------------------------------------------------------------------------------------- verifier
VERIFIER_MEMORY = """
import json, resource, sys
import numpy as np, torch
torch.set_num_threads(1)
from pdnav_core.verifier import load_verifier
v = load_verifier("default")
rng = np.random.default_rng(0)
img = rng.integers(0, 255, (480, 640, 3), dtype=np.uint8)
n = int(sys.argv[1])
boxes = np.column_stack([rng.uniform(1, 600, n), rng.uniform(1, 300, n), rng.uniform(20, 200, n),
                         rng.uniform(40, 400, n), rng.uniform(0, 100, n)])
v.verify(img, boxes[:64])
base, calls = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, v.calls
out = v.verify(img, boxes, mode="fused", threshold=-1e9)
print(json.dumps({"extra_mb": (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - base) / 1024,
                  "calls": v.calls - calls, "kept": len(out)}))
"""


def test_verifier_memory_is_bounded_whatever_the_number_of_proposals() -> None:
    """Four times the box limit: the crops go through the network in batches, so the peak stays small."""
    if not (MODELS_DIR / "verifier_default.pt").exists():
        pytest.skip("shipped verifier weights missing")
    n = 4 * DEFAULT_MAX_BOXES
    run = subprocess.run([sys.executable, "-c", VERIFIER_MEMORY, str(n)], capture_output=True, text=True,
                         cwd=REPO, timeout=300)
    assert run.returncode == 0, run.stderr
    got = json.loads(run.stdout.strip().splitlines()[-1])
    assert got["kept"] == n  # every box scored
    assert got["calls"] == -(-n // 64)
    assert got["extra_mb"] < 300, got  # one batch's activations, not n crops' worth


# ----------------------------------------------------------------------------- the real services
def _tud_frame(shared: Path) -> np.ndarray:
    from tests.conftest import require_path

    image = require_path(shared / "datasets" / "mot15" / "TUD-Stadtmitte" / "img1" / "000010.jpg")
    return cv2.imread(str(image))[:, :, ::-1].copy()


def test_proposal_and_verifier_services_refuse_and_keep_their_output(tmp_path: Path, shared: Path) -> None:
    """Every refusal is counted by its reason, and a real frame sent before and after them gives the same
    proposals and detections (with people in them)."""
    from helpers import wait_until
    from pdnav.launch import Launcher
    from pdnav.probe import Probe

    if not (MODELS_DIR / "verifier_default.pt").exists():
        pytest.skip("shipped verifier weights missing")
    rgb = _tud_frame(shared)
    site = f"bounds{os.getpid()}"
    with Launcher(tmp_path / "logs", site=site) as launcher:
        keys = launcher.keys
        launcher.start("proposal", ["--camera", "cam0"])
        launcher.start("verifier", [])
        probe = Probe(launcher.endpoint, site)
        got: dict[str, list] = {"proposals": [], "detections": []}
        for kind in got:
            launcher.session.declare_subscriber(keys.cam("*", kind),
                                                lambda s, k=kind: got[k].append(s.payload.to_bytes()))
        try:
            launcher.wait_alive(["proposal", "verifier"], timeout=180)

            def send(key: str, payload: bytes) -> None:  # spaced out: the stages keep only the newest message
                launcher.session.put(key, payload)
                time.sleep(0.5)

            def real(seq: int) -> tuple[Proposals, Detections]:
                n = len(got["detections"])
                send(keys.cam("cam0", "frame"), Frame.from_rgb("cam0", seq, time.time(), rgb).encode())
                assert wait_until(lambda: len(got["detections"]) > n, 60), "no detections for a real frame"
                props = next(Proposals.decode(p) for p in got["proposals"] if msgpack.unpackb(p)["seq"] == seq)
                return props, Detections.decode(got["detections"][-1])

            before = real(1)
            big = _with_size(_jpeg(64, 64), 8000, 8000)
            send(keys.cam("cam0", "frame"), _frame(big, 8000, 8000, seq=2).encode())
            send(keys.cam("cam0", "frame"), _frame(big, 64, 64, seq=3).encode())
            small = Frame.from_rgb("cam0", 4, time.time(), rgb)
            send(keys.cam("cam0", "proposals"), Proposals("cam0", 4, 1.0, _boxes(10_000), frame=small).encode())
            outside = np.array([[100.0, 100.0, 40.0, 100.0, 50.0], [5000.0, 100.0, 40.0, 100.0, 50.0]])
            send(keys.cam("cam0", "proposals"), Proposals("cam0", 5, 1.0, outside, frame=small).encode())
            after = real(6)

            def errors(service: str) -> dict:
                with probe.lock:
                    return next((dict(s.errors) for (svc, _), s in probe.stats.items() if svc == service), {})

            assert wait_until(lambda: errors("proposal") == {"frame_too_large": 1, "frame_size_mismatch": 1}, 10), \
                errors("proposal")
            assert wait_until(lambda: errors("verifier") == {"too_many_boxes": 1, "box_outside": 1}, 10), \
                errors("verifier")
        finally:
            probe.close()
        for name in ("proposal", "verifier"):
            assert launcher.procs[name].poll() is None, f"{name} died"
    assert len(before[0].boxes) > 0 and len(before[1].boxes) > 0, "the real frame should show people"
    assert np.array_equal(before[0].boxes, after[0].boxes)
    assert np.allclose(before[1].boxes, after[1].boxes)
    log = (tmp_path / "logs" / "proposal.log").read_text()
    assert "JPEG header says 8000x8000, message says 64x64" in log
