"""In-process LRU caches for loaded models and rendered frames.

Keys include the model's identity, so a retrained sequence never serves an old frame.
"""

from __future__ import annotations

import threading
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
        with self._lock:
            if key in self._data:
                self._data.move_to_end(key)
                return self._data[key][0], True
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

    def drop(self, predicate: Callable[[Hashable], bool]) -> None:
        with self._lock:
            for k in [k for k in self._data if predicate(k)]:
                self.weight -= self._data.pop(k)[1]
