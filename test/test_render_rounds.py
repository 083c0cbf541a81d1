"""The render node's keyframes and rounds without ROS (uda_ros.graph.render_rounds)."""

from __future__ import annotations

import numpy as np
import pytest

from uda_ros.errors import InputError
from uda_ros.frames import CameraIntrinsics
from uda_ros.graph.render_rounds import FrameInput, KeyframeBook, RoundGate, collecting, finished, releases
from uda_ros.graph.rounds import KeyframeConfig, Round, RoundConfig

K = CameraIntrinsics(64, 48, 50.0, 50.0, 31.5, 23.5)


def book(tmp_path, **rounds) -> KeyframeBook:
    return KeyframeBook(tmp_path / "render", RoundConfig(**rounds), KeyframeConfig())


def test_keyframes_are_stored_saved_and_resumed(tmp_path):
    b = book(tmp_path)
    assert not b.resumed
    assert b.offer(10, np.eye(4), K, None).keyframe == 10
    assert b.offer(20, None, K, None).keyframe == 20  # never posed: a keyframe rendered all unlabeled
    with pytest.raises(InputError, match="not newer than the last keyframe"):
        b.offer(20, np.eye(4), K, None)
    rnd = b.start_round(final=True)
    assert rnd.keyframes == (10, 20) and rnd.unposed == (20,)
    camera, pose = b.view(10)
    assert camera == K and np.array_equal(pose, np.eye(4))
    again = book(tmp_path)
    assert again.resumed and again.scheduler.keyframes == [10, 20] and again.scheduler.rounds_started == 1


def test_the_cap_drops_the_oldest_keyframes_and_says_so_once(tmp_path):
    b = book(tmp_path, mode="every_n_keyframes", every_n=1, replay=0, keyframe_cap=2)
    taken = [b.offer(s, np.eye(4), K, None) for s in (1, 2, 3, 4)]
    assert [t.dropped for t in taken] == [(), (), (1,), (2,)]
    assert [t.cap_reached for t in taken] == [False, False, True, False]
    assert not b.store.has(1, "camera") and b.store.has(3, "camera")


def test_a_time_jump_drops_the_keyframes_only_with_reset_map(tmp_path):
    b = book(tmp_path)
    b.offer(10, np.eye(4), K, None)
    assert b.time_jump(reset_map=False) == []
    assert b.offer(5, np.eye(4), K, None).keyframe == 5  # older stamps are taken again
    assert sorted(b.time_jump(reset_map=True)) == [5, 10]
    assert b.scheduler.keyframes == [] and not b.store.has(10, "camera")


def test_frame_input_pairs_camera_info_and_pose_and_restarts_after_a_time_jump():
    frames = FrameInput("info", "pose")
    for stamp in (100, 200):
        assert frames.camera_info(stamp, K, test=False)[0] is None
        jump, offers = frames.pose(stamp, np.eye(4), test=False)
        assert jump is None and [s for s, _ in offers] == [stamp]
    frames.camera_info(50, K, test=False)
    jump, offers = frames.pose(50, np.eye(4), test=False)
    # The matching starts again at the jump: the frame that showed it is not paired, the next one is.
    assert jump is not None and list(offers) == []
    frames.camera_info(60, K, test=False)
    assert [s for s, _ in frames.pose(60, np.eye(4), test=False)[1]] == [60]
    assert frames.frames_in == 4 and frames.camera == K
    assert list(frames.pose(300, np.eye(4), test=True)[1]) == [] and frames.frames_in == 4


def test_what_the_trainers_status_tells_the_render_node():
    rnd = Round(1, (10,), final=False)
    assert finished({}, 0) and not finished({}, 2)
    assert finished({"round": 1, "state": "failed"}, 2) and not finished({"round": 1, "state": "training"}, 2)
    assert releases({"round": 1, "state": "training"}, 2) and not releases({"round": 1, "state": "collecting"}, 2)
    assert collecting({"round": 1, "state": "collecting"}, rnd) and not collecting({"round": 1, "state": "idle"}, rnd)


def test_round_gate_waits_for_the_trainer_unless_it_gave_no_news_and_books_the_final_round():
    gate = RoundGate(wait_s=60.0)
    assert gate.wanted(due=False) is None and gate.wanted(due=True) is False
    assert gate.trainer_idle({}, rounds_started=0, now=0.0) == (True, None)  # no round yet
    gate.started(Round(0, (1, 2), False, coalesced=2), now=100.0)
    assert gate.coalesced == 2 and gate.final_round is None
    training = {"round": 0, "state": "training"}
    assert gate.trainer_idle(training, 1, now=130.0) == (False, None)
    assert gate.trainer_idle({"round": 0, "state": "done"}, 1, now=130.0) == (True, None)
    idle, late = gate.trainer_idle(training, 1, now=161.0)
    assert idle and late == "trainer has not finished round 0 in 60 s; starting the next"
    gate.final_requested = True
    assert gate.wanted(due=False) is True
    assert gate.started(Round(1, (3,), True), now=200.0) == "" and not gate.final_requested and gate.final_round == 1
