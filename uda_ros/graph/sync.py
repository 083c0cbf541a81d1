"""Exact-stamp synchronisation of several topics with bounded buffers (message_filters' ExactTime, in core).

Every message of one camera frame carries the same header.stamp (docs/CONTRACT.md section 1),
and each topic is published in stamp order. So once every required topic has delivered stamp s,
no incomplete stamp older than s can ever complete: those are discarded ("superseded"), not kept
until they fall out of the buffer.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

REJECT_DUPLICATE = "duplicate"
REJECT_OUT_OF_ORDER = "out_of_order"
REJECT_LATE = "late"


class StampRejected(ValueError):
    """A message the sync did not take; `reason` is one of the REJECT_* names, str() says why."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True)
class Match:
    """All parts of one stamp: every required topic, and the optional ones that had arrived."""

    stamp_ns: int
    items: dict[str, Any]


@dataclass
class SyncStats:
    matched: int = 0
    #: Stamps evicted because a topic's buffer was full (a topic it needed lagged too far behind).
    dropped: int = 0
    #: Incomplete stamps older than a matched one: a required part never came (e.g. a frame without pose).
    superseded: int = 0
    rejected: dict[str, int] = field(default_factory=lambda: {REJECT_DUPLICATE: 0, REJECT_OUT_OF_ORDER: 0, REJECT_LATE: 0})


class ExactStampSync:
    """Buffers messages per topic, keyed by stamp, and emits a Match when all required topics have a stamp.

    capacity bounds each topic's buffer; beyond it the topic's oldest stamp is evicted (with its
    parts on every other topic) and counted in stats.dropped. Not thread-safe: call from one thread.
    """

    def __init__(self, required: Sequence[str], optional: Sequence[str] = (), *, capacity: int = 30) -> None:
        if not required:
            raise ValueError("ExactStampSync needs at least one required topic")
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        overlap = set(required) & set(optional)
        if overlap:
            raise ValueError(f"topics both required and optional: {sorted(overlap)}")
        self.required = tuple(required)
        self.optional = tuple(optional)
        self.capacity = capacity
        self.stats = SyncStats()
        self._buffers: dict[str, OrderedDict[int, Any]] = {t: OrderedDict() for t in (*self.required, *self.optional)}
        self._last_stamp: dict[str, int] = {}
        self._last_matched = -1

    def add(self, topic: str, stamp_ns: int, item: Any) -> Match | None:
        """Take one message; returns the Match it completes, if any. Raises StampRejected (and counts
        it) for a duplicate or out-of-order stamp on its topic, or a stamp not newer than the last match."""
        buf = self._buffers.get(topic)
        if buf is None:
            raise KeyError(f"{topic}: not a topic of this sync ({', '.join(self._buffers)})")
        stamp_ns = int(stamp_ns)
        last = self._last_stamp.get(topic, -1)
        if stamp_ns <= last:
            reason = REJECT_DUPLICATE if stamp_ns == last else REJECT_OUT_OF_ORDER
            self.stats.rejected[reason] += 1
            raise StampRejected(reason, f"{topic}: stamp {stamp_ns} ns {'repeats' if stamp_ns == last else 'is older than'} "
                                        f"the previous stamp {last} ns on this topic; message skipped")
        self._last_stamp[topic] = stamp_ns
        if stamp_ns <= self._last_matched:
            self.stats.rejected[REJECT_LATE] += 1
            raise StampRejected(REJECT_LATE, f"{topic}: stamp {stamp_ns} ns arrived after the frames up to "
                                             f"{self._last_matched} ns were matched; message skipped")
        buf[stamp_ns] = item
        if len(buf) > self.capacity:
            self._evict(next(iter(buf)))
        if all(stamp_ns in self._buffers[t] for t in self.required):
            return self._match(stamp_ns)
        return None

    def _evict(self, stamp_ns: int) -> None:
        for buf in self._buffers.values():
            buf.pop(stamp_ns, None)
        self.stats.dropped += 1

    def _match(self, stamp_ns: int) -> Match:
        items = {t: self._buffers[t][stamp_ns] for t in self._buffers if stamp_ns in self._buffers[t]}
        older: set[int] = set()
        for buf in self._buffers.values():
            while buf and next(iter(buf)) <= stamp_ns:
                s, _ = buf.popitem(last=False)
                if s != stamp_ns:
                    older.add(s)
        self.stats.superseded += len(older)
        self.stats.matched += 1
        self._last_matched = stamp_ns
        return Match(stamp_ns, items)

    def pending(self) -> dict[str, int]:
        """Buffered messages per topic (each at most `capacity`)."""
        return {t: len(b) for t, b in self._buffers.items()}
