"""What the trainer node collects, ROS-free: its frames by stamp (TrainerFrames), the round being collected and its
labels' arrival (Collecting), when that round is ready to train (Collected) and the source-domain frames read from
disk beside them (SourceDomain)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from uda_ros.errors import InputError
from uda_ros.graph import TOPIC_KEYFRAME, TOPIC_SEQUENCE
from uda_ros.graph.frame_store import FrameStore
from uda_ros.graph.rounds import Round, SequenceInfo
from uda_ros.graph.sync import ExactStampSync, Match, TimeJump
from uda_ros.graph.trainer_round import RoundRecord, complete_keyframes


class TrainerFrames:
    """Colour, Y* and ground truth (semantic, and instance ids when the sequence has both: report.json
    instance_purity) of every announced keyframe (frames/) and colour and ground truth of the test frames (test/),
    each exact-stamp synced into its store under state_dir; the syncs follow the sequence description."""

    def __init__(self, state_dir: Path, color_topic: str, pred_topic: str, gt_topic: str, capacity: int,
                 instance_topic: str | None = None) -> None:
        self.color_topic, self.pred_topic, self.gt_topic, self.capacity = color_topic, pred_topic, gt_topic, capacity
        self.instance_topic = instance_topic
        self.names = {color_topic: "rgb", pred_topic: "pt", gt_topic: "gt", instance_topic: "instance"}
        self.frames = FrameStore(Path(state_dir) / "frames")
        self.test = FrameStore(Path(state_dir) / "test")
        self.arrived = 0  # keyframe announcements and test colour heard, for the stall check
        self.sequence = SequenceInfo()
        self._make_syncs()

    def _make_syncs(self) -> None:
        gt = [self.gt_topic] if self.sequence.has_semantic_gt else []
        if gt and self.sequence.has_instance_gt and self.instance_topic:
            gt.append(self.instance_topic)
        self.keyframe_sync = ExactStampSync([self.color_topic, self.pred_topic, TOPIC_KEYFRAME, *gt],
                                            capacity=self.capacity)
        self.test_sync = ExactStampSync([self.color_topic, self.gt_topic], capacity=self.capacity)

    def set_sequence(self, sequence: SequenceInfo) -> bool:
        """A sequence description; True when it is new (the syncs start again)."""
        if sequence == self.sequence:
            return False
        self.sequence = sequence
        self._make_syncs()
        return True

    def add(self, topic: str, stamp: int, value: Any) -> tuple[bool, Match | None]:
        """One part of a frame (value None: a keyframe announcement); returns whether the frame is a test frame
        and the match it completed, already stored."""
        test = self.sequence.is_test(stamp)
        # Test colour counts only where ground truth comes to complete it.
        self.arrived += topic == TOPIC_KEYFRAME or (test and topic == self.color_topic
                                                    and self.sequence.has_semantic_gt)
        if test and topic in (self.color_topic, self.gt_topic):
            match, store = self.test_sync.add(topic, stamp, value), self.test
        elif not test:
            if topic == self.instance_topic and topic not in self.keyframe_sync.topics:
                return test, None  # instance ids without semantic ground truth: no purity to score
            if topic not in self.keyframe_sync.topics:
                raise InputError(f"{topic}: message at {stamp} ns for an adapt frame, but {TOPIC_SEQUENCE} says "
                                 "the sequence has no ground truth; skipped")
            match, store = self.keyframe_sync.add(topic, stamp, value), self.frames
        else:
            return test, None
        if match is not None:
            # Frames are stored by stamp: a replayed frame (after a time jump) replaces itself.
            store.put_many(match.stamp_ns, {self.names[t]: v for t, v in match.items.items() if t in self.names})
        return test, match

    def stall_counts(self) -> tuple[int, int, str]:
        k, t = self.keyframe_sync.stats, self.test_sync.stats
        return self.arrived, k.matched + t.matched, f"keyframes: {k.describe()}; test frames: {t.describe()}"

    def describe(self, rnd: Round | None) -> str:
        """The periodic log line: frames stored so far, and the round in progress."""
        text = "no round" if rnd is None else f"round {rnd.index} of {len(rnd.keyframes)} keyframes in progress"
        return (f"keyframes stored {self.keyframe_sync.stats.matched}, test frames stored "
                f"{self.test_sync.stats.matched}; {text}")


def sequence_line(sequence: SequenceInfo) -> str:
    """The log line of a new sequence description: where its test frames start, and whether it has ground truth."""
    return (f"sequence {sequence.source}: test frames from {sequence.test_start_ns} ns, "
            f"ground truth {'yes' if sequence.has_semantic_gt else 'no'}")


def jump_line(jump: TimeJump, test: bool, on_time_jump: str) -> str:
    """The log line of a time jump that restarted the keyframe (or test frame) sync."""
    return f"{jump.describe()}: {'test' if test else 'keyframe'} sync restarted (on_time_jump {on_time_jump})"


class Collecting:
    """The round being collected, then trained (None: none), when it started and when its last label came; shared
    by the trainer's callbacks and its round loop, under one lock."""

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self.round: Round | None = None
        self._last_label = self._started = 0.0
        self._clock = clock
        self._lock = threading.Lock()

    def current(self) -> Round | None:
        with self._lock:
            return self.round

    def start(self, rnd: Round, on_new: Callable[[Round], None] = lambda rnd: None) -> bool:
        """Collects `rnd` from now on; False (nothing done) when it is the round being collected already.
        on_new(rnd) runs first, under the lock, so no label of the round is stored before it (the trainer writes the
        round's announcement to disk there)."""
        with self._lock:
            if self.round is not None and self.round.index == rnd.index:
                return False
            on_new(rnd)
            self.round, self._last_label = rnd, self._clock()
            self._started = self._last_label
        return True

    def add_label(self, stamp: int, store: Callable[[Round], None]) -> None:
        """store(round) with a label at `stamp`, when it is one of the round's keyframes (else it is dropped: e.g. a
        late label of a finished round)."""
        with self._lock:
            rnd = self.round
            if rnd is None or stamp not in rnd.keyframes:
                return
            store(rnd)
            self._last_label = self._clock()

    def due(self, frames: FrameStore, record: RoundRecord, sets: Sequence[str], frame_grace_s: float,
            label_timeout_s: float) -> tuple[Round, int, str | None] | None:
        """The round to train now, how many of its keyframes are complete and why not all are (None: all are);
        None while there is no round or it is still being collected (Collected.ready)."""
        with self._lock:
            rnd, now = self.round, self._clock()
            idle, age = now - self._last_label, now - self._started
        if rnd is None:
            return None
        complete = len(complete_keyframes(rnd, frames, record.labels(rnd.index), sets))
        collected = Collected.of(rnd, frames, complete, age, frame_grace_s)
        if not collected.ready(idle, label_timeout_s):
            return None
        return rnd, complete, collected.shortfall(idle)

    def finish(self, rnd: Round) -> None:
        """`rnd` is over (trained or failed): none is collected until the next is announced."""
        with self._lock:
            if self.round is rnd:
                self.round = None


@dataclass(frozen=True)
class Collected:
    """How far a round's collection is: keyframes complete (colour, Y* and every label set), and those expected."""

    complete: int
    expected: int
    keyframes: int

    @classmethod
    def of(cls, rnd: Round, frames: FrameStore, complete: int, age_s: float, frame_grace_s: float) -> Collected:
        # A keyframe whose colour or Y* never got here (dropped by a busy segmentation node, or sent while the
        # trainer was down) will not come any more once the round is frame_grace_s old.
        stored = set(frames.stamps("rgb", "pt"))
        expected = len(rnd.keyframes) if age_s < frame_grace_s else sum(s in stored for s in rnd.keyframes)
        return cls(complete, expected, len(rnd.keyframes))

    def ready(self, idle_s: float, label_timeout_s: float) -> bool:
        """Every keyframe expected is complete, or no label came for label_timeout_s."""
        return self.complete >= self.expected or idle_s >= label_timeout_s

    def shortfall(self, idle_s: float) -> str | None:
        """Why fewer than every keyframe is trained on (None: all are)."""
        if self.complete >= self.keyframes:
            return None
        return (f"training on {self.complete} of {self.keyframes} keyframes ({self.keyframes - self.expected} "
                f"without stored colour/Y*, {self.expected - self.complete} without labels after {idle_s:.0f} s)")


@dataclass(frozen=True)
class SourceDomain:
    """Labelled source-domain frames: those every round's models are also scored on, pooled (source_test_bags,
    for forgetting), and those every round also fine-tunes on (source_replay of source_replay_bags)."""

    scored: list[tuple[np.ndarray, np.ndarray]]
    rehearsal: list[tuple[np.ndarray, np.ndarray]]

    @classmethod
    def load(cls, test_bags: Sequence[str], replay_bags: Sequence[str], replay: int) -> SourceDomain:
        from uda_ros.train.datasets import bag_frames, labeled_arrays
        from uda_ros.train.rehearsal import rehearsal_frames

        scored = [pair for bag in test_bags
                  for pair in zip(*labeled_arrays(bag_frames(bag), source=f"source_test_bags {bag}"), strict=True)]
        return cls(scored, rehearsal_frames(list(replay_bags), replay))

    def describe(self, test_bags: int, replay_bags: int) -> list[str]:
        """Lines for the log: what every round uses besides the keyframes."""
        return [*([f"every round is also scored on {len(self.scored)} source-domain frames of {test_bags} bags "
                   "(source_test_bags)"] if self.scored else []),
                *([f"every round also fine-tunes on {len(self.rehearsal)} labelled source-domain frames of "
                   f"{replay_bags} bags (source_replay)"] if self.rehearsal else [])]
