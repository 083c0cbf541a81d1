"""What the trainer node collects, without ROS (uda_ros.graph.trainer_collect)."""

from __future__ import annotations

import numpy as np
import pytest

from uda_ros.errors import InputError
from uda_ros.graph import TOPIC_KEYFRAME
from uda_ros.graph.rounds import Round, SequenceInfo
from uda_ros.graph.sync import TimeJump
from uda_ros.graph.trainer_collect import (Collected, Collecting, SourceDomain, TrainerFrames, jump_line,
                                           sequence_line)
from uda_ros.graph.trainer_round import RoundRecord

RGB, PT, GT = "/rgb", "/pt", "/gt"


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def frames(tmp_path) -> TrainerFrames:
    inputs = TrainerFrames(tmp_path, RGB, PT, GT, capacity=30)
    assert inputs.set_sequence(SequenceInfo(source="bag", frames=4, adapt_frames=2, test_start_ns=300,
                                            has_semantic_gt=True))
    assert not inputs.set_sequence(inputs.sequence)
    return inputs


def test_keyframes_and_test_frames_are_synced_into_their_stores(tmp_path):
    inputs = frames(tmp_path)
    image = np.zeros((2, 2), np.uint8)
    for topic, value in ((RGB, image), (PT, image), (GT, image)):
        assert inputs.add(topic, 100, value) == (False, None)
    test, match = inputs.add(TOPIC_KEYFRAME, 100, None)
    assert not test and match.stamp_ns == 100
    assert inputs.frames.stamps("rgb", "pt", "gt") == [100]
    inputs.add(RGB, 300, image)
    assert inputs.add(PT, 300, image) == (True, None)  # Y* of a test frame is not stored
    test, match = inputs.add(GT, 300, image)
    assert test and inputs.test.stamps("rgb", "gt") == [300]
    assert inputs.stall_counts()[:2] == (2, 2)  # the announcement and the test colour; one frame each


def test_instance_ids_are_kept_with_a_keyframe_only_when_the_sequence_has_both_ground_truths(tmp_path):
    inputs = TrainerFrames(tmp_path / "a", RGB, PT, GT, capacity=30, instance_topic="/inst")
    inputs.set_sequence(SequenceInfo(source="bag", frames=4, adapt_frames=2, test_start_ns=300, has_semantic_gt=True,
                                     has_instance_gt=True))
    image, ids = np.zeros((2, 2), np.uint8), np.ones((2, 2), np.uint16)
    for topic, value in ((RGB, image), (PT, image), (GT, image), (TOPIC_KEYFRAME, None)):
        assert inputs.add(topic, 100, value)[1] is None  # the instance ids still missing
    assert inputs.add("/inst", 100, ids)[1].stamp_ns == 100
    assert inputs.frames.get(100, "instance").tolist() == ids.tolist()
    assert inputs.add("/inst", 300, ids) == (True, None)  # a test frame's: not needed
    alone = TrainerFrames(tmp_path / "b", RGB, PT, GT, capacity=30, instance_topic="/inst")
    alone.set_sequence(SequenceInfo(source="bag", frames=4, adapt_frames=2, test_start_ns=300, has_instance_gt=True))
    assert alone.add("/inst", 100, ids) == (False, None)  # no semantic ground truth: no purity, ids ignored
    for topic, value in ((RGB, image), (PT, image)):
        alone.add(topic, 100, value)
    assert alone.add(TOPIC_KEYFRAME, 100, None)[1].stamp_ns == 100


def test_ground_truth_of_an_adapt_frame_is_refused_when_the_sequence_has_none(tmp_path):
    inputs = TrainerFrames(tmp_path, RGB, PT, GT, capacity=30)
    with pytest.raises(InputError, match="has no ground truth"):
        inputs.add(GT, 100, np.zeros((2, 2), np.uint8))


def test_a_round_trains_once_complete_or_after_the_label_timeout(tmp_path):
    inputs = frames(tmp_path)
    inputs.frames.put_many(10, {"rgb": np.zeros((2, 2, 3), np.uint8), "pt": np.zeros((2, 2), np.uint8)})
    rnd = Round(0, (10, 20), final=True)
    young = Collected.of(rnd, inputs.frames, complete=1, age_s=1.0, frame_grace_s=5.0)
    assert young.expected == 2 and not young.ready(idle_s=1.0, label_timeout_s=60.0)
    assert young.ready(idle_s=60.0, label_timeout_s=60.0)
    old = Collected.of(rnd, inputs.frames, complete=1, age_s=10.0, frame_grace_s=5.0)
    assert old.expected == 1 and old.ready(idle_s=1.0, label_timeout_s=60.0)  # 20's colour never came
    assert old.shortfall(1.0) == "training on 1 of 2 keyframes (1 without stored colour/Y*, 0 without labels after 1 s)"
    assert Collected(2, 2, 2).shortfall(0.0) is None


def test_no_source_domain_bags_no_source_domain_frames():
    none = SourceDomain.load((), (), 0)
    assert none == SourceDomain([], []) and none.describe(0, 0) == []
    with pytest.raises(InputError, match="needs labelled source-domain bags"):
        SourceDomain.load((), (), 3)
    pair = (np.zeros((2, 2, 3), np.uint8), np.zeros((2, 2), np.uint8))
    assert SourceDomain([pair], []).describe(1, 0) == [
        "every round is also scored on 1 source-domain frames of 1 bags (source_test_bags)"]


def test_labels_are_taken_for_the_round_being_collected_only():
    clock, stored = Clock(), []
    collecting = Collecting(clock)
    collecting.add_label(10, stored.append)  # no round yet
    rnd, announced = Round(0, (10, 20), final=False), []
    assert collecting.start(rnd, announced.append) and announced == [rnd] and collecting.current() is rnd
    assert not collecting.start(Round(0, (10, 20, 30), final=False), announced.append) and announced == [rnd]  # heard again
    collecting.add_label(30, stored.append)  # not a keyframe of the round
    collecting.add_label(20, stored.append)
    assert stored == [rnd]
    collecting.finish(Round(0, (10, 20), final=False))  # another round object: not the one being collected
    assert collecting.current() is rnd
    collecting.finish(rnd)
    assert collecting.current() is None


def test_a_round_is_due_once_its_keyframes_are_complete_or_its_labels_stop(tmp_path):
    clock, inputs = Clock(), frames(tmp_path)
    record, collecting = RoundRecord(tmp_path), Collecting(clock)
    assert collecting.due(inputs.frames, record, ["mc"], 5.0, 60.0) is None  # no round
    rnd = Round(0, (10, 20), final=False)
    collecting.start(rnd)
    inputs.frames.put_many(10, {"rgb": np.zeros((2, 2, 3), np.uint8), "pt": np.zeros((2, 2), np.uint8)})
    record.labels(0).put(10, "mc", np.zeros((2, 2), np.uint8))
    assert collecting.due(inputs.frames, record, ["mc"], 5.0, 60.0) is None  # 20 may still come
    clock.now += 10.0  # 20's colour never came within frame_grace_s
    assert collecting.due(inputs.frames, record, ["mc"], 5.0, 60.0) == (
        rnd, 1, "training on 1 of 2 keyframes (1 without stored colour/Y*, 0 without labels after 10 s)")
    assert collecting.due(inputs.frames, record, ["mc", "ir_g"], 5.0, 60.0) is None  # no ir_g label yet
    clock.now += 60.0
    assert collecting.due(inputs.frames, record, ["mc", "ir_g"], 5.0, 60.0)[:2] == (rnd, 0)  # labels stopped


def test_the_log_line_says_what_is_stored_and_which_round_is_in_progress(tmp_path):
    inputs = frames(tmp_path)
    assert inputs.describe(None) == "keyframes stored 0, test frames stored 0; no round"
    assert inputs.describe(Round(3, (10, 20), final=False)) == ("keyframes stored 0, test frames stored 0; round 3 of 2 keyframes "
                                                   "in progress")


def test_the_log_lines_of_a_sequence_and_a_time_jump():
    sequence = SequenceInfo(source="/bags/b", frames=4, adapt_frames=2, test_start_ns=300, has_semantic_gt=True)
    assert sequence_line(sequence) == "sequence /bags/b: test frames from 300 ns, ground truth yes"
    assert jump_line(TimeJump(previous_ns=3_000_000_000, stamp_ns=1_000_000_000), False, "reset_map") == (
        "time jump: a frame at 1000000000 ns after frames up to 3000000000 ns (2.0 s back): keyframe sync restarted "
        "(on_time_jump reset_map)")
