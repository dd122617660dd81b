"""The newest messages by key, bounded: what a consumer keeps to pair messages that arrive apart (a frame
with its detections and tracks)."""

from __future__ import annotations

from collections import OrderedDict
from typing import Generic, Hashable, Iterator, TypeVar

from pdnav_core.errors import ConfigError

K = TypeVar("K", bound=Hashable)
V = TypeVar("V")


class HoldBuffer(Generic[K, V]):
    """At most ``size`` items by key, oldest put first out; putting a key again makes it the newest.

    Not thread-safe: its owner holds the lock it already needs for the state around it."""

    def __init__(self, size: int) -> None:
        if size < 1:
            raise ConfigError(f"hold buffer size must be >= 1, got {size}")
        self.size = size
        self._items: OrderedDict[K, V] = OrderedDict()

    def put(self, key: K, value: V) -> list[V]:
        """Hold ``value`` as the newest under ``key`` (replacing what it held); returns the oldest items that
        left to stay within ``size``."""
        self._items.pop(key, None)
        self._items[key] = value
        return [self.pop_oldest() for _ in range(len(self._items) - self.size)]

    def get(self, key: K) -> V | None:
        return self._items.get(key)

    def pop(self, key: K) -> V | None:
        """Take the item under ``key`` out (None when not held)."""
        return self._items.pop(key, None)

    def pop_oldest(self) -> V:
        """Take the oldest item out (KeyError when empty)."""
        return self._items.popitem(last=False)[1]

    def newest(self) -> V | None:
        """The newest item, None when empty."""
        return next(reversed(self._items.values()), None)

    def newest_key(self) -> K | None:
        return next(reversed(self._items), None)

    def values(self) -> list[V]:
        """The items, oldest first."""
        return list(self._items.values())

    def clear(self) -> list[V]:
        """Take every item out; returns them, oldest first."""
        gone = list(self._items.values())
        self._items.clear()
        return gone

    def __len__(self) -> int:
        return len(self._items)

    def __contains__(self, key: object) -> bool:
        return key in self._items

    def __iter__(self) -> Iterator[K]:
        """Keys, oldest first."""
        return iter(self._items)

    def __reversed__(self) -> Iterator[K]:
        """Keys, newest first."""
        return reversed(self._items)
