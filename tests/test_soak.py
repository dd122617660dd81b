"""The soak run: its report as a unit (memory growth, flow windows, errors), and a short real run of
``pdnav bench soak`` (the CI version of the 10-minute run; the target is the same: memory growth <= 10%
after warm-up, no errors, tracks and fresh plans in every window)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from pdnav.soak import MIB, SoakSample, rss_bytes, soak_report

REPO = Path(__file__).resolve().parents[1]


def _sample(t: float, rss_mib: float, tracked: int, replans: int, errors: int = 0) -> SoakSample:
    return SoakSample(t, {"tracker": int(rss_mib * MIB)}, tracked, replans, {"tracker": errors})


def test_rss_of_this_process_and_of_a_gone_one() -> None:
    assert rss_bytes(os.getpid()) > 10 * MIB
    assert rss_bytes(2**22 + 12345) is None  # above the kernel's pid limit: never a live process


def test_report_growth_windows_and_errors() -> None:
    samples = [_sample(t, 100 + (50 if t < 10 else t / 10), 10 * t, t // 2) for t in range(0, 101, 5)]
    report = soak_report(samples, warmup_s=10, window_s=30)
    mem = report["memory"]["tracker"]
    assert mem["rss_warm_mib"] == pytest.approx(101.0, abs=0.05)  # the warm-up's 150 MiB is not the baseline
    assert mem["rss_end_mib"] == pytest.approx(110.0, abs=0.05)
    assert mem["growth_pct"] == pytest.approx(100 * (110 / 101 - 1), abs=0.01)
    assert report["max_growth_pct"] == mem["growth_pct"]
    assert [(w["t0"], w["t1"]) for w in report["windows"]] == [(10, 40), (40, 70), (70, 100)]
    assert report["all_windows_flowing"] is True
    assert report["errors_after_warmup"] == {"tracker": 0}


def test_report_flags_a_window_without_fresh_plans_and_new_errors() -> None:
    samples = [_sample(t, 100, 10 * t, min(t, 40) // 2, errors=1 if t >= 60 else 0) for t in range(0, 101, 5)]
    report = soak_report(samples, warmup_s=10, window_s=30)
    assert [w["replans"] for w in report["windows"]] == [15, 0, 0]
    assert report["all_windows_flowing"] is False
    assert report["errors_after_warmup"] == {"tracker": 1}


def test_report_needs_samples_after_warmup() -> None:
    with pytest.raises(ValueError, match="run longer"):
        soak_report([_sample(0, 100, 0, 0), _sample(5, 100, 1, 1)], warmup_s=10)


def test_short_soak_run_meets_the_target(shared: Path) -> None:
    cmd = [sys.executable, "-m", "pdnav.cli.main", "bench", "soak", "--minutes", "0.5", "--warmup", "10",
           "--window", "10", "--sample-period", "2"]
    out = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=240)
    assert out.returncode == 0, out.stderr[-3000:]
    line = json.loads(out.stdout.strip().splitlines()[-1])
    assert set(line["memory"]) == {"ingest", "proposal0", "verifier0", "tracker", "planner", "viewer"}
    assert line["max_growth_pct"] <= 10.0, line["memory"]
    assert len(line["windows"]) >= 2 and line["all_windows_flowing"], line["windows"]
    assert not any(line["errors_at_end"].values()), line["errors_at_end"]
    assert line["counters"]["tracker/tracker"]["processed"] > 50
