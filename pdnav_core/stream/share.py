"""K workers splitting one stream by sequence number: which frames a worker owns and which of them it lost.

Worker ``i`` of ``K`` owns the frames with ``seq % K == i``. Upstream reports the numbers it lost (a message's
``skipped``); a worker counts as its own drops only the owned numbers it finds missing that upstream did not
report, and passes both on downstream. Who the K workers are (fixed, or followed through liveliness tokens)
is the service's business (services.workers); this is the bookkeeping.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass
from typing import Sequence

from pdnav_core.schema import MAX_CAMERAS
from pdnav_core.stream.gaps import SeqGaps


@dataclass(frozen=True)
class Accounted:
    """What one owned message told about the stream before it."""

    skipped: list[int]
    """Numbers to tell downstream as lost (found here or reported upstream), sorted."""
    dropped: int
    """Owned numbers found lost now that upstream had not reported: this worker's own drops."""
    restarted: bool
    """The message's number says its source restarted or renumbered (SeqGaps), not that frames were lost."""
    evicted: int
    """Cameras forgotten to stay within MAX_CAMERAS."""


class WorkerShare:
    """The share of worker ``i`` of ``k`` and its loss bookkeeping, per camera (thread-safe: the membership
    may change on another thread than the one accounting).

    ``patience``: owned numbers to wait past a missing one before calling it lost (see SeqGaps). At most
    MAX_CAMERAS cameras are remembered (the one heard of longest ago is forgotten), and reported numbers
    farther from the stream than SeqGaps waits for are not kept, so no input grows the state without bound."""

    def __init__(self, k: int = 1, i: int = 0, patience: int = 0) -> None:
        self.k = k
        self.i = i
        self.patience = patience
        self.gaps = SeqGaps(stride=k, patience=patience)
        self.reported: OrderedDict[str, set[int]] = OrderedDict()  # per camera, least recently seen first
        self._settle_until = float("-inf")
        self._lock = threading.Lock()

    def resize(self, k: int, i: int) -> bool:
        """Become worker ``i`` of ``k``; True when that is a change (the gap counting then starts afresh)."""
        with self._lock:
            if (k, i) == (self.k, self.i):
                return False
            self.k, self.i = k, i
            self.gaps = SeqGaps(stride=k, patience=self.patience)
            return True

    def settle(self, until: float) -> None:
        """Own no frame before time ``until`` (of the clock passed to ``owns``)."""
        with self._lock:
            self._settle_until = until

    def owns(self, seq: int, now: float) -> bool:
        """Whether frame ``seq`` is this worker's at time ``now``."""
        with self._lock:
            return seq % self.k == self.i and now >= self._settle_until

    def account(self, camera: str, seq: int, known: Sequence[int] = ()) -> Accounted:
        """Record owned frame ``seq`` of ``camera``, whose upstream reported ``known`` lost (remembered across
        messages): the owned frames found lost before it that upstream did not report are this worker's drops."""
        with self._lock:
            restarts = self.gaps.restarts
            missed = set(self.gaps.update(camera, seq))
            restarted = self.gaps.restarts > restarts
            reported = self.reported.setdefault(camera, set())
            self.reported.move_to_end(camera)
            evicted = self._forget_oldest()
            reported.update(known)
            own = missed - reported
            reported.difference_update(missed)
            span = SeqGaps.RESTART_GAP * self.k  # numbers further from seq are never waited for: not kept
            reported.difference_update([s for s in reported if abs(s - seq) > span])
        return Accounted(sorted(own | set(known)), len(own), restarted, evicted)

    def _forget_oldest(self) -> int:
        """Forget the cameras heard of longest ago beyond MAX_CAMERAS; returns how many (lock held)."""
        n = 0
        while len(self.reported) > MAX_CAMERAS:
            camera, _ = self.reported.popitem(last=False)
            self.gaps.forget(camera)
            n += 1
        return n
