"""In-process LRU caches for loaded models and rendered frames.

Keys include the model's identity, so a retrained sequence never serves an old frame.
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from typing import Callable, Generic, Hashable, TypeVar

V = TypeVar("V")


class LRU(Generic[V]):
    """Least recently used first out, once the entries' total weight passes ``capacity``.

    The weight is 1 per entry unless ``weigh`` says otherwise (frames weigh their bytes, so
    the cache is bounded in memory, not in count: one 256³ mesh outweighs a thousand points).
    A value heavier than the whole capacity is returned but not kept.
    """

    def __init__(self, capacity: int, weigh: Callable[[V], int] = lambda _: 1) -> None:
        self.capacity, self.weigh = capacity, weigh
        self.weight = 0
        self._data: OrderedDict[Hashable, tuple[V, int]] = OrderedDict()
        self._lock = threading.Lock()

    def get_or_make(self, key: Hashable, make: Callable[[], V]) -> tuple[V, bool]:
        """(value, was_cached)."""
        hit = self.peek(key)
        if hit is not None:
            return hit, True
        value = make()
        size = self.weigh(value)
        if size > self.capacity:
            return value, False
        with self._lock:
            if key in self._data:  # made meanwhile by another thread
                self.weight -= self._data.pop(key)[1]
            self._data[key] = (value, size)
            self.weight += size
            while self.weight > self.capacity:
                self.weight -= self._data.popitem(last=False)[1][1]
        return value, False

    def peek(self, key: Hashable) -> V | None:
        """The value if cached (and now most recent), else None; never makes one (so the
        values cached must not be None)."""
        with self._lock:
            if key not in self._data:
                return None
            self._data.move_to_end(key)
            return self._data[key][0]

    def drop(self, predicate: Callable[[Hashable], bool]) -> None:
        with self._lock:
            for k in [k for k in self._data if predicate(k)]:
                self.weight -= self._data.pop(k)[1]


class Expiring(Generic[V]):
    """A few values kept for ``ttl_s`` seconds each (at most ``capacity``, oldest out)."""

    def __init__(self, ttl_s: float, capacity: int = 1024) -> None:
        self.ttl_s, self.capacity = ttl_s, capacity
        self._data: OrderedDict[Hashable, tuple[V, float]] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: Hashable) -> V | None:
        with self._lock:
            hit = self._data.get(key)
            if hit is None or hit[1] < time.monotonic():
                self._data.pop(key, None)
                return None
            return hit[0]

    def put(self, key: Hashable, value: V) -> None:
        if self.ttl_s <= 0:
            return
        with self._lock:
            self._data[key] = (value, time.monotonic() + self.ttl_s)
            self._data.move_to_end(key)
            while len(self._data) > self.capacity:
                self._data.popitem(last=False)

    def drop(self, key: Hashable) -> None:
        with self._lock:
            self._data.pop(key, None)
