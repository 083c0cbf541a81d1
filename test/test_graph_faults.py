"""Faults of the graph's input without ROS: the stall rule, the time-jump setting and its one home, the status line."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from uda_ros.graph.faults import FaultConfig, StallWatch
from uda_ros.graph.progress import read_progress, status_line, write_progress
from uda_ros.graph.rounds import RoundConfig, RoundScheduler
from uda_ros.graph.sync import ExactStampSync, StampRejected

ROOT = Path(__file__).resolve().parents[1]
#: The nodes that act on a time jump; they must agree on on_time_jump.
TIME_JUMP_NODES = ("bag_player_node", "mapping_node", "render_node", "refine_node", "trainer_node")


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_a_stage_with_input_and_no_output_for_stall_s_is_stalled_and_says_why():
    clock = Clock()
    watch = StallWatch("mapping", 30.0, clock)
    assert watch.check(10, 5, "-") is None  # first look: the counts so far
    clock.t = 29.0
    assert watch.check(50, 5, "40 late") is None and watch.stalled is None  # not yet 30 s
    clock.t = 31.0
    line = watch.check(60, 5, "40 late")
    assert line == "stalled: mapping: 0 frames in 31 s while 50 messages arrived (40 late)"
    assert watch.stalled.startswith("mapping: 0 frames in 31 s")
    clock.t = 40.0
    assert watch.check(70, 5, "40 late") is None and "in 40 s" in watch.stalled  # logged once, kept current
    assert watch.check(71, 6, "") == "mapping: frames come out again (6 so far)" and watch.stalled is None


def test_no_input_is_no_stall():
    clock = Clock()
    watch = StallWatch("refine keyframes", 30.0, clock)
    watch.check(3, 3, "")
    clock.t = 100.0
    assert watch.check(3, 3, "") is None and watch.stalled is None  # the bag is over: nothing arrives


def test_the_status_line_names_a_stalled_stage_and_lost_frames(tmp_path):
    write_progress(tmp_path, "bag_player_node", {"played": 3, "frames": 40, "lost": 1})
    write_progress(tmp_path, "mapping_node", {"integrated": 2, "stall": "mapping: 0 frames in 31 s while 50 messages "
                                                                         "arrived (40 late)"})
    line = status_line(read_progress(tmp_path))
    assert line.startswith("played 3/40 (1 lost: not acknowledged after every resend); integrated 2")
    assert line.endswith("STALLED mapping: 0 frames in 31 s while 50 messages arrived (40 late)")


def test_on_time_jump_is_checked_and_agreed_on_in_the_yaml():
    assert FaultConfig().on_time_jump == "keep_map" and not FaultConfig().reset_map
    assert FaultConfig("reset_map").reset_map
    with pytest.raises(ValueError, match="on_time_jump must be one of keep_map, reset_map"):
        FaultConfig("forget")
    params = yaml.safe_load((ROOT / "config" / "uda_ros.yaml").read_text())
    assert {n: params[n]["ros__parameters"]["on_time_jump"] for n in TIME_JUMP_NODES} == {
        n: FaultConfig().on_time_jump for n in TIME_JUMP_NODES}


def test_the_sync_stats_say_why_no_frame_came_out():
    sync = ExactStampSync(["/a", "/b"])
    sync.add("/a", 10, 1)
    sync.add("/b", 10, 1)
    with pytest.raises(StampRejected):
        sync.add("/a", 5, 1)
    assert sync.stats.describe() == "1 late"


def test_a_json_object_without_the_fields_of_a_sequence_is_no_sequence_description():
    from uda_ros.graph.rounds import SequenceInfo

    for text in ('{"round": -1, "state": 7}', '{"node": 5}', "{}"):
        with pytest.raises(ValueError, match="not a sequence description: no 'source'"):
            SequenceInfo.from_json(text)


def test_after_a_time_jump_the_scheduler_takes_older_keyframes_and_reset_map_drops_the_kept_ones():
    sched = RoundScheduler(RoundConfig())
    for s in (10, 20, 30):
        sched.add_keyframe(s)
    assert sched.time_jump(drop=False) == [] and sched.keyframes == [10, 20, 30]
    sched.add_keyframe(5)  # older than the last one: taken after the jump
    assert sched.time_jump(drop=True) == [10, 20, 30, 5] and sched.keyframes == []
    assert sched.dropped == 4
