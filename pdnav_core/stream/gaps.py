"""Frame-loss accounting by sequence number, per camera."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar


@dataclass
class SeqGaps:
    """Finds lost sequence numbers per camera, for a worker that owns ``seq % stride == offset``.

    A number is declared lost once the stream has gone ``patience`` owned numbers past it without it
    arriving (0 for an in-order input, where a gap is a loss at once; more when several upstream workers
    deliver out of order, so a late arrival is not mistaken for a loss). A number more than
    ``RESTART_GAP`` owned numbers below or above the highest seen is a restarted or renumbered source,
    counted in ``restarts``: counting starts afresh (a wild number is never taken for billions of losses)."""

    stride: int = 1
    patience: int = 0
    high: dict[str, int] = field(default_factory=dict)
    pending: dict[str, set[int]] = field(default_factory=dict)
    restarts: int = 0
    RESTART_GAP: ClassVar[int] = 1000

    def update(self, camera: str, seq: int) -> list[int]:
        """Record ``seq``; returns the owned numbers declared lost now, in order."""
        high = self.high.get(camera)
        pending = self.pending.setdefault(camera, set())
        if high is None or abs(seq - high) > self.RESTART_GAP * self.stride:
            self.restarts += high is not None
            self.high[camera] = seq
            pending.clear()
            return []
        if seq > high:
            pending.update(range(high + self.stride, seq, self.stride))
            self.high[camera] = high = seq
        else:
            pending.discard(seq)  # a late arrival, not a loss
        lost = sorted(s for s in pending if s <= high - self.patience * self.stride)
        pending.difference_update(lost)
        return lost

    def forget(self, camera: str) -> None:
        """Drop everything known of ``camera`` (its next number starts counting afresh, not as a restart)."""
        self.high.pop(camera, None)
        self.pending.pop(camera, None)
