"""What the per-frame stages (proposal, verifier) share: K workers splitting one stream by sequence number
(the bookkeeping is pdnav_core.stream.share; here: the options, following the membership, the stats), and
the bounds both check on every message.

Worker ``i`` of ``K`` (``--workers K --worker-index i``) processes exactly the frames with ``seq % K == i``,
so K workers on one camera never process a frame twice, and, while they keep up, none is lost. A worker
that falls behind keeps only the newest frames (a RingChannel of ``--ring`` samples); every frame of its
share that it never saw is counted in ``dropped`` (sequence gaps of stride K).

``--workers auto`` (what docker-compose.yml uses, since ``docker compose up --scale proposal=K`` starts K
identical containers): K and i come from the liveliness tokens of this service's running instances (the
``alive/<service>/*`` keys): K is how many there are, i is this instance's rank among their sorted ids. A
worker that joins or dies changes K for all. A worker that joins running ones takes no frames for its first
JOIN_SETTLE_S, so that they have seen it before it starts: frames of its share in that time are lost (the
tracker counts them), never processed twice. When a worker dies, the others re-split within milliseconds;
in that window a frame may be taken twice or by nobody. Each change restarts the gap counting.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Any, Sequence

from pdnav_core.errors import ConfigError
from pdnav_core.schema import DEFAULT_MAX_BOXES, DEFAULT_MAX_PIXELS, MAX_CAMERAS, Limits, check_camera_key
from pdnav_core.stream.hold import HoldBuffer
from pdnav_core.stream.share import WorkerShare
from services.common import ServiceRuntime
from services.config import option

JOIN_SETTLE_S = 0.5
"""With --workers auto: how long a worker joining running ones waits before it takes frames."""


@dataclass
class WorkerOptions:
    """How this worker shares each camera stream with the other workers of its stage: worker i of K takes the
    frames with seq % K == i; with --workers auto, K and i follow the running instances of the service."""

    workers: int | str = option(1, "K: how many workers share each camera stream, or 'auto' to follow the running "
                                   "instances of this service")
    worker_index: int = option(0, "i: this worker takes the frames with seq % K == i")
    ring: int = option(0, "newest samples kept when behind (latest-wins); 0 = 2*K, or 4 with --workers auto")
    camera: str = option("*", "camera id to serve, or * for all")
    gap_patience: int = option(0, "declare a frame of this worker's share lost once N later ones arrived (more "
                                  "than 0 where several workers upstream may deliver out of order)", metavar="N")

    def __post_init__(self) -> None:
        if self.workers == "auto":
            return
        if isinstance(self.workers, str):
            raise ConfigError(f"--workers: expected a number of workers or 'auto', got {self.workers!r}")
        if self.workers < 1 or not 0 <= self.worker_index < self.workers:
            raise ConfigError(f"--worker-index must be in [0, --workers), got {self.worker_index} of {self.workers}")


@dataclass
class LimitOptions:
    """The bounds checked on every received message before any work is done on it."""

    max_pixels: int = option(DEFAULT_MAX_PIXELS, "refuse frames of more pixels (width x height, declared or in the "
                                                 "JPEG header; 4096x2160 = 8847360) before decoding them")
    max_boxes: int = option(DEFAULT_MAX_BOXES, "refuse messages with more boxes; a stage's own output keeps its "
                                               "best-scoring boxes up to this")

    def __post_init__(self) -> None:
        self.limits()

    def limits(self) -> Limits:
        """These bounds as the schema's Limits (ConfigError for a value below 1)."""
        return Limits(max_pixels=self.max_pixels, max_boxes=self.max_boxes)


class Share:
    """This worker's share of each camera stream (pdnav_core.stream.share) and the stats of what it missed."""

    def __init__(self, options: WorkerOptions) -> None:
        self.auto = options.workers == "auto"
        k = 1 if self.auto else int(options.workers)
        self.ring = options.ring or (4 if self.auto else 2 * k)
        self.ledger = WorkerShare(k, 0 if self.auto else options.worker_index, options.gap_patience)

    def follow(self, rt: ServiceRuntime) -> None:
        """With ``--workers auto``, keep K and i equal to the membership of ``rt``'s service (no-op otherwise)."""
        if not self.auto:
            return
        prefix = rt.keys.alive(rt.service, "")
        me = rt.instance
        running = [r.ok for r in rt.session.liveliness().get(rt.keys.alive(rt.service, "*"), timeout=2.0)
                   if r.ok is not None and str(r.ok.key_expr) != prefix + me]
        if running:
            self.ledger.settle(time.monotonic() + JOIN_SETTLE_S)
        members: set[str] = set()
        lock = threading.Lock()

        def on_token(sample: Any) -> None:  # a Zenoh thread: only bookkeeping here
            import zenoh

            name = str(sample.key_expr)[len(prefix):]
            with lock:
                if sample.kind == zenoh.SampleKind.PUT:
                    members.add(name)
                else:
                    members.discard(name)
                ordered = sorted(members | {me})
                k, i = len(ordered), ordered.index(me)
                if self.ledger.resize(k, i):
                    rt.log.info("worker %d of %d (%s)", i, k, ", ".join(ordered))

        rt.watch_alive(rt.keys.alive(rt.service, "*"), on_token)

    def owns(self, seq: int) -> bool:
        return self.ledger.owns(seq, time.monotonic())

    def take(self, rt: ServiceRuntime, key: str, msg: Any, known: Sequence[int] = ()) -> list[int] | None:
        """Check ``msg`` (a decoded camera message) against its ``key``; None when it is not this worker's
        share, else the skipped numbers to pass downstream (see ``account``)."""
        check_camera_key(rt.keys, key, msg)
        if not self.owns(msg.seq):
            return None
        return self.account(rt, msg.camera, msg.seq, msg.stamp, known)

    def account(self, rt: ServiceRuntime, camera: str, seq: int, stamp: float, known: Sequence[int] = ()) -> list[int]:
        """Account owned frame ``seq`` (WorkerShare.account): count this worker's drops, restarts and evicted
        cameras, record the input age, and return everything to tell downstream as skipped, sorted."""
        result = self.ledger.account(camera, seq, known)
        if result.dropped:
            rt.stats.count("dropped", result.dropped)
        if result.restarted:  # a restarted or renumbered source (SeqGaps), not lost frames
            rt.stats.count("restarted")
        if result.evicted:
            rt.stats.count("cameras_evicted", result.evicted)
        rt.stats.latency("input_age", time.time() - stamp)
        return result.skipped


class StageOutput:
    """Publishes a stage's per-frame messages on ``cam/<camera>/<kind>`` and records the stage's stats."""

    def __init__(self, rt: ServiceRuntime, kind: str) -> None:
        self.rt = rt
        self.kind = kind
        self._publishers: HoldBuffer[str, Any] = HoldBuffer(MAX_CAMERAS)  # least recently used first out

    def publish(self, msg: Any, stages: dict[str, float]) -> None:
        """Send ``msg`` (with ``camera`` and capture ``stamp``); ``stages`` are this stage's timings (s)."""
        pub = self._publishers.get(msg.camera)
        if pub is None:
            pub = self.rt.data_publisher(self.rt.keys.cam(msg.camera, self.kind))
        for gone in self._publishers.put(msg.camera, pub):  # past MAX_CAMERAS: the least recently used goes
            gone.undeclare()
        pub.put(msg.encode())
        stats = self.rt.stats
        stats.count("processed")
        stats.count("published")
        for stage, seconds in stages.items():
            stats.latency(stage, seconds)
        stats.latency("age", time.time() - msg.stamp)
