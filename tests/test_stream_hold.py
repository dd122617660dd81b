"""The bounded hold buffer that the viewer and the probe keep messages in until their partners arrive."""

from __future__ import annotations

import pytest

from pdnav_core.errors import ConfigError
from pdnav_core.stream.hold import HoldBuffer


def test_the_newest_items_are_held_and_what_leaves_is_returned() -> None:
    hold: HoldBuffer[int, str] = HoldBuffer(3)
    assert [hold.put(k, f"v{k}") for k in (1, 2, 3)] == [[], [], []]
    assert hold.put(4, "v4") == ["v1"] and list(hold) == [2, 3, 4]
    assert hold.put(2, "w2") == [] and list(hold) == [3, 4, 2]  # put again: replaced, now the newest
    assert list(reversed(hold)) == [2, 4, 3] and hold.newest() == "w2" and hold.newest_key() == 2
    assert hold.get(3) == "v3" and hold.get(1) is None and 3 in hold and 1 not in hold
    assert hold.pop(3) == "v3" and hold.pop(3) is None and len(hold) == 2
    assert hold.pop_oldest() == "v4" and hold.values() == ["w2"]
    assert hold.clear() == ["w2"] and len(hold) == 0 and hold.newest() is None and hold.newest_key() is None


def test_a_hold_buffer_holds_at_least_one_item() -> None:
    with pytest.raises(ConfigError):
        HoldBuffer(0)
