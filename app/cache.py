"""In-process LRU caches for loaded models and rendered frames.

Keys include the model's identity, so a retrained sequence never serves an old frame.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from typing import Callable, Generic, Hashable, TypeVar

V = TypeVar("V")


class LRU(Generic[V]):
    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self._data: OrderedDict[Hashable, V] = OrderedDict()
        self._lock = threading.Lock()

    def get_or_make(self, key: Hashable, make: Callable[[], V]) -> tuple[V, bool]:
        """(value, was_cached)."""
        with self._lock:
            if key in self._data:
                self._data.move_to_end(key)
                return self._data[key], True
        value = make()
        with self._lock:
            self._data[key] = value
            self._data.move_to_end(key)
            while len(self._data) > self.capacity:
                self._data.popitem(last=False)
        return value, False

    def drop(self, predicate: Callable[[Hashable], bool]) -> None:
        with self._lock:
            for k in [k for k in self._data if predicate(k)]:
                del self._data[k]
