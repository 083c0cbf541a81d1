"""A one-item hand-over slot between a message callback and a worker thread: the newest item wins.

A segmentation network slower than the camera must not build a queue (latency would grow without
bound); it should always work on the newest frame. Items replaced before the worker took them are
counted as drops.
"""

from __future__ import annotations

import threading
from typing import Generic, TypeVar

T = TypeVar("T")


class KeepLatest(Generic[T]):
    """Thread-safe single slot. put() never blocks; get() blocks until an item, a timeout or close()."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._item: T | None = None
        self._full = False
        self._closed = False
        self.received = 0
        self.dropped = 0

    def put(self, item: T) -> bool:
        """Offer an item; returns True when it replaced one the worker had not taken (a drop)."""
        with self._cond:
            replaced = self._full
            self._item, self._full = item, True
            self.received += 1
            self.dropped += replaced
            self._cond.notify()
            return replaced

    def get(self, timeout: float | None = None) -> T | None:
        """The newest item (emptying the slot), or None after `timeout` seconds or once closed."""
        with self._cond:
            if not self._cond.wait_for(lambda: self._full or self._closed, timeout):
                return None
            if not self._full:
                return None
            item, self._item, self._full = self._item, None, False
            return item

    def close(self) -> None:
        """Wake and release every waiting get(); later puts are still accepted but nobody need take them."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    @property
    def closed(self) -> bool:
        return self._closed

    def drop_rate(self) -> float:
        """Fraction of received items that were replaced unprocessed."""
        with self._cond:
            return self.dropped / self.received if self.received else 0.0
