"""Soak run: the whole pipeline at full rate for minutes, watching every service's memory and output.

``pdnav bench soak`` plays a sequence in a closed loop (as ``pdnav bench pipeline`` does, with the viewer and
one page polling it) and samples, every ``period`` seconds, each service process's resident memory (VmRSS from
``/proc``), the tracks and plans that came out, and every service's error counter. ``soak_report`` turns the
samples into the figures the reliability target is stated in: memory growth from the end of the warm-up to
the end, and whether tracks and fresh plans flowed in every window of the run.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

MIB = 1024 * 1024


def rss_bytes(pid: int) -> int | None:
    """Resident memory of process ``pid`` in bytes (``VmRSS`` of /proc/<pid>/status), None once it is gone."""
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    for line in text.splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024  # the kernel writes kB
    return None


@dataclass
class SoakSample:
    """What the pipeline looked like at time ``t`` (s since the input started)."""

    t: float
    rss: dict[str, int]
    """Instance name -> resident bytes."""
    tracked: int
    """Tracks messages the probe has received so far."""
    replans: int
    """Plans the planner has computed so far (its ``processed`` counter; re-sends of a plan not included)."""
    errors: dict[str, int]
    """Instance name -> that service's ``errors`` counter."""


@dataclass
class SoakMonitor:
    """Samples a running pipeline every ``period`` seconds; pass it as ``run_pipeline(..., on_tick=monitor)``."""

    period: float = 5.0
    samples: list[SoakSample] = field(default_factory=list)
    _t0: float | None = None

    def __call__(self, launcher: Any, probe: Any) -> None:
        now = time.time()
        if self._t0 is None:
            self._t0 = now
        if self.samples and now - self._t0 - self.samples[-1].t < self.period:
            return
        rss = {name: r for name, proc in launcher.procs.items() if (r := rss_bytes(proc.pid)) is not None}
        with probe.lock:
            stats = {inst: s.counters for (_svc, inst), s in probe.stats.items()}
        replans = int(stats.get("planner", {}).get("processed", 0))
        errors = {inst: int(c.get("errors", 0)) for inst, c in stats.items() if inst != "probe"}
        self.samples.append(SoakSample(now - self._t0, rss, probe.tracked(), replans, errors))


def soak_report(samples: list[SoakSample], warmup_s: float, window_s: float = 30.0) -> dict[str, Any]:
    """Memory growth per service and output flow per window, from the samples after ``warmup_s``.

    Growth is (RSS at the last sample) / (RSS at the first sample after warm-up) - 1. A window of
    ``window_s`` seconds flows when it saw at least one new Tracks message and one freshly computed plan
    (the planner replans at least every 5 s, so a 30 s window without one means planning stopped)."""
    after = [s for s in samples if s.t >= warmup_s]
    if len(after) < 2:
        raise ValueError(f"soak: {len(after)} samples after the {warmup_s:.0f} s warm-up; run longer")
    first, last = after[0], after[-1]
    memory = {}
    for name in sorted(first.rss):
        warm, end = first.rss[name], last.rss.get(name)
        peak = max(s.rss.get(name, 0) for s in after)
        memory[name] = {"rss_warm_mib": round(warm / MIB, 1),
                        "rss_end_mib": None if end is None else round(end / MIB, 1),
                        "rss_peak_mib": round(peak / MIB, 1),
                        "growth_pct": None if end is None else round(100.0 * (end / warm - 1.0), 2)}
    windows = []
    start = first
    for s in after[1:]:
        if s.t - start.t >= window_s or s is last:
            windows.append({"t0": round(start.t, 1), "t1": round(s.t, 1), "tracks": s.tracked - start.tracked,
                            "replans": s.replans - start.replans})
            start = s
    errors = {name: n - first.errors.get(name, 0) for name, n in last.errors.items()}
    return {
        "measured_s": round(last.t - first.t, 1),
        "memory": memory,
        "max_growth_pct": max((m["growth_pct"] for m in memory.values() if m["growth_pct"] is not None), default=None),
        "windows": windows,
        "all_windows_flowing": all(w["tracks"] > 0 and w["replans"] > 0 for w in windows),
        "errors_after_warmup": errors,
        "errors_at_end": dict(last.errors),
        "track_messages_per_s": round((last.tracked - first.tracked) / max(last.t - first.t, 1e-9), 2),
        "replans_per_min": round(60.0 * (last.replans - first.replans) / max(last.t - first.t, 1e-9), 1),
    }
