"""What the trainer node collects, without ROS (uda_ros.graph.trainer_collect)."""

from __future__ import annotations

import numpy as np
import pytest

from uda_ros.errors import InputError
from uda_ros.graph import TOPIC_KEYFRAME
from uda_ros.graph.rounds import Round, SequenceInfo
from uda_ros.graph.trainer_collect import Collected, SourceDomain, TrainerFrames

RGB, PT, GT = "/rgb", "/pt", "/gt"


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
