"""An observer of a running pipeline: per-frame stage timings and end-to-end latency from the Tracks
messages, every service's latest ServiceStats, optionally each frame's waits between stages (``hops``) and an
annotated output video.

Used by ``pdnav run`` (video + timing summary) and ``pdnav bench pipeline`` (figures). It only reads.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from pdnav_core.schema import Detections, Frame, Plan, Proposals, RobotPose, ServiceStats, Tracks
from pdnav_core.stream.hold import HoldBuffer
from services.common import ServiceRuntime, ZenohOptions

MAX_HELD_FRAMES = 200
HOPS = (("proposal", "frame", "proposals", ("decode", "acf")),
        ("verifier", "proposals", "detections", ("verify_decode", "verify")),
        ("tracker", "detections", "tracks", ("track",)))
"""(stage, the message it takes, the message it sends, its timing keys): a stage's wait is the time from its input's
arrival here to its output's, less its own timing: queueing behind the frame before plus the two transfers."""


def _percentiles(values: list[float]) -> dict[str, float]:
    if not values:
        return {"n": 0}
    a = np.asarray(values) * 1e3
    return {"n": len(a), "p50_ms": float(np.percentile(a, 50)), "p99_ms": float(np.percentile(a, 99)),
            "mean_ms": float(a.mean())}


class Probe:
    """Subscribes to tracks, stats and plan (and frames, detections and the robot pose when writing a video)."""

    def __init__(self, endpoint: str, site: str, video: Path | None = None, video_fps: float = 10.0,
                 calibration: str | None = None, map_yaml: str | None = None,
                 robot_xy: tuple[float, float] | None = None, hops: bool = False) -> None:
        zenoh = ZenohOptions(instance="probe", site=site, prefix="pdnav", zenoh_mode="client", connect=(endpoint,))
        self.rt = ServiceRuntime("probe", zenoh)
        self.lock = threading.Lock()
        self.arrivals: list[tuple[float, float, str, int]] = []  # (arrival, capture stamp, camera, seq)
        self.stage_times: dict[str, list[float]] = {}
        self.stats: dict[tuple[str, str], ServiceStats] = {}
        self.plans = 0
        self.plan: Plan | None = None
        self.track_ids: set[int] = set()
        self.video = video
        self.video_fps = video_fps
        self.robot_xy = robot_xy
        self._writer: Any = None
        self._frames: HoldBuffer[tuple[str, int], Frame] = HoldBuffer(MAX_HELD_FRAMES)
        self._dets: HoldBuffer[tuple[str, int], Detections] = HoldBuffer(MAX_HELD_FRAMES)
        self.pose: RobotPose | None = None
        self.written = 0
        self._arrived: HoldBuffer[tuple[str, int], dict[str, float]] = HoldBuffer(MAX_HELD_FRAMES)
        self.waits: dict[str, list[float]] = {stage: [] for stage, *_ in HOPS}
        k = self.rt.keys
        if hops:
            for msg_type, kind in ((Frame, "frame"), (Proposals, "proposals"), (Detections, "detections")):
                self.rt.consume(k.cam("*", kind), lambda _key, payload, t=msg_type, n=kind: self._arrive(t, n, payload),
                                latest=MAX_HELD_FRAMES)
        if video is not None:
            self._setup_video(calibration, map_yaml)
            self.rt.consume(k.cam("*", "frame"), self._on_frame, latest=MAX_HELD_FRAMES)
            self.rt.consume(k.cam("*", "detections"), self._on_detections)
            self.rt.consume(k.pose, self._on_pose)
        self.rt.consume(k.tracks, self._on_tracks)
        self.rt.consume(k.stats(), self._on_stats)
        self.rt.consume(k.plan, self._on_plan)

    def _setup_video(self, calibration: str | None, map_yaml: str | None) -> None:
        from pdnav_core.geometry.calibration import load_calibrations
        from pdnav_core.planning.grid import OccupancyGrid
        from pdnav_core.stream.annotate import FloorInset

        self.cals = load_calibrations(calibration) if calibration else {}
        grid = OccupancyGrid.from_yaml(map_yaml) if map_yaml else None
        self.inset = FloorInset(grid.occupancy, grid.resolution, grid.origin) if grid is not None else None

    # -- handlers (consumer threads)
    def _hold(self, store: HoldBuffer, msg: Frame | Detections) -> None:
        """Keep ``msg`` by (camera, seq) in ``store`` (the oldest beyond MAX_HELD_FRAMES goes)."""
        with self.lock:
            store.put((msg.camera, msg.seq), msg)

    def _on_frame(self, _key: str, payload: bytes) -> None:
        self._hold(self._frames, Frame.decode(payload))

    def _on_detections(self, _key: str, payload: bytes) -> None:
        self._hold(self._dets, Detections.decode(payload))

    def _arrive(self, msg_type: type[Frame | Proposals | Detections], kind: str, payload: bytes) -> None:
        now = time.time()
        msg = msg_type.decode(payload)
        with self.lock:
            seen = self._arrived.get((msg.camera, msg.seq))
            if seen is None:
                seen = {}
                self._arrived.put((msg.camera, msg.seq), seen)
            seen[kind] = now

    def _on_tracks(self, _key: str, payload: bytes) -> None:
        now = time.time()
        msg = Tracks.decode(payload)
        with self.lock:
            self.arrivals.append((now, msg.stamp, msg.camera, msg.seq))
            seen = {**(self._arrived.pop((msg.camera, msg.seq)) or {}), "tracks": now}
            for stage, before, after, keys in HOPS:
                if before in seen and after in seen:
                    self.waits[stage].append(seen[after] - seen[before] - sum(msg.timing.get(k, 0.0) for k in keys))
            for stage, seconds in msg.timing.items():
                self.stage_times.setdefault(stage, []).append(seconds)
            self.track_ids.update(t.id for t in msg.tracks)
        if self.video is not None:
            self._write(msg)

    def _on_pose(self, _key: str, payload: bytes) -> None:
        msg = RobotPose.decode(payload)
        with self.lock:
            self.pose = msg

    def _on_stats(self, _key: str, payload: bytes) -> None:
        msg = ServiceStats.decode(payload)
        with self.lock:
            self.stats[(msg.service, msg.instance)] = msg

    def _on_plan(self, _key: str, payload: bytes) -> None:
        msg = Plan.decode(payload)
        with self.lock:
            self.plans += 1
            self.plan = msg

    # -- video
    def _write(self, tracks: Tracks) -> None:
        import cv2

        from pdnav_core.geometry.floor import foot_pixels
        from pdnav_core.stream.annotate import annotate

        with self.lock:
            frame = self._frames.pop((tracks.camera, tracks.seq))
            dets = self._dets.pop((tracks.camera, tracks.seq))
            plan, pose = self.plan, self.pose
        if frame is None:
            return
        bgr = np.ascontiguousarray(frame.rgb()[:, :, ::-1])
        feet: dict[int, tuple[int, int]] = {}
        cal = self.cals.get(frame.camera)
        if cal is not None and tracks.tracks:
            robot = (pose.x, pose.y, pose.theta) if pose is not None else None
            placed = foot_pixels(cal, [t.id for t in tracks.tracks], np.array([[t.x, t.y] for t in tracks.tracks]),
                                 robot)
            feet = {i: (int(u), int(v)) for i, (u, v) in placed.items()}
        inset = self.inset.draw(tracks, plan, self.robot_xy) if self.inset is not None else None
        age = (time.time() - frame.stamp) * 1e3
        caption = f"{frame.camera} #{frame.seq}  {len(tracks.tracks)} tracks  latency {age:.0f} ms"
        if plan is not None:
            caption += f"  plan {plan.status}"
        out = annotate(bgr, dets, tracks, feet, inset, caption)
        if self._writer is None:
            self.video.parent.mkdir(parents=True, exist_ok=True)
            self._writer = cv2.VideoWriter(str(self.video), cv2.VideoWriter_fourcc(*"mp4v"), self.video_fps,
                                           (out.shape[1], out.shape[0]))
        self._writer.write(out)
        self.written += 1

    # -- results
    def tracked(self) -> int:
        with self.lock:
            return len(self.arrivals)

    def summary(self, since: float = 0.0) -> dict[str, Any]:
        """FPS and latency (capture -> tracks arrival) over the frames that arrived after ``since``."""
        with self.lock:
            rows = [a for a in self.arrivals if a[0] >= since]
            stages = {k: list(v) for k, v in self.stage_times.items()}
            waits = {k: list(v) for k, v in self.waits.items() if v}
            stats = dict(self.stats)
        out: dict[str, Any] = {"frames_tracked": len(rows)}
        if len(rows) >= 2:
            span = rows[-1][0] - rows[0][0]
            out["fps"] = (len(rows) - 1) / span if span > 0 else 0.0
        out["latency_capture_to_tracks"] = _percentiles([a - s for a, s, _, _ in rows])
        out["stages"] = {k: _percentiles(v) for k, v in sorted(stages.items())}
        if waits:
            out["waits"] = {k: _percentiles(v) for k, v in waits.items()}
        out["services"] = {
            f"{svc}/{inst}": {"counters": s.counters, "errors": s.errors} for (svc, inst), s in sorted(stats.items())
        }
        out["plans"] = self.plans
        out["track_ids"] = len(self.track_ids)
        return out

    def close(self) -> None:
        self.rt.close()
        if self._writer is not None:
            self._writer.release()
