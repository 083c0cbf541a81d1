"""A malformed message of each kind to the render, refine, trainer and player nodes: logged, skipped, none stops.

(The segmentation and mapping nodes get theirs in test_nodes_faults.py; a dying worker thread and an unguarded
timer are in test_node_guards.py.)
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

from test_nodes_faults import Probe
from graph_helpers import Graph, private_domain
from uda_ros.graph import TOPIC_KEYFRAME, TOPIC_ROUND, TOPIC_ROUND_STATUS, TOPIC_SEQUENCE
from uda_ros.io import image_codec as codec

LATCHED = (TOPIC_SEQUENCE, TOPIC_ROUND, TOPIC_ROUND_STATUS)


class LatchingProbe(Probe):
    def publisher(self, topic: str, msgtype: str):
        if topic not in self.pubs and topic in LATCHED:  # transient-local subscribers hear only such publishers
            self.pubs[topic] = self.node.create_publisher(self.messages.ros_type(msgtype), topic, self.messages.latched_qos())
        return super().publisher(topic, msgtype)


def _domain() -> int:
    return int(os.environ["ROS_DOMAIN_ID"]) if os.environ.get("ROS_DOMAIN_ID") else private_domain()


@pytest.mark.slow
@pytest.mark.ros
def test_malformed_messages_to_render_refine_trainer_and_player_are_skipped(tmp_path, monkeypatch):
    from uda_ros.sim.config import SimConfig
    from uda_ros.sim.generate import write_sim_bag

    bag = tmp_path / "bag"
    write_sim_bag(SimConfig(domain="target", seed=9, frames=3, width=64, height=48), bag)
    domain = _domain()
    g = Graph(tmp_path, domain)
    probe = LatchingProbe(domain, monkeypatch)
    run = tmp_path / "run"
    string, header = codec.STRING, "std_msgs/msg/Header"
    try:
        g.start("render_node", f"run_dir:={run}", "log_period_s:=0.5")  # its timer reads the round status
        g.start("refine_node", f"run_dir:={run}", "label_sets:=[ir_g]")
        g.start("trainer_node", f"run_dir:={run}")
        g.start("bag_player_node", f"bag:={bag}", f"run_dir:={run}", "adapt_at_end:=false", "ack_timeout_s:=1.0",
                "resend_attempts:=0", "startup_timeout_s:=120.0", "start_delay_s:=0.5")
        # The player subscribes to its acknowledgement topics once someone publishes them: the probe does.
        probe.publisher("/uda/labels/prediction", codec.IMAGE)
        probe.publisher("/uda/map/integrated", header)
        wanted = {TOPIC_SEQUENCE: string, TOPIC_ROUND: string, TOPIC_ROUND_STATUS: string,
                  "/camera/color/camera_info": codec.CAMERA_INFO, "/camera/pose": codec.POSE_STAMPED,
                  TOPIC_KEYFRAME: header, "/uda/labels/multiview": codec.IMAGE, "/uda/labels/refined/grid": codec.IMAGE,
                  "/camera/color/image_raw": codec.IMAGE, "/uda/labels/prediction": codec.IMAGE,
                  "/uda/map/integrated": header}
        probe.wait_subscribers(wanted, timeout=120.0)
        probe.spin(2.0)

        def send(topic, msgtype, msg):
            probe.send(topic, msgtype, msg)
            probe.spin(0.3)

        garbage = b"\x00\x01\x00\x00 not a message"
        send(TOPIC_SEQUENCE, string, probe.messages.string("[1, 2]"))
        send(TOPIC_SEQUENCE, string, probe.messages.string('{"test_start_ns": "soon"}'))
        send(TOPIC_ROUND, string, probe.messages.string("[1, 2]"))
        send(TOPIC_ROUND, string, probe.messages.string('{"index": 0, "keyframes": [5, 1], "final": true}'))
        info = codec.encode_camera_info(_k(), 1)
        info.k = np.full(9, math.nan)  # NaN intrinsics
        send("/camera/color/camera_info", codec.CAMERA_INFO, info)
        send("/camera/color/camera_info", codec.CAMERA_INFO, garbage)
        send("/camera/pose", codec.POSE_STAMPED, garbage)
        send(TOPIC_KEYFRAME, header, garbage)
        bad = codec.encode_mono8(np.zeros((8, 8), np.uint8), 7)
        bad.encoding = "rgb16"
        for topic in ("/uda/labels/multiview", "/uda/labels/refined/grid", "/uda/labels/prediction"):
            send(topic, codec.IMAGE, garbage)
            send(topic, codec.IMAGE, bad)
        send("/camera/color/image_raw", codec.IMAGE, garbage)
        send("/uda/map/integrated", header, garbage)
        probe.spin(4.0)  # (a trainer that took a bad round would publish its own status by now)
        send(TOPIC_ROUND_STATUS, string, probe.messages.string('{"round": "zero", "state": "done"}'))
        send(TOPIC_ROUND_STATUS, string, garbage)
        send(TOPIC_ROUND_STATUS, string, probe.messages.string("[1, 2]"))  # the case: render_node exited 1
        probe.spin(3.0)  # render_node's timer runs six times over the state it kept
        assert all(g.alive(n) for n in ("render_node", "refine_node", "trainer_node")), {
            n: g.log(n)[-2000:] for n in g.procs}
        g.wait_log("bag_player_node", "end of bag", timeout=120)
    finally:
        probe.close()
        codes = g.stop()
    logs = {n: g.log(n) for n in codes}
    assert codes == {n: 0 for n in codes}, {n: text[-2000:] for n, text in logs.items()}
    assert "Traceback" not in "".join(logs.values())
    render, refine, trainer, player = (logs[n] for n in ("render_node", "refine_node", "trainer_node",
                                                         "bag_player_node"))
    assert "/uda/round/status: expected a JSON object, got '[1, 2]'" in render, render[-3000:]
    assert "/uda/round/status: round is \"zero\", expected int" in render
    assert "/uda/sequence: not a sequence description" in render + refine + trainer
    assert "/uda/round: not a round announcement" in trainer
    assert "/uda/labels/multiview: not a valid sensor_msgs/msg/Image message" in refine
    assert "/uda/labels/multiview: not a valid sensor_msgs/msg/Image message" in trainer
    assert "/camera/color/camera_info" in render + refine
    assert "/uda/labels/prediction: not a valid sensor_msgs/msg/Image message" in player + trainer
    assert "/uda/map/integrated: not a valid std_msgs/msg/Header message" in player


def _k():
    from uda_ros.frames import CameraIntrinsics

    return CameraIntrinsics(64, 48, 50.0, 50.0, 31.5, 23.5)
