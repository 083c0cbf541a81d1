"""The bag player's playback, ROS-free: what it plays (Playback), when each frame is due (RateClock) and which
acknowledgements have come back (Acks)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

from uda_ros.errors import InputError
from uda_ros.frames import Frame
from uda_ros.graph.rounds import SequenceInfo
from uda_ros.io.bag_reader import BagReader
from uda_ros.io.sim_rooms import played_rooms
from uda_ros.io.split import adapt_count, restamped, shift_to_follow
from uda_ros.io.topics import BagTopics


@dataclass(frozen=True)
class Playback:
    """A bag and, with a test bag, the test bag's frames right after it (restamped by test_shift): the whole bag
    then adapts and the test bag's frames are only segmented and evaluated (the cross-sequence protocol); without
    one the last (1 - adapt_fraction) of the bag tests, as in `uda-ros adapt`."""

    reader: BagReader
    test_reader: BagReader | None
    test_shift: int
    sequence: SequenceInfo

    @classmethod
    def open(cls, bag: str, test_bag: str, adapt_fraction: float, topics: BagTopics) -> Playback:
        reader = BagReader(bag, topics)
        stamps = reader.stamps()  # the split is over the frames the reader yields, like adapt's
        played = [(bag, list(stamps))]
        test_reader, test_shift = None, 0
        if test_bag:
            test_reader = BagReader(test_bag, topics)
            test_stamps = test_reader.stamps()
            if not test_stamps:
                raise InputError(f"{test_bag}: no frames to test on")
            test_shift = shift_to_follow(stamps, test_stamps)
            played.append((test_bag, [s + test_shift for s in test_stamps]))
            n_adapt = len(stamps)
            stamps += [s + test_shift for s in test_stamps]
        else:
            n_adapt = adapt_count(len(reader), adapt_fraction)
        sequence = SequenceInfo(source=str(Path(bag).resolve()), frames=len(stamps),
                                adapt_frames=min(n_adapt, len(stamps)),
                                test_start_ns=stamps[n_adapt] if n_adapt < len(stamps) else None,
                                has_semantic_gt=reader.has_semantic_gt, has_instance_gt=reader.has_instance_gt,
                                rooms=played_rooms(played))
        return cls(reader, test_reader, test_shift, sequence)

    def frames(self, passes: int, on_pass: Callable[[int], None]) -> Iterator[tuple[int, Frame]]:
        """(pass, frame) over `passes` passes; on_pass(n) before each pass after the first."""
        for n in range(passes):
            if n:
                on_pass(n)
            yield from ((n, f) for f in self.reader)
            if self.test_reader is not None:
                yield from ((n, f) for f in restamped(self.test_reader, self.test_shift))


class RateClock:
    """When a frame is due at a real-time factor (rate; test_rate for test frames where >= 0; 0: at once): the
    clock starts again at the first frame, where the rate changes and after restart() (a pause)."""

    def __init__(self, rate: float, test_rate: float, clock: Callable[[], float] = time.monotonic) -> None:
        self._rates, self._clock = (rate, test_rate), clock
        self.rate = rate
        self._first: int | None = None
        self._t_start = 0.0

    def restart(self) -> None:
        self._first = None

    def delay(self, stamp_ns: int, test: bool) -> float:
        """Seconds to wait before the frame at stamp_ns is sent."""
        rate, test_rate = self._rates
        frame_rate = test_rate if test and test_rate >= 0 else rate
        now = self._clock()
        if self._first is None or frame_rate != self.rate:
            self._t_start, self._first, self.rate = now, stamp_ns, frame_rate
        if self.rate <= 0:
            return 0.0
        return max(0.0, self._t_start + (stamp_ns - self._first) / 1e9 / self.rate - now)


class Acks:
    """The stamps each acknowledgement topic has echoed; wait() blocks until one is on every topic given."""

    def __init__(self) -> None:
        self._seen: dict[str, set[int]] = {}
        self._changed = threading.Condition()

    def watch(self, topic: str) -> None:
        self._seen[topic] = set()

    def add(self, topic: str, stamp: int) -> None:
        with self._changed:
            self._seen[topic].add(stamp)
            self._changed.notify_all()

    def wake(self) -> None:
        """Waiters look at `stopping` again (the node closes)."""
        with self._changed:
            self._changed.notify_all()

    def wait(self, stamp: int, topics: list[str], timeout_s: float, stopping: threading.Event) -> list[str]:
        """The topics that did not echo `stamp` within timeout_s (none once stopping is set); stamps up to it are
        forgotten, as they are never waited for again."""
        deadline = time.monotonic() + timeout_s
        missing = []
        with self._changed:
            for topic in topics:
                if not self._changed.wait_for(lambda topic=topic: stamp in self._seen[topic] or stopping.is_set(),
                                              max(0.0, deadline - time.monotonic())):
                    missing.append(topic)
            for seen in self._seen.values():
                seen.difference_update([s for s in seen if s <= stamp])
        return missing
