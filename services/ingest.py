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

import argparse
import threading
import time
from typing import Iterator

import numpy as np

from pdnav_core.errors import ConfigError, InputError
from pdnav_core.io.frames import capture, open_source
from pdnav_core.io.live import Backoff, SourceGaveUp, is_live, live_source, reconnecting
from pdnav_core.schema import ENCODINGS, CameraInfo, Frame, Tracks
from services.common import ServiceRuntime, add_common_args, token_exists


def add_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--input", required=True,
                   help="video file, image folder, MOTChallenge sequence folder, camera device index (0) or "
                        "rtsp://, http:// stream URL")
    p.add_argument("--camera", default="cam0", help="camera id in the keys (default: cam0)")
    p.add_argument("--calibration", help="calibration file (YAML/JSON, pdnav_core.geometry format); "
                                         "without it no CameraInfo is published")
    p.add_argument("--calibration-camera", help="camera id inside the calibration file (default: --camera)")
    p.add_argument("--pace", choices=("realtime", "max"), default="realtime",
                   help="realtime: publish at the source's frame rate; max: as fast as possible (default: realtime)")
    p.add_argument("--fps", type=float, help="frame rate for realtime pacing (default: the source's, else 25)")
    p.add_argument("--loop", action="store_true", help="start again at the end of a file source")
    p.add_argument("--max-frames", type=int, default=0, help="stop after this many frames (default: 0 = no limit)")
    p.add_argument("--encoding", choices=ENCODINGS, default="jpeg", help="frame encoding (default: jpeg)")
    p.add_argument("--jpeg-quality", type=int, default=90, help="JPEG quality 1-100 (default: 90)")
    p.add_argument("--max-in-flight", type=int, default=0, metavar="N",
                   help="closed loop for benchmarks: publish frame s only once tracks of frame s-N arrived "
                        "(or 1 s passed); 0 = off (default: 0)")
    p.add_argument("--wait-for", default="", metavar="SERVICES",
                   help="comma-separated services (e.g. proposal,verifier,tracker) whose liveliness tokens must "
                        "be present before the first frame (default: none)")
    p.add_argument("--wait-timeout", type=float, default=60.0, help="seconds to wait for --wait-for (default: 60)")
    g = p.add_argument_group("live sources (device, rtsp://, http://)")
    g.add_argument("--reconnect-delay", type=float, default=0.5, metavar="S",
                   help="seconds before the first reopen after a failure; doubles per failed attempt (default: 0.5)")
    g.add_argument("--reconnect-max-delay", type=float, default=10.0, metavar="S",
                   help="longest wait between reopen attempts (default: 10)")
    g.add_argument("--reconnect-tries", type=int, default=0, metavar="N",
                   help="give up (exit status 2) after N consecutive failed open attempts; 0 = never (default: 0)")
    g.add_argument("--source-timeout", type=float, default=5.0, metavar="S",
                   help="streams: seconds allowed to open and for each read before it counts as lost (default: 5)")
    add_common_args(p)


# ------------------------------------------------------------------------------------------------ set-up
def camera_info(path: str, camera: str, in_file: str | None) -> CameraInfo:
    """The CameraInfo of ``in_file`` (default ``camera``) in a calibration file, published as ``camera``."""
    from pdnav_core.geometry.calibration import load_calibrations

    cals = load_calibrations(path)
    name = in_file or camera
    if name not in cals:
        raise ConfigError(f"{path}: no camera {name!r} (has {sorted(cals)})")
    return CameraInfo.from_calibration(camera, time.time(), cals[name])


def wait_for_services(rt: ServiceRuntime, services: list[str], timeout: float) -> None:
    """Block until a liveliness token of every named service exists (ConfigError after ``timeout``)."""
    deadline = time.time() + timeout
    missing = set(services)
    while missing and not rt.stop.is_set():
        missing = {s for s in missing if not token_exists(rt.session, rt.keys.alive(s, "*"))}
        if missing and time.time() > deadline:
            raise ConfigError(f"ingest: services not alive after {timeout:.0f} s: {sorted(missing)}")
        if missing:
            time.sleep(0.2)


def backoff(args: argparse.Namespace) -> Backoff:
    """The reconnect backoff of the --reconnect-* options (ConfigError naming them when invalid)."""
    if args.reconnect_tries < 0:
        raise ConfigError(f"--reconnect-tries must be >= 0 (0 = never give up), got {args.reconnect_tries}")
    if not args.source_timeout > 0:
        raise ConfigError(f"--source-timeout must be > 0, got {args.source_timeout}")
    try:
        return Backoff(args.reconnect_delay, 2.0, args.reconnect_max_delay)
    except InputError as exc:
        raise ConfigError(f"--reconnect-delay/--reconnect-max-delay: {exc}") from None


def live_frames(rt: ServiceRuntime, args: argparse.Namespace, policy: Backoff) -> Iterator[np.ndarray]:
    """Frames of the live --input, reopened with ``policy`` on failure; every failure and reopen counted."""
    source = live_source(args.input)

    def retrying(delay: float) -> None:
        rt.stats.count("reconnects")
        rt.log.info("reopening %s in %.1f s", args.input, delay)

    return reconnecting(lambda: capture(source, args.source_timeout), f"source {args.input}", wait=rt.stop.wait,
                        report=rt.report, retrying=retrying, backoff=policy, max_tries=args.reconnect_tries)


# -------------------------------------------------------------------------------------------------- serve
def serve(args: argparse.Namespace) -> int:
    if not 1 <= args.jpeg_quality <= 100:
        raise ConfigError(f"--jpeg-quality must be 1-100, got {args.jpeg_quality}")
    policy = backoff(args)
    info = camera_info(args.calibration, args.camera, args.calibration_camera) if args.calibration else None
    raw_jpeg = args.encoding == "jpeg"
    source_fps, loopable = None, False
    if not is_live(args.input):
        source = open_source(args.input)
        images, source_fps, loopable = source.images(raw_jpeg), source.fps, True
    rt = ServiceRuntime("ingest", args)
    if is_live(args.input):
        images = live_frames(rt, args, policy)
    frame_pub = rt.data_publisher(rt.keys.cam(args.camera, "frame"))
    info_pub = rt.control_publisher(rt.keys.cam(args.camera, "info"))
    if info is not None:
        info_pub.put(info.encode())
        rt.every(1.0, lambda: info_pub.put(info.encode()), "info")
    if args.wait_for:
        wait_for_services(rt, [s for s in args.wait_for.split(",") if s], args.wait_timeout)
    period = 0.0 if args.pace == "max" else 1.0 / (args.fps or source_fps or 25.0)
    state = {"seq": 0, "done": False, "images": images, "next": time.time(), "tracked": -1, "since": time.time(),
             "failed": None}
    progress = threading.Event()
    if args.max_in_flight:
        def on_tracks(_key: str, payload: bytes) -> None:
            msg = Tracks.decode(payload)
            if msg.camera == args.camera:
                state["tracked"] = max(state["tracked"], msg.seq)

            progress.set()

        rt.consume(rt.keys.tracks, on_tracks, latest=4)

    def publish_next() -> None:
        try:
            rgb = next(state["images"])
        except StopIteration:
            if not (args.loop and loopable):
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
            frame = Frame(args.camera, state["seq"], stamp, rgb[1], rgb[2], "jpeg", rgb[0])
        else:
            frame = Frame.from_rgb(args.camera, state["seq"], stamp, rgb, args.encoding, args.jpeg_quality)
        frame_pub.put(frame.encode())
        rt.stats.latency("encode", time.perf_counter() - t0)
        rt.stats.count("published")
        state["seq"] += 1
        if args.max_frames and state["seq"] >= args.max_frames:
            state["done"] = True

    def step() -> bool:
        """Publish one frame when it is due; True once the source is finished."""
        if args.max_in_flight and state["seq"] - state["tracked"] > args.max_in_flight:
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

    rt.log.info("ingest %s -> %s (%s pacing, %s fps)", args.input, rt.keys.cam(args.camera, "frame"), args.pace,
                "max" if not period else f"{1 / period:.1f}")
    status = rt.run(until=step, poll=0.0)
    if state["failed"] is not None:
        raise state["failed"]  # after the runtime closed: final stats are out; exit status 2
    return status
