"""Exact-stamp synchronisation of several topics with bounded buffers (message_filters' ExactTime, in core).

Every message of one camera frame carries the same header.stamp (docs/CONTRACT.md section 1),
and each topic is published in stamp order. So once every required topic has delivered stamp s,
no incomplete stamp older than s can ever complete: those are discarded ("superseded"), not kept
until they fall out of the buffer.

Only a match moves the watermark (the newest matched stamp): a message whose stamp completes no
frame (one stamped 0, in 2033, or by a driver's glitch) never makes later real frames "old".
A stamp far ahead of the watermark (more than `ahead_ns`) is held aside, outside the buffers'
capacity, and dropped with a warning once `capacity` frames below it have matched; should it complete
(the clock stepped forward), it matches like any other. Duplicates and late parts are judged against
the last `capacity` matches. When every required topic delivers one stamp behind the watermark, the
clock went back (a new walk, a bag played again, a reset simulator): the sync starts a new timeline
from that frame and its Match carries a TimeJump, so the node can log it and decide about its map.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

REJECT_UNSTAMPED = "unstamped"
REJECT_DUPLICATE = "duplicate"
REJECT_LATE = "late"
#: A stamp held aside far ahead of the frames, dropped after `capacity` matches below it.
REJECT_AHEAD = "ahead"

#: How far ahead of the newest match a stamp may be before it is held aside: a few frames of a slow camera.
AHEAD_NS = 5_000_000_000


class StampRejected(ValueError):
    """A message the sync did not take; `reason` is one of the REJECT_* names, str() says why."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True)
class TimeJump:
    """Every required topic went back in time together: the newest stamp matched before, the first after."""

    previous_ns: int
    stamp_ns: int

    def describe(self) -> str:
        return (f"time jump: a frame at {self.stamp_ns} ns after frames up to {self.previous_ns} ns "
                f"({(self.previous_ns - self.stamp_ns) / 1e9:.1f} s back)")


@dataclass(frozen=True)
class Match:
    """All parts of one stamp: every required topic, and the optional ones that had arrived.

    jump: set on the first frame of a new timeline. warnings: stamps held aside that this match gave up on,
    (topic, line) each, for the node to log."""

    stamp_ns: int
    items: dict[str, Any]
    jump: TimeJump | None = None
    warnings: tuple[tuple[str, str], ...] = ()


@dataclass
class SyncStats:
    matched: int = 0
    #: Stamps evicted because a topic's buffer was full (a topic it needed lagged too far behind).
    dropped: int = 0
    #: Incomplete stamps older than a matched one: a required part never came (e.g. a frame without pose).
    superseded: int = 0
    #: Time jumps (the clock went back), each the start of a new timeline.
    jumps: int = 0
    rejected: dict[str, int] = field(default_factory=lambda: {
        REJECT_UNSTAMPED: 0, REJECT_DUPLICATE: 0, REJECT_LATE: 0, REJECT_AHEAD: 0})

    def describe(self) -> str:
        """The counts a stall report names: why messages did not make frames."""
        parts = [f"{n} {reason}" for reason, n in self.rejected.items() if n]
        parts += [f"{n} {what}" for what, n in (("evicted", self.dropped), ("incomplete", self.superseded),
                                               ("time jumps", self.jumps)) if n]
        return ", ".join(parts) or "no message rejected"


class ExactStampSync:
    """Buffers messages per topic, keyed by stamp, and emits a Match when all required topics have a stamp.

    capacity bounds each topic's buffer; beyond it the topic's longest-waiting stamp is evicted (with its
    parts on every other topic) and counted in stats.dropped. Stamps held aside far ahead and the
    parts behind the watermark are bounded by capacity too. Not thread-safe: call from one thread.
    """

    def __init__(self, required: Sequence[str], optional: Sequence[str] = (), *, capacity: int = 30,
                 ahead_ns: int = AHEAD_NS) -> None:
        if not required:
            raise ValueError("ExactStampSync needs at least one required topic")
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        overlap = set(required) & set(optional)
        if overlap:
            raise ValueError(f"topics both required and optional: {sorted(overlap)}")
        self.required = tuple(required)
        self.optional = tuple(optional)
        self.topics = (*self.required, *self.optional)
        self.capacity = capacity
        self.ahead_ns = ahead_ns
        self.stats = SyncStats()
        self._reset()

    def _reset(self) -> None:
        self._buffers: dict[str, dict[int, Any]] = {t: {} for t in self.topics}
        #: Parts older than the watermark, not of a recent match: the start of a new timeline, or stale.
        self._behind: dict[str, dict[int, Any]] = {t: {} for t in self.topics}
        #: The last `capacity` matches: stamp -> the topics that were part of it.
        self._recent: dict[int, frozenset[str]] = {}
        self._recent_order: deque[int] = deque()
        #: Stamps held aside far ahead -> matches below them so far.
        self._ahead_age: dict[int, int] = {}
        self._watermark = -1

    def add(self, topic: str, stamp_ns: int, item: Any) -> Match | None:
        """Take one message; returns the Match it completes, if any. Raises StampRejected (and counts it) for
        stamp 0 (unset), a repeated stamp, or a part arriving after its frame matched or behind the watermark."""
        if topic not in self._buffers:
            raise KeyError(f"{topic}: not a topic of this sync ({', '.join(self.topics)})")
        stamp_ns = int(stamp_ns)
        if stamp_ns <= 0:
            self._reject(REJECT_UNSTAMPED, f"{topic}: stamp {stamp_ns} ns is unset (0); message skipped")
        if stamp_ns in self._buffers[topic]:
            self._reject(REJECT_DUPLICATE, f"{topic}: stamp {stamp_ns} ns repeats one already taken; message skipped")
        if stamp_ns == self._watermark:  # the frame just matched: sent again, or a late optional part
            self._reject(*self._repeat(topic, stamp_ns))
        if stamp_ns < self._watermark:
            return self._add_behind(topic, stamp_ns, item)
        buf = self._buffers[topic]
        buf[stamp_ns] = item
        near = [s for s in buf if not self._is_ahead(s)]
        if len(near) < len(buf) - self.capacity:  # held ahead, bounded too even while no frame matches
            self._drop_ahead(next(s for s in buf if self._is_ahead(s)))
        if len(near) > self.capacity:
            # The one that waited longest, not the smallest stamp: before the first match there is no watermark
            # to hold stray stamps aside by, and stray ones that came early must not push the real frames out.
            self._evict(near[0])
        if all(stamp_ns in self._buffers[t] for t in self.required):
            return self._match(stamp_ns)
        return None

    def _reject(self, reason: str, text: str) -> None:
        self.stats.rejected[reason] += 1
        raise StampRejected(reason, text)

    def _is_ahead(self, stamp_ns: int) -> bool:
        return self._watermark >= 0 and stamp_ns > self._watermark + self.ahead_ns

    def _repeat(self, topic: str, stamp_ns: int) -> tuple[str, str]:
        """(reason, text) for a part at or behind the watermark that starts no new timeline."""
        if topic in self._recent.get(stamp_ns, ()):
            return REJECT_DUPLICATE, f"{topic}: stamp {stamp_ns} ns repeats a frame already matched; message skipped"
        if stamp_ns in self._recent:
            return REJECT_LATE, f"{topic}: stamp {stamp_ns} ns arrived after its frame was matched without it; " \
                                "message skipped"
        return REJECT_LATE, (f"{topic}: stamp {stamp_ns} ns is older than the frames matched up to {self._watermark} "
                             "ns; message skipped (kept a while in case the clock went back)")

    def _add_behind(self, topic: str, stamp_ns: int, item: Any) -> Match:
        behind = self._behind[topic]
        if stamp_ns in behind:
            self._reject(REJECT_DUPLICATE, f"{topic}: stamp {stamp_ns} ns repeats one already taken; message skipped")
        behind[stamp_ns] = item
        if len(behind) > self.capacity:
            del behind[min(behind)]
        if not all(stamp_ns in self._behind[t] for t in self.required):
            self._reject(*self._repeat(topic, stamp_ns))
        return self._jump(stamp_ns)

    def _jump(self, stamp_ns: int) -> Match:
        """A whole frame behind the watermark: a new timeline starts with it; its parts already behind carry on."""
        previous, behind = self._watermark, self._behind
        self._reset()
        self.stats.jumps += 1
        for topic, parts in behind.items():
            self._buffers[topic].update((s, v) for s, v in parts.items() if s >= stamp_ns)
        match = self._match(stamp_ns)
        return Match(match.stamp_ns, match.items, TimeJump(previous, stamp_ns), match.warnings)

    def _evict(self, stamp_ns: int) -> None:
        for buf in self._buffers.values():
            buf.pop(stamp_ns, None)
        self._ahead_age.pop(stamp_ns, None)
        self.stats.dropped += 1

    def _match(self, stamp_ns: int) -> Match:
        items = {t: self._buffers[t].pop(stamp_ns) for t in self.topics if stamp_ns in self._buffers[t]}
        older: set[int] = set()
        for buf in self._buffers.values():
            for s in [s for s in buf if s < stamp_ns]:
                del buf[s]
                older.add(s)
        self.stats.superseded += len(older)
        self._ahead_age = {s: age for s, age in self._ahead_age.items() if s > stamp_ns}
        self.stats.matched += 1
        self._watermark = stamp_ns
        self._recent[stamp_ns] = frozenset(items)
        self._recent_order.append(stamp_ns)
        if len(self._recent_order) > self.capacity:
            self._recent.pop(self._recent_order.popleft(), None)
        return Match(stamp_ns, items, warnings=self._age_ahead())

    def _age_ahead(self) -> tuple[tuple[str, str], ...]:
        """One more match below each stamp held ahead; those that reached `capacity` are dropped, a line each."""
        held = {s for buf in self._buffers.values() for s in buf if self._is_ahead(s)}
        self._ahead_age = {s: self._ahead_age.get(s, 0) + 1 for s in held}
        while len(self._ahead_age) > self.capacity:  # bounded: the oldest held goes first
            self._drop_ahead(max(self._ahead_age, key=self._ahead_age.get))
        warnings = []
        for s in [s for s, age in self._ahead_age.items() if age >= self.capacity]:
            topics = self._drop_ahead(s)
            warnings.append((topics[0], f"{', '.join(topics)}: stamp {s} ns, {(s - self._watermark) / 1e9:.0f} s ahead "
                                        f"of the frames, never completed ({self.capacity} frames below it matched); "
                                        "dropped"))
        return tuple(warnings)

    def _drop_ahead(self, stamp_ns: int) -> list[str]:
        topics = [t for t, buf in self._buffers.items() if stamp_ns in buf]
        for t in topics:
            del self._buffers[t][stamp_ns]
        self._ahead_age.pop(stamp_ns, None)
        self.stats.rejected[REJECT_AHEAD] += 1
        return topics

    def pending(self) -> dict[str, int]:
        """Buffered messages per topic (each at most `capacity`, besides stamps held ahead)."""
        return {t: len(b) for t, b in self._buffers.items()}
