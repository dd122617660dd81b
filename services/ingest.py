"""Camera ingest: read a video file, image folder, MOTChallenge sequence, camera device or RTSP/HTTP stream
and publish each image as a Frame on ``cam/<camera>/frame``, and the camera's calibration as CameraInfo on
``cam/<camera>/info`` (at start and every second, so late subscribers get it too).

Frames are numbered 0, 1, 2, ... per capture (a looped source keeps counting), time-stamped at capture,
and published with BLOCK congestion control, so any frame lost later shows up as a sequence gap.

A file source that cannot be opened is an error (exit status 2); one that ends normally exits 0. A live
source (device index, rtsp://, http://) is reopened with exponential backoff whenever it cannot be opened
or stops delivering (``--reconnect-*``): each failure is counted as error ``source_open`` or
``source_lost``, each reopen as counter ``reconnects``; after ``--reconnect-tries`` consecutive failed
attempts ingest gives up with exit status 2, so a supervisor that restarts on failure restarts it.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Iterator

import numpy as np

from pdnav_core.errors import ConfigError, InputError
from pdnav_core.io.frames import capture, open_source
from pdnav_core.io.live import Backoff, SourceGaveUp, is_live, live_source, reconnecting
from pdnav_core.schema import ENCODINGS, CameraInfo, Frame, Tracks
from services.common import ServiceRuntime, WaitOptions, ZenohOptions
from services.config import group, option


@dataclass
class ReconnectOptions:
    """How a live source (device, rtsp://, http://) is reopened when it cannot be opened or stops delivering:
    exponential backoff between attempts, and when to give up."""

    reconnect_delay: float = option(0.5, "seconds before the first reopen after a failure; doubles per failed "
                                         "attempt", metavar="S")
    reconnect_max_delay: float = option(10.0, "longest wait between reopen attempts", metavar="S")
    reconnect_tries: int = option(0, "give up (exit status 2) after N consecutive failed open attempts; 0 = never",
                                  metavar="N")
    source_timeout: float = option(5.0, "streams: seconds allowed to open and for each read before it counts as "
                                        "lost", metavar="S")

    def __post_init__(self) -> None:
        if self.reconnect_tries < 0:
            raise ConfigError(f"--reconnect-tries must be >= 0 (0 = never give up), got {self.reconnect_tries}")
        if not self.source_timeout > 0:
            raise ConfigError(f"--source-timeout must be > 0, got {self.source_timeout}")
        self.backoff()

    def backoff(self) -> Backoff:
        """The reconnect backoff of these options (ConfigError naming them when invalid)."""
        try:
            return Backoff(self.reconnect_delay, 2.0, self.reconnect_max_delay)
        except InputError as exc:
            raise ConfigError(f"--reconnect-delay/--reconnect-max-delay: {exc}") from None


@dataclass
class IngestConfig:
    """What ``pdnav serve ingest`` runs with."""

    input: str = option(help="video file, image folder, MOTChallenge sequence folder, camera device index (0) or "
                             "rtsp://, http:// stream URL", positional=True, metavar="INPUT")
    camera: str = option("cam0", "camera id in the keys")
    calibration: str | None = option(None, "calibration file (YAML/JSON, pdnav_core.geometry format); unset: no "
                                           "CameraInfo is published")
    calibration_camera: str | None = option(None, "camera id inside the calibration file; unset: --camera")
    pace: str = option("realtime", "realtime: publish at the source's frame rate; max: as fast as possible",
                       choices=("realtime", "max"))
    fps: float | None = option(None, "frame rate for realtime pacing; unset: the source's, else 25")
    loop: bool = option(False, "start again at the end of a file source")
    max_frames: int = option(0, "stop after this many frames; 0 = no limit")
    encoding: str = option("jpeg", "frame encoding", choices=ENCODINGS)
    jpeg_quality: int = option(90, "JPEG quality 1-100")
    max_in_flight: int = option(0, "closed loop for benchmarks: publish frame s only once tracks of frame s-N "
                                   "arrived (or 1 s passed); 0 = off", metavar="N")
    wait: WaitOptions = group(WaitOptions, "start")
    live: ReconnectOptions = group(ReconnectOptions, "live sources (device, rtsp://, http://)")
    zenoh: ZenohOptions = group(ZenohOptions, "zenoh and keys")

    def __post_init__(self) -> None:
        if not 1 <= self.jpeg_quality <= 100:
            raise ConfigError(f"--jpeg-quality must be 1-100, got {self.jpeg_quality}")


# ------------------------------------------------------------------------------------------------ set-up
def camera_info(path: str, camera: str, in_file: str | None) -> CameraInfo:
    """The CameraInfo of ``in_file`` (default ``camera``) in a calibration file, published as ``camera``."""
    from pdnav_core.geometry.calibration import load_calibrations

    cals = load_calibrations(path)
    name = in_file or camera
    if name not in cals:
        raise ConfigError(f"{path}: no camera {name!r} (has {sorted(cals)})")
    return CameraInfo.from_calibration(camera, time.time(), cals[name])


def live_frames(rt: ServiceRuntime, config: IngestConfig) -> Iterator[np.ndarray]:
    """Frames of the live INPUT, reopened with the backoff of ``config.live`` on failure; every failure and
    reopen counted."""
    source = live_source(config.input)

    def retrying(delay: float) -> None:
        rt.stats.count("reconnects")
        rt.log.info("reopening %s in %.1f s", config.input, delay)

    return reconnecting(lambda: capture(source, config.live.source_timeout), f"source {config.input}",
                        wait=rt.stop.wait, report=rt.report, retrying=retrying, backoff=config.live.backoff(),
                        max_tries=config.live.reconnect_tries)


# -------------------------------------------------------------------------------------------------- serve
def serve(config: IngestConfig) -> int:
    info = camera_info(config.calibration, config.camera, config.calibration_camera) if config.calibration else None
    raw_jpeg = config.encoding == "jpeg"
    source_fps, loopable = None, False
    if not is_live(config.input):
        source = open_source(config.input)
        images, source_fps, loopable = source.images(raw_jpeg), source.fps, True
    rt = ServiceRuntime("ingest", config.zenoh)
    if is_live(config.input):
        images = live_frames(rt, config)
    frame_pub = rt.data_publisher(rt.keys.cam(config.camera, "frame"))
    info_pub = rt.control_publisher(rt.keys.cam(config.camera, "info"))
    if info is not None:
        info_pub.put(info.encode())
        rt.every(1.0, lambda: info_pub.put(info.encode()), "info")
    config.wait.wait(rt)
    period = 0.0 if config.pace == "max" else 1.0 / (config.fps or source_fps or 25.0)
    state = {"seq": 0, "done": False, "images": images, "next": time.time(), "tracked": -1, "since": time.time(),
             "failed": None}
    progress = threading.Event()
    if config.max_in_flight:
        def on_tracks(_key: str, payload: bytes) -> None:
            msg = Tracks.decode(payload)
            if msg.camera == config.camera:
                state["tracked"] = max(state["tracked"], msg.seq)

            progress.set()

        rt.consume(rt.keys.tracks, on_tracks, latest=4)

    def publish_next() -> None:
        try:
            rgb = next(state["images"])
        except StopIteration:
            if not (config.loop and loopable):
                state["done"] = True
                return
            state["images"] = source.images(raw_jpeg)
            rgb = next(state["images"])
        except SourceGaveUp as exc:
            state["failed"], state["done"] = exc, True
            return
        if isinstance(rgb, InputError):
            state["seq"] += 1  # the frame is lost: its number stays a gap, so downstream counts it dropped
            raise rgb
        stamp = time.time()
        t0 = time.perf_counter()
        if isinstance(rgb, tuple):
            frame = Frame(config.camera, state["seq"], stamp, rgb[1], rgb[2], "jpeg", rgb[0])
        else:
            frame = Frame.from_rgb(config.camera, state["seq"], stamp, rgb, config.encoding, config.jpeg_quality)
        frame_pub.put(frame.encode())
        rt.stats.latency("encode", time.perf_counter() - t0)
        rt.stats.count("published")
        state["seq"] += 1
        if config.max_frames and state["seq"] >= config.max_frames:
            state["done"] = True

    def step() -> bool:
        """Publish one frame when it is due; True once the source is finished."""
        if config.max_in_flight and state["seq"] - state["tracked"] > config.max_in_flight:
            if time.time() - state["since"] < 1.0:
                progress.wait(0.05)
                progress.clear()
                return False
            rt.stats.count("stalls")  # a frame was lost downstream: do not wait for it any longer
        state["since"] = time.time()
        if period:
            delay = state["next"] - time.time()
            if delay > 0:
                time.sleep(min(delay, 0.05))
                return False
            state["next"] = max(state["next"] + period, time.time() - period)
        rt.guarded(publish_next)
        return bool(state["done"])

    rt.log.info("ingest %s -> %s (%s pacing, %s fps)", config.input, rt.keys.cam(config.camera, "frame"),
                config.pace, "max" if not period else f"{1 / period:.1f}")
    status = rt.run(until=step, poll=0.0)
    if state["failed"] is not None:
        raise state["failed"]  # after the runtime closed: final stats are out; exit status 2
    return status
