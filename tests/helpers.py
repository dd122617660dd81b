"""Helpers shared by the tests (not fixtures: those are in conftest.py)."""

from __future__ import annotations

import time
from typing import Callable


def wait_until(cond: Callable[[], bool], timeout: float, period: float = 0.1) -> bool:
    """Poll ``cond`` every ``period`` seconds until it is true (True) or ``timeout`` passed (its last value)."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        if cond():
            return True
        time.sleep(period)
    return cond()
