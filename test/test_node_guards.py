"""One message never stops a node: guarded callbacks, throttled logs, JSON state schemas, dying worker threads,
stored arrays checked before training. Fast: no node graph (test_nodes_faults.py has the DDS ones)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from uda_ros.errors import InputError
from uda_ros.graph.rounds import Round, SequenceInfo, parse_round_status
from uda_ros.graph.trainer_round import load_keyframes

ROOT = Path(__file__).resolve().parents[1]


class FakeLogger:
    def __init__(self) -> None:
        self.lines: list[tuple[str, str]] = []

    def warning(self, text: str) -> None:
        self.lines.append(("warning", text))

    def error(self, text: str) -> None:
        self.lines.append(("error", text))


class FakeNode:
    def __init__(self) -> None:
        self.logger = FakeLogger()

    def get_logger(self) -> FakeLogger:
        return self.logger

    def get_name(self) -> str:
        return "fake_node"


def test_bad_and_unexpected_messages_are_logged_throttled_with_a_count_and_one_traceback(monkeypatch):
    from uda_ros.nodes import runtime
    from uda_ros.nodes.runtime import WarnOnce, guarded, health

    node = FakeNode()
    warn = WarnOnce(node, period_s=60.0)
    calls = []

    def handler(value):
        calls.append(value)
        if value == "bad":
            raise InputError("/t: frame at 12 ns is bad")
        if value == "bug":
            raise KeyError("no such key")

    cb = guarded(node, warn, "/t", handler)
    for _ in range(100):
        cb("bad")
        cb("bug")
    cb("fine")
    assert len(calls) == 201  # every message reached the handler; none stopped it
    lines = node.logger.lines
    assert len(lines) == 2, lines  # one line per kind within the period, not 200
    (w_level, w_text), (e_level, e_text) = lines
    assert w_level == "warning" and "frame at 12 ns is bad" in w_text and "[1 skipped" in w_text
    assert e_level == "error" and "KeyError" in e_text and "Traceback" in e_text
    clock = [time.monotonic() + 120.0]
    monkeypatch.setattr(runtime.time, "monotonic", lambda: clock[0])
    cb("bug")
    assert len(lines) == 3 and "[101 times so far, 201 skipped on this topic]" in lines[-1][1] and "Traceback" not in lines[-1][1]
    assert warn.counts["/t"] == 201
    state = health(node)  # every problem counts for /diagnostics, logged or throttled
    assert (state.warnings, state.errors) == (100, 101) and "KeyError" in state.last_error


def test_json_state_topics_are_schema_checked():
    from uda_ros.io import image_codec as codec
    from uda_ros.nodes.messages import json_object, string

    for text in ("[1, 2]", '{"round": 0}', '{"round": "0", "state": "done"}', '{"round": 0, "state": "lost"}',
                 '{"round": true, "state": "done"}', "not json"):
        with pytest.raises(ValueError):
            parse_round_status(text)
    assert parse_round_status('{"round": 2, "state": "training", "keyframes": 5}')["round"] == 2
    for text in ("[1, 2]", '{"frames": "ten"}', '{"has_semantic_gt": "yes"}'):
        with pytest.raises(ValueError, match="not a sequence description"):
            SequenceInfo.from_json(text)
    for text in ("[1, 2]", '{"index": 0, "keyframes": [3, 2], "final": false}',
                 '{"index": 0, "keyframes": ["a"], "final": false}', '{"index": 0, "keyframes": [1], "final": "no"}',
                 '{"index": 0, "keyframes": [1], "final": false, "voxel_size": "5cm"}'):
        with pytest.raises(ValueError, match="not a round announcement"):
            Round.from_json(text)
    good = Round(1, (5, 7), True, "map.npz", 3, 0.05)
    assert Round.from_json(good.to_json()) == good
    raw = string("[1, 2]")
    with pytest.raises(InputError, match="/uda/x: expected a JSON object"):
        json_object(raw, "/uda/x", {"a": int})
    assert json_object(string('{"a": 1}'), "/uda/x", {"a": int}) == {"a": 1}
    assert codec.STRING


class FakeFuture:
    def __init__(self, response) -> None:
        self.response = response

    def add_done_callback(self, callback) -> None:
        if self.response is not None:  # None: the call never completes
            threading.Timer(0.05, callback, (self,)).start()

    def result(self):
        return self.response


class FakeClient:
    def __init__(self, up: bool, response) -> None:
        self.up, self.response, self.waited = up, response, []

    def wait_for_service(self, timeout_sec: float) -> bool:
        self.waited.append(timeout_sec)
        return self.up

    def call_async(self, request) -> FakeFuture:
        assert type(request).__name__ == "Trigger_Request"
        return FakeFuture(self.response)


def test_trigger_calls_answer_or_say_why_not():
    from uda_ros.nodes.messages import TRIGGER, ros_type
    from uda_ros.nodes.runtime import call_trigger

    answer = ros_type(TRIGGER).Response(success=True, message="/runs/map.npz")
    client = FakeClient(True, answer)
    assert call_trigger(client, 5.0, 1.0) is answer and client.waited == [5.0]
    with pytest.raises(TimeoutError, match="^service not available after 3 s$"):
        call_trigger(FakeClient(False, answer), 3.0, 1.0)
    t0 = time.monotonic()
    with pytest.raises(TimeoutError, match="^no answer within 0 s$"):
        call_trigger(FakeClient(True, None), 3.0, 0.2)
    assert time.monotonic() - t0 < 2.0


def test_torch_threads_parameter(monkeypatch):
    import torch

    from uda_ros.nodes.parameters import set_torch_threads

    calls = []
    monkeypatch.setattr(torch, "set_num_threads", calls.append)
    set_torch_threads(0)
    set_torch_threads(3)
    assert calls == [3]


def test_the_trainer_leaves_out_keyframes_whose_stored_arrays_do_not_fit(tmp_path):
    from uda_ros.graph.frame_store import FrameStore

    frames, labels = FrameStore(tmp_path / "frames"), FrameStore(tmp_path / "labels")
    for s in (1, 2, 3, 4):
        frames.put_many(s, {"rgb": np.zeros((12, 16, 3), np.uint8), "pt": np.ones((12, 16), np.uint8)})
        labels.put(s, "mc", np.ones((12, 16), np.uint8))
    labels.put(2, "mc", np.ones((6, 8), np.uint8))  # a wrong-size Y^MC message was stored
    frames.put(3, "pt", np.full((12, 16), 255, np.uint8))  # label id outside NYU40
    frames.put(4, "gt", np.ones((12, 17), np.uint8))
    stamps, images, sets, gts, problems = load_keyframes([1, 2, 3, 4], frames, labels, ["mc"])
    assert stamps == [1] and len(images) == 1 and len(sets["pt"]) == len(sets["mc"]) == 1 and gts == [None]
    assert len(problems) == 3
    assert "keyframe 2 ns: mc is uint8 (6, 8), its colour image (12, 16)" in problems[0]
    assert "label id 255" in problems[1] and "gt" in problems[2]


# --- the node main loop (rclpy in a subprocess: its init and signal handlers are process-wide) -----------------


NODE = textwrap.dedent('''
    import sys, threading, time
    from rclpy.node import Node
    from uda_ros.nodes.runtime import run

    class Probe(Node):
        def __init__(self):
            super().__init__("guard_probe")
            self.create_timer(0.05, self.tick)  # not guarded: raises every time
            if sys.argv[1] == "worker":
                threading.Thread(target=self.work, daemon=True, name="worker").start()
            print("up", flush=True)

        def tick(self):
            raise RuntimeError("timer bug")

        def work(self):
            time.sleep(0.5)
            raise OSError(28, "No space left on device")

    run(Probe)
''')


def _node_env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(ROOT), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
            "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp", "ROS_DOMAIN_ID": os.environ.get("ROS_DOMAIN_ID", "41")}


def _probe(tmp_path: Path, mode: str) -> subprocess.Popen:
    script = tmp_path / "probe.py"
    script.write_text(NODE)
    return subprocess.Popen([sys.executable, str(script), mode], env=_node_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


@pytest.mark.ros
def test_a_worker_thread_that_dies_takes_its_node_down_with_exit_1(tmp_path):
    proc = _probe(tmp_path, "worker")
    t0 = time.monotonic()
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 1, out
    assert time.monotonic() - t0 < 30
    assert "worker thread worker died (OSError" in out and "No space left on device" in out
    assert out.count("timer bug") >= 1 and out.count("Traceback") <= 3  # the timer's traceback once, not per tick


@pytest.mark.ros
def test_an_unguarded_timer_that_raises_does_not_stop_the_node(tmp_path):
    proc = _probe(tmp_path, "timer")
    try:
        assert proc.stdout.readline().strip() == "up"
        time.sleep(2.0)  # about 40 failing ticks
        assert proc.poll() is None
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, out
    assert "callback skipped after an unexpected error (RuntimeError: timer bug)" in out
    assert out.count("Traceback") == 1, out


@pytest.mark.ros
@pytest.mark.parametrize("value, message", [
    ("false", "error: Trying to set parameter 'deploy' to 'False' of type 'BOOL', expecting type 'STRING': deploy"),
    ("sometimes", "error: deploy must be one of every_round, final, never, got 'sometimes'")])
def test_a_bad_trainer_parameter_ends_the_node_with_one_line_and_exit_2(tmp_path, value, message):
    proc = subprocess.run([sys.executable, "-m", "uda_ros.nodes.trainer_node", "--ros-args", "-p", f"deploy:={value}",
                           "-p", f"run_dir:={tmp_path}"], env=_node_env(), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stderr.strip().splitlines() == [message], proc.stderr


@pytest.mark.ros
@pytest.mark.parametrize("param, message", [
    ("strategies:=[pt,ir_4d]", "error: strategies: unknown or empty 'ir_4d' (choose from "
                               "pt,mc,ir_g,ir_i,ir_gi,ir_3d,ir_g3d)"),
    ("pseudo_weight:=entropy", "error: pseudo weight: unknown 'entropy' (choose from none, confidence)")])
def test_a_trainer_given_what_the_graph_cannot_train_ends_with_one_line_and_exit_2(tmp_path, param, message):
    proc = subprocess.run([sys.executable, "-m", "uda_ros.nodes.trainer_node", "--ros-args", "-p", param,
                           "-p", f"run_dir:={tmp_path}"], env=_node_env(), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stderr.strip().splitlines() == [message], proc.stderr
