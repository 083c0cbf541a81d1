"""The bag player's playback, ROS-free: what it plays (Playback) as which messages (frame_topics, frame_messages),
when each frame is due (RateClock), which acknowledgements have come back (Acks), whether a round is to be waited
for (RoundPause), where a restarted player resumes (PlayerProgress), and waiting for the graph to come up (poll)."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from uda_ros.errors import InputError
from uda_ros.frames import Frame
from uda_ros.graph.rounds import SequenceInfo
from uda_ros.io import image_codec as codec
from uda_ros.io.atomic import write_json
from uda_ros.io.bag_reader import BagReader
from uda_ros.io.sim_rooms import played_rooms
from uda_ros.io.split import adapt_count, restamped, shift_to_follow
from uda_ros.io.topics import BagTopics

T = TypeVar("T")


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


def frame_topics(topics: BagTopics, color_format: str) -> dict[str, tuple[str, str]]:
    """{part: (topic, message type)} of the messages a frame is played as; colour goes compressed in jpeg or png."""
    color = ((topics.color_compressed, codec.COMPRESSED_IMAGE) if color_format in ("jpeg", "png")
             else (topics.color, codec.IMAGE))
    return {"color": color, "depth": (topics.depth, codec.IMAGE), "info": (topics.camera_info, codec.CAMERA_INFO),
            "pose": (topics.pose, codec.POSE_STAMPED), "gt": (topics.semantic_gt, codec.IMAGE),
            "instance": (topics.instance_gt, codec.IMAGE)}


def frame_messages(frame: Frame, color_format: str, depth_encoding: str) -> Iterator[tuple[str, codec.Msg]]:
    """(part, message) of a frame in the order they are published, colour last; pose and ground truth only where the
    frame has them. Each is encoded as it is asked for: one is published before the next is encoded."""
    s = frame.stamp_ns
    yield "info", codec.encode_camera_info(frame.intrinsics, s)
    yield "depth", codec.encode_depth(frame.depth, s, depth_encoding)
    if frame.pose is not None:
        yield "pose", codec.encode_pose(frame.pose, s)
    if frame.semantic_gt is not None:
        yield "gt", codec.encode_mono8(frame.semantic_gt, s)
    if frame.instance_gt is not None:
        yield "instance", codec.encode_instance(frame.instance_gt, s)
    yield "color", codec.encode_color(frame.rgb, s, color_format)


def playing_line(bag: str, sequence: SequenceInfo, resume_after: int) -> str:
    """The log line of a player starting: the bag, its split, and where it resumes (resume_after < 0: at the start)."""
    return (f"{bag}: {sequence.frames} frames, {sequence.adapt_frames} adapt, test from {sequence.test_start_ns} ns"
            + (f"; resuming after {resume_after} ns" if resume_after >= 0 else ""))


def pass_line(n: int, passes: int, on_time_jump: str) -> str:
    """The log line of pass n (0: the first) of `passes` starting, which goes back in time."""
    return (f"pass {n + 1} of {passes}: playing the bag again from its start, back in time; the nodes take it as a "
            f"time jump (on_time_jump {on_time_jump})")


def poll(step: Callable[[T], T], done: Callable[[T], bool], start: T, timeout_s: float, stopping: threading.Event,
         period_s: float) -> T:
    """value = step(value) from `start`, every period_s, until done(value), timeout_s has passed or stopping is set;
    returns the last value (start where step never ran)."""
    deadline = time.monotonic() + timeout_s
    value = start
    while not done(value) and time.monotonic() < deadline and not stopping.is_set():
        value = step(value)
        if not done(value):
            time.sleep(period_s)
    return value


class RoundPause:
    """With pause_for_rounds: the newest round announced and the newest over (done or failed); the player waits
    while an announced round is not over."""

    def __init__(self) -> None:
        self.announced = self.over = -1
        self._changed = threading.Event()

    def announce(self, index: int) -> None:
        self.announced = max(self.announced, index)

    def status(self, status: dict[str, Any]) -> None:
        """The trainer's round status (rounds.parse_round_status)."""
        if status["state"] in ("done", "failed"):
            self.over = max(self.over, status["round"])
            self._changed.set()

    def wait(self, stopping: threading.Event, on_pause: Callable[[int], None]) -> bool:
        """Returns once no announced round is still being collected or trained (or stopping is set); True when it
        waited, after on_pause(round) first."""
        if self.announced <= self.over:
            return False
        on_pause(self.announced)
        while self.announced > self.over and not stopping.is_set():
            self._changed.wait(1.0)
            self._changed.clear()
        return True


class PlayerProgress:
    """RUN_DIR/player/progress.json: the last frame the player sent, for a restarted player to resume after it."""

    def __init__(self, run_dir: str | Path) -> None:
        self.path = Path(run_dir) / "player" / "progress.json"

    def resume_after(self) -> int:
        """The stamp of the last frame a previous run sent (-1: none)."""
        return json.loads(self.path.read_text())["last_stamp_ns"] if self.path.exists() else -1

    def write(self, last_stamp_ns: int, sent: int) -> None:
        write_json(self.path, {"last_stamp_ns": last_stamp_ns, "sent": sent})
