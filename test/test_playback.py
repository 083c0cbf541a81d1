"""The bag player's clock, acknowledgements, messages, round pauses and progress, without ROS (graph.playback)."""

from __future__ import annotations

import threading

import numpy as np

from uda_ros.frames import CameraIntrinsics, Frame
from uda_ros.graph.playback import (Acks, PlayerProgress, RateClock, RoundPause, frame_messages, frame_topics,
                                    pass_line, playing_line, poll)
from uda_ros.graph.rounds import SequenceInfo
from uda_ros.io import image_codec as codec
from uda_ros.io.topics import BagTopics


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_frames_are_due_at_the_rate_and_the_clock_restarts_where_the_rate_changes():
    clock = Clock()
    rates = RateClock(2.0, 0.0, clock)
    assert rates.delay(0, test=False) == 0.0  # the first frame starts the clock
    assert rates.delay(3_000_000_000, test=False) == 1.5  # 3 s of bag at 2x
    clock.now += 1.0
    assert rates.delay(4_000_000_000, test=False) == 1.0
    assert rates.delay(5_000_000_000, test=True) == 0.0 and rates.rate == 0.0  # test frames as fast as acknowledged
    assert rates.delay(6_000_000_000, test=False) == 0.0 and rates.rate == 2.0  # back at 2x from here
    assert rates.delay(8_000_000_000, test=False) == 1.0
    rates.restart()  # after a pause
    assert rates.delay(9_000_000_000, test=False) == 0.0


def test_a_negative_test_rate_plays_the_test_frames_at_the_rate():
    rates = RateClock(1.0, -1.0, Clock())
    rates.delay(0, test=False)
    assert rates.delay(2_000_000_000, test=True) == 2.0 and rates.rate == 1.0


def test_acks_wait_for_every_topic_and_forget_older_stamps():
    acks, stopping = Acks(), threading.Event()
    acks.watch("a")
    acks.watch("b")
    acks.add("a", 5)
    acks.add("b", 5)
    acks.add("a", 7)
    assert acks.wait(5, ["a", "b"], 0.01, stopping) == []
    assert acks.wait(5, ["a"], 0.01, stopping) == ["a"]  # stamps up to the one waited for are forgotten
    assert acks.wait(7, ["a", "b"], 0.01, stopping) == ["b"]
    later = threading.Timer(0.05, acks.add, ("b", 9))
    later.start()
    assert acks.wait(9, ["b"], 5.0, stopping) == []
    stopping.set()
    assert acks.wait(11, ["a"], 5.0, stopping) == []  # a closing node waits no more


def test_a_frame_is_played_as_its_parts_colour_last_and_compressed_in_jpeg_or_png():
    topics = BagTopics()
    raw, jpeg = frame_topics(topics, "rgb8"), frame_topics(topics, "jpeg")
    assert list(raw) == ["color", "depth", "info", "pose", "gt", "instance"]
    assert raw["color"] == (topics.color, codec.IMAGE) and jpeg["color"] == (topics.color_compressed,
                                                                              codec.COMPRESSED_IMAGE)
    assert raw["pose"] == (topics.pose, codec.POSE_STAMPED) and raw["info"] == (topics.camera_info, codec.CAMERA_INFO)
    frame = Frame(7, np.zeros((4, 6, 3), np.uint8), np.ones((4, 6), np.float32),
                  CameraIntrinsics(6, 4, 5.0, 5.0, 2.5, 1.5), semantic_gt=np.zeros((4, 6), np.uint8))
    messages = list(frame_messages(frame, "rgb8", "32FC1"))
    assert [name for name, _ in messages] == ["info", "depth", "gt", "color"]  # no pose, no instances
    assert {codec.stamp_ns(msg) for _, msg in messages} == {7}
    posed = Frame(8, frame.rgb, frame.depth, frame.intrinsics, pose=np.eye(4), instance_gt=np.zeros((4, 6), np.uint16))
    assert [name for name, _ in frame_messages(posed, "png", "16UC1")] == ["info", "depth", "pose", "instance", "color"]


def test_a_round_pause_waits_while_an_announced_round_is_not_over():
    pause, stopping, paused = RoundPause(), threading.Event(), []
    assert not pause.wait(stopping, paused.append)  # nothing announced
    pause.announce(1)
    pause.announce(0)  # an older announcement (latched, heard late) changes nothing
    pause.status({"round": 1, "state": "training"})
    later = threading.Timer(0.05, pause.status, ({"round": 1, "state": "failed"},))
    later.start()
    assert pause.wait(stopping, paused.append) and paused == [1] and pause.over == 1
    assert not pause.wait(stopping, paused.append)
    pause.announce(2)
    stopping.set()
    assert pause.wait(stopping, paused.append) and paused == [1, 2]  # a closing player waits no more


def test_a_restarted_player_resumes_after_the_last_frame_it_sent(tmp_path):
    progress = PlayerProgress(tmp_path)
    assert progress.resume_after() == -1
    progress.write(500, 3)
    assert PlayerProgress(tmp_path).resume_after() == 500
    assert (tmp_path / "player" / "progress.json").exists()


def test_poll_steps_until_done_the_time_is_up_or_it_stops():
    stopping = threading.Event()
    assert poll(lambda left: left[1:], lambda left: not left, ["a", "b"], 5.0, stopping, 0.0) == []
    assert poll(lambda _: None, lambda found: found is not None, None, 0.05, stopping, 0.01) is None
    stopping.set()
    assert poll(lambda left: [], lambda left: not left, ["a"], 5.0, stopping, 0.0) == ["a"]  # step never ran


def test_the_player_s_log_lines():
    sequence = SequenceInfo(source="/bags/b", frames=10, adapt_frames=8, test_start_ns=800)
    assert playing_line("b", sequence, -1) == "b: 10 frames, 8 adapt, test from 800 ns"
    assert playing_line("b", sequence, 300) == "b: 10 frames, 8 adapt, test from 800 ns; resuming after 300 ns"
    assert pass_line(1, 3, "reset_map") == ("pass 2 of 3: playing the bag again from its start, back in time; the "
                                            "nodes take it as a time jump (on_time_jump reset_map)")
