"""Restores each camera's frame order before the tracker when K workers deliver frames out of order.

Messages are released in sequence-number order per camera. A missing number is waited for until the
oldest held message has waited ``seq_window_s`` (WorldTrackerParams, host clock); numbers a worker reported
as dropped (``skipped``) are not waited for. Every number that never arrives is counted as dropped, and a
message older than one already released is counted as late (and dropped).

A source that starts numbering afresh is counted in ``restarts``: at once when a lower number comes with a
newer capture stamp, else once ``resync_messages`` consecutive messages agree on a numbering (within
``max_gap`` of each other) outside the expected range (below the next number, or more than ``max_gap`` past
it). So one message with a wild number costs only itself (counted in ``jumps`` when ahead, ``late`` when
behind): it is never counted as billions of drops, nor can it stall the camera.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from pdnav_core.stream.gaps import SeqGaps
from pdnav_core.tracking.params import WorldTrackerParams


@dataclass
class _CameraOrder:
    next_seq: int
    last_stamp: float = float("-inf")
    held: dict[int, tuple[float, float, Any]] = field(default_factory=dict)  # seq -> (arrival, stamp, msg)
    skip: set[int] = field(default_factory=set)
    suspects: list[int] = field(default_factory=list)  # consecutive out-of-range numbers that agree


class SeqReorder:
    """Per-camera reorder buffer; ``push`` and ``expire`` return the messages now in order.

    ``window_s`` and ``resync`` come from ``params`` (``seq_window_s``, ``resync_messages``); ``max_gap`` is
    the stream's restart distance, SeqGaps.RESTART_GAP, as the workers use."""

    max_gap = SeqGaps.RESTART_GAP

    def __init__(self, params: WorldTrackerParams | None = None) -> None:
        params = params or WorldTrackerParams()
        self.window_s = params.seq_window_s
        self.resync = params.resync_messages
        self.cameras: dict[str, _CameraOrder] = {}
        self.dropped = 0
        self.late = 0
        self.jumps = 0
        self.restarts = 0

    def push(self, camera: str, seq: int, stamp: float, msg: Any, skipped: list[int], now: float) -> list[Any]:
        """Add one message (``skipped``: numbers known lost upstream); returns what is released, in order."""
        out: list[Any] = []
        cam = self.cameras.get(camera)
        if cam is None:
            cam = self.cameras[camera] = _CameraOrder(next_seq=seq)
        elif seq in cam.held:
            self.late += 1
            return []
        elif seq < cam.next_seq and stamp > cam.last_stamp and not cam.held:
            cam, out = self._restart(camera, seq)
        elif not cam.next_seq <= seq <= cam.next_seq + self.max_gap:
            if not self._suspect(cam, seq):
                return []
            cam, out = self._restart(camera, seq)
        cam.suspects.clear()
        cam.skip.update(s for s in skipped if cam.next_seq <= s <= cam.next_seq + self.max_gap)
        cam.held[seq] = (now, stamp, msg)
        return out + self._drain(cam)

    def expire(self, now: float) -> list[tuple[str, Any]]:
        """Give up waiting where the oldest held message has waited ``window_s``; returns (camera, msg)."""
        out: list[tuple[str, Any]] = []
        for name, cam in self.cameras.items():
            while cam.held and now - min(a for a, _, _ in cam.held.values()) >= self.window_s:
                first = min(cam.held)
                self.dropped += first - cam.next_seq
                cam.next_seq = first
                cam.skip = {s for s in cam.skip if s >= first}
                out.extend((name, m) for m in self._drain(cam))
        return out

    def _suspect(self, cam: _CameraOrder, seq: int) -> bool:
        """Record an out-of-range number; True once ``resync`` consecutive ones agree, else it is counted."""
        if cam.suspects and not 0 < abs(seq - cam.suspects[-1]) <= self.max_gap:
            cam.suspects.clear()
        cam.suspects.append(seq)
        if len(cam.suspects) >= self.resync:
            return True
        if seq > cam.next_seq:
            self.jumps += 1
        else:
            self.late += 1
        return False

    def _restart(self, camera: str, seq: int) -> tuple[_CameraOrder, list[Any]]:
        """Number ``camera`` afresh from ``seq``; returns the new state and the old numbering's held messages."""
        old = self.cameras[camera]
        self.restarts += 1
        self.cameras[camera] = _CameraOrder(next_seq=seq, last_stamp=old.last_stamp)
        return self.cameras[camera], [m for _, (_, _, m) in sorted(old.held.items())]

    def _drain(self, cam: _CameraOrder) -> list[Any]:
        out = []
        while True:
            if cam.next_seq in cam.held:
                _, cam.last_stamp, msg = cam.held.pop(cam.next_seq)
                out.append(msg)
            elif cam.next_seq in cam.skip:
                cam.skip.discard(cam.next_seq)
                self.dropped += 1
            else:
                return out
            cam.next_seq += 1
