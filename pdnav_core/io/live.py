"""Live frame sources (RTSP/HTTP streams, camera devices) that reconnect when they fail.

A camera that cannot be reached, or a stream that drops mid-run, must not end ingest quietly: the robot
would lose that camera until someone restarts it. :func:`reconnecting` wraps a source factory (a function
that opens the source and returns an iterator of its frames) and reopens it with exponential backoff,
reporting every failure by reason, until frames flow again or ``max_tries`` consecutive attempts failed
(then :class:`SourceGaveUp`). The loop is pure: opening, waiting and reporting are injected, so it is tested
with fake sources and fake clocks, and the ingest service plugs OpenCV and its stop event in.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Iterator, TypeVar

from pdnav_core.errors import InputError, PdnavError

T = TypeVar("T")

SOURCE_OPEN = "source_open"
"""Error reason: an attempt to open the source failed (or it opened but delivered no frame)."""
SOURCE_LOST = "source_lost"
"""Error reason: a source that was delivering frames stopped (read failure, stream end, timeout)."""


def is_live(spec: str) -> bool:
    """Whether an input spec is a live source: a camera device index or a stream URL (else a file or folder)."""
    return spec.isdigit() or "://" in spec


def live_source(spec: str) -> str | int:
    """The OpenCV source of a live input spec: the device index as an int, else the URL."""
    return int(spec) if spec.isdigit() else spec


class SourceLost(InputError):
    """A live source that stopped delivering frames."""


class SourceGaveUp(PdnavError):
    """A live source that could not be (re)opened in the allowed number of consecutive attempts."""


@dataclass(frozen=True)
class Backoff:
    """Delays between reconnect attempts: ``initial`` seconds, times ``factor`` per failed attempt, at most
    ``maximum``; so a short glitch is bridged at once and a long outage costs few attempts."""

    initial: float = 0.5
    factor: float = 2.0
    maximum: float = 10.0

    def __post_init__(self) -> None:
        if not (self.initial > 0 and self.factor >= 1 and self.maximum >= self.initial):
            raise InputError(f"backoff needs initial > 0, factor >= 1, maximum >= initial; got {self}")

    def delay(self, retry: int) -> float:
        """Seconds to wait before reopen attempt ``retry`` (0-based count of consecutive failed attempts)."""
        delay = self.initial
        for _ in range(max(retry, 0)):
            if delay >= self.maximum:
                break
            delay *= self.factor
        return min(delay, self.maximum)


def reconnecting(
    open_frames: Callable[[], Iterator[T]],
    name: str,
    wait: Callable[[float], bool],
    report: Callable[[str, Exception], None],
    retrying: Callable[[float], None],
    backoff: Backoff = Backoff(),
    max_tries: int = 0,
) -> Iterator[T]:
    """Frames of ``open_frames()``, reopened whenever opening fails (a PdnavError) or the frames stop.

    ``report(reason, exc)`` is called for each failure (:data:`SOURCE_OPEN` or :data:`SOURCE_LOST`),
    ``retrying(delay)`` when a reopen is scheduled, and ``wait(delay)`` sleeps between attempts, returning
    True when the caller asked to stop (the iterator then simply ends). An attempt succeeds once it delivers
    a frame; after ``max_tries`` consecutive failed attempts (0 = never give up) SourceGaveUp is raised."""
    if max_tries < 0:
        raise InputError(f"max_tries must be >= 0 (0 = retry forever), got {max_tries}")
    failures = 0
    while True:
        delivered = False
        try:
            for frame in open_frames():
                delivered, failures = True, 0
                yield frame
            raise SourceLost(f"{name}: the stream ended")
        except PdnavError as exc:
            if delivered:
                report(SOURCE_LOST, exc)
            else:
                failures += 1
                report(SOURCE_OPEN, exc)
                if max_tries and failures >= max_tries:
                    raise SourceGaveUp(f"{name}: gave up after {failures} failed attempt(s) to open it; "
                                       f"last error: {exc}") from None
        delay = backoff.delay(failures - 1)
        retrying(delay)
        if wait(delay):
            return
