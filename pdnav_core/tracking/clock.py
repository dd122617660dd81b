"""The world tracker's time policy: one time base per camera, so that no message and no clock step blinds it.

A camera's stamps are put on the tracker's time line as ``stamp - offset`` (offset 0 until its clock steps).
A message is refused when it lies more than ``max_future_s`` ahead of the tracker's clock (``stamp_future``;
only when a clock is given) or not after the camera's previous admitted message (``stamp_backwards``).
Refused messages are suspects of a clock step: once ``resync_messages`` consecutive ones agree with each other
(increasing stamps whose spacing matches their arrival spacing within ``resync_tolerance_s``), the camera's
time base is re-anchored so that the latest lands at its arrival time minus the camera's usual delay (without
a clock: one frame spacing after what the tracker already holds), and that message is admitted. A single bad
message among good ones is refused and moves nothing, since the next good one clears the suspects.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from pdnav_core.tracking.params import WorldTrackerParams

DELAY_HISTORY = 16
"""Admitted messages whose arrival delay the re-anchoring uses (their median, so one odd message cannot skew it)."""

_Suspect = tuple[float, float | None]  # (stamp, clock at arrival)


@dataclass
class CameraClock:
    """One camera's time base on the tracker's time line."""

    offset: float = 0.0
    """Tracker time = camera stamp - offset (s)."""
    last: float | None = None
    """Tracker time of the camera's last admitted message."""
    delays: deque = field(default_factory=lambda: deque(maxlen=DELAY_HISTORY))
    """Arrival minus tracker time of the recent admitted messages (s, >= 0); only with a clock."""
    suspects: list[_Suspect] = field(default_factory=list)
    """The consecutive refused messages that agree with each other."""

    def refusal(self, stamp: float, now: float | None, max_future_s: float) -> str | None:
        """Why a message stamped ``stamp`` arriving at ``now`` is refused (a rejection reason), or None."""
        t = stamp - self.offset
        if now is not None and t > now + max_future_s:
            return "stamp_future"
        if self.last is not None and t <= self.last:
            return "stamp_backwards"
        return None

    def suspect(self, stamp: float, now: float | None, params: WorldTrackerParams, held: float) -> float | None:
        """Record a refused message; when it completes ``resync_messages`` agreeing ones, re-anchor the time base
        so that it can be admitted and return the change of offset (s), else None. ``held``: the latest tracker
        time already fused or buffered (the anchor when there is no clock)."""
        if self.suspects and not _agree(self.suspects[-1], (stamp, now), params.resync_tolerance_s):
            self.suspects.clear()
        self.suspects.append((stamp, now))
        if len(self.suspects) < params.resync_messages:
            return None
        spacing = (stamp - self.suspects[0][0]) / (len(self.suspects) - 1)
        if now is None:
            base = max(held, self.last if self.last is not None else -np.inf)
            target = base + spacing if np.isfinite(base) else stamp
        else:
            target = now - (float(np.median(self.delays)) if self.delays else 0.0)
        step = (stamp - target) - self.offset
        self.offset += step
        self.last = None  # the old time base's history no longer applies
        return step

    def accept(self, stamp: float, now: float | None) -> float:
        """Admit a message: its tracker time, recorded as the camera's last."""
        t = stamp - self.offset
        self.last = t
        if now is not None:
            self.delays.append(max(0.0, now - t))
        self.suspects.clear()
        return t


def _agree(prev: _Suspect, cur: _Suspect, tolerance_s: float) -> bool:
    """Whether two consecutive refused messages share a time base: later stamp, spacing as their arrivals'."""
    (s0, n0), (s1, n1) = prev, cur
    if s1 <= s0:
        return False
    return n0 is None or n1 is None or abs((s1 - s0) - (n1 - n0)) <= tolerance_s
