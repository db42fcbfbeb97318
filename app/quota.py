"""Per-client upload quota: bytes a client may send in a sliding hour.

Kept in the API process (one window per client address); with several API replicas each
enforces its own share. Clients are told when enough of their quota frees up.
"""

from __future__ import annotations

import threading
import time
from collections import deque

WINDOW_S = 3600.0


class UploadQuota:
    def __init__(self, bytes_per_hour: int, clock=time.monotonic) -> None:
        self.limit = bytes_per_hour
        self.clock = clock
        self._sent: dict[str, deque[tuple[float, int]]] = {}
        self._lock = threading.Lock()
        self._swept = clock()

    def admit(self, client: str, size: int) -> float | None:
        """Record ``size`` bytes for ``client``; or, over quota, the seconds until it fits."""
        if self.limit <= 0:
            return None
        now = self.clock()
        with self._lock:
            if now - self._swept >= WINDOW_S:
                self._sweep(now)
            window = self._sent.setdefault(client, deque())
            while window and window[0][0] <= now - WINDOW_S:
                window.popleft()
            used = sum(n for _, n in window)
            if used + size <= self.limit:
                window.append((now, size))
                return None
            if size > self.limit:
                return WINDOW_S
            # The oldest entries leave the window first: wait until enough of them have.
            freed, wait = 0, WINDOW_S
            for t, n in window:
                freed += n
                if used - freed + size <= self.limit:
                    wait = t + WINDOW_S - now
                    break
            return max(wait, 1.0)

    def _sweep(self, now: float) -> None:
        """Forget clients with nothing left in their window (one entry per address otherwise)."""
        for client in [c for c, w in self._sent.items() if not w or w[-1][0] <= now - WINDOW_S]:
            del self._sent[client]
        self._swept = now

    def __len__(self) -> int:
        return len(self._sent)
