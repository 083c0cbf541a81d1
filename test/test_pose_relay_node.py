"""The pose relay node on a bag whose poses are of the robot's base, not of the camera."""

from __future__ import annotations

import time

import numpy as np
import pytest

from graph_helpers import Graph, recorded
from uda_ros.constants import TOPIC_POSE
from uda_ros.graph.pose_relay import BODY_TO_OPTICAL_XYZW, extrinsic
from uda_ros.io import image_codec as codec

BODY_POSE = "/body/pose"
#: base_link -> camera optical frame of a camera 30 cm up, 10 cm ahead, 5 cm right, pitched 10 degrees down.
_PITCH = np.deg2rad(10.0)
EXTRINSIC_T = [0.1, -0.05, 0.3]
EXTRINSIC_Q = list(codec.matrix_to_quaternion(
    np.array([[np.cos(_PITCH), 0, np.sin(_PITCH)], [0, 1, 0], [-np.sin(_PITCH), 0, np.cos(_PITCH)]])
    @ extrinsic([0, 0, 0], BODY_TO_OPTICAL_XYZW)[:3, :3]))


def base_frame_bag(camera_bag, out):
    """The camera bag with every pose replaced by the base's: T_world_base = T_world_camera @ inv(T_base_camera)."""
    from dataclasses import replace

    from uda_ros.io.bag_reader import BagReader
    from uda_ros.io.bag_writer import BagWriter

    X_inv = np.linalg.inv(extrinsic(EXTRINSIC_T, EXTRINSIC_Q))
    with BagWriter(out) as writer:
        for f in BagReader(camera_bag):
            writer.write_frame(replace(f, pose=None if f.pose is None else f.pose @ X_inv))
    return out


def relay_params(input_topic: str = BODY_POSE) -> tuple[str, ...]:
    return (f"input_topic:={input_topic}", "input_type:=pose_stamped",
            f"extrinsic_translation:=[{', '.join(map(str, EXTRINSIC_T))}]",
            f"extrinsic_rotation:=[{', '.join(map(repr, map(float, EXTRINSIC_Q)))}]")


@pytest.mark.ros
def test_relay_gives_back_the_camera_poses_of_a_base_frame_bag(tmp_path, sim_bag):
    from uda_ros.io.bag_reader import BagReader

    bag = base_frame_bag(sim_bag, tmp_path / "base_bag")
    out = tmp_path / "recorded"
    g = Graph(tmp_path)
    try:
        g.start("pose_relay_node", *relay_params(), "log_period_s:=1.0")
        g.start("bag_recorder_node", f"output:={out}", f"topics:=[{TOPIC_POSE}]")
        g.wait_log("bag_recorder_node", f"recording {TOPIC_POSE}", timeout=60)
        # The player publishes the bag's (base) poses where the relay listens.
        g.start("bag_player_node", f"bag:={bag}", f"run_dir:={tmp_path / 'run'}", "flow_control:=false",
                "adapt_at_end:=false", "wait_for_nodes:=[pose_relay_node,bag_recorder_node]",
                remap=(f"{TOPIC_POSE}:={BODY_POSE}",))
        g.wait_log("bag_player_node", "end of bag", timeout=60)
        g.wait_log("pose_relay_node", "camera poses: exact 15,", timeout=30)
        time.sleep(1.0)  # the recorder's last messages
    finally:
        codes = g.stop()
    assert codes == {n: 0 for n in codes}, {n: g.log(n)[-2000:] for n in codes}

    truth = {f.stamp_ns: f.pose for f in BagReader(sim_bag) if f.pose is not None}
    base = {f.stamp_ns: f.pose for f in BagReader(bag) if f.pose is not None}
    assert all(not np.allclose(base[s], truth[s], atol=1e-3) for s in truth)  # the bag really holds other poses
    poses = {codec.stamp_ns(m): (m, codec.decode_pose(m)) for m in recorded(out)[TOPIC_POSE]}
    assert sorted(poses) == sorted(truth)
    for stamp, T in truth.items():
        msg, got = poses[stamp]
        assert msg.header.frame_id == "map"
        np.testing.assert_allclose(got, T, atol=1e-6)
    assert "camera poses: exact 15, interpolated 0, nearest 0, skipped 0" in g.log("pose_relay_node")


@pytest.mark.slow
@pytest.mark.ros
def test_a_base_frame_bag_adapts_through_the_relay_like_the_camera_bag(tmp_path, sim_bag, briefly_trained_model):
    import json

    from graph_helpers import run_graph_sh

    params = [f"trainer_node:model:={briefly_trained_model}", f"segmentation_node:model:={briefly_trained_model}",
              "trainer_node:epochs:=1", "trainer_node:strategies:=[pt,mc,ir_g]", "trainer_node:strategy:=ir_g",
              "refine_node:label_sets:=[ir_g]", "trainer_node:label_timeout_s:=30.0"]
    camera_run, _, _ = run_graph_sh(tmp_path / "camera", sim_bag, params, timeout=900)
    relay = [f"pose_relay_node:{p}" for p in relay_params("/body/pose")[2:]]
    base_run, rec, _ = run_graph_sh(tmp_path / "base", base_frame_bag(sim_bag, tmp_path / "base_bag"), params + relay,
                                    timeout=900, options=("--pose-relay",))
    camera, base = (json.loads((r / "report.json").read_text()) for r in (camera_run, base_run))
    assert base["frames"] == camera["frames"]
    for section in ("pseudo_labels", "adapted"):
        assert set(base[section]) == set(camera[section])
        for strategy, value in camera[section].items():
            assert abs(base[section][strategy] - value) <= 0.1, (section, strategy, base[section], camera[section])
