"""A checkpoint's bytes over DDS to a segmentation node that cannot read the trainer's path (another host).

The test plays the trainer: it publishes the chunks of a new model whose path does not exist here, cut
halfway, then corrupted, then whole, and after each looks at what the node predicts for a colour frame.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from graph_helpers import Graph

from uda_ros.graph import TOPIC_MODEL_CHUNKS
from uda_ros.graph.transfer import file_sha256, split
from uda_ros.io import image_codec as codec


@pytest.mark.ros
def test_a_transfer_cut_halfway_leaves_the_robot_on_its_previous_model(tmp_path, sim_bag, random_model, monkeypatch):
    import rclpy
    import torch

    from uda_ros.constants import TOPIC_COLOR, TOPIC_PREDICTION
    from uda_ros.io.bag_reader import BagReader
    from uda_ros.models.checkpoint import save_checkpoint
    from uda_ros.models.predictor import Predictor
    from uda_ros.models.registry import DEFAULT_MODEL, build_model
    from uda_ros.nodes.messages import CHUNK, chunk_message, encode, latched_qos, ros_type, stream_qos

    torch.manual_seed(5)
    trained = tmp_path / "trainer_host" / "round_000" / "mc.pt"
    trained.parent.mkdir(parents=True)
    save_checkpoint(build_model(DEFAULT_MODEL, pretrained_backbone=False), trained, model_name=DEFAULT_MODEL, meta={})
    chunks = list(split(trained, 1024 * 1024))
    sha256 = chunks[0][0].sha256
    kept = trained.rename(tmp_path / "kept.pt")  # the trainer's path is on another host: not here
    old, new = Predictor.from_checkpoint(random_model), Predictor.from_checkpoint(kept)
    frames = list(BagReader(sim_bag))[:3]
    assert all(not np.array_equal(old.predict(f.rgb), new.predict(f.rgb)) for f in frames)

    run = tmp_path / "run"
    g = Graph(tmp_path)
    node = g.probe_node(monkeypatch, "test_model_transfer")
    predictions: dict[int, np.ndarray] = {}
    node.create_subscription(ros_type(codec.IMAGE), TOPIC_PREDICTION, lambda raw: predictions.update(
        {codec.serialized_stamp_ns(raw): codec.decode_mono8(codec.deserialize(raw, codec.IMAGE), "p")}),
        stream_qos(), raw=True)
    color = node.create_publisher(ros_type(codec.IMAGE), TOPIC_COLOR, stream_qos())

    def send(parts) -> None:
        """The chunks from a publisher that then goes away, as a trainer whose link drops (header None: raw bytes)."""
        pub = node.create_publisher(ros_type(CHUNK), TOPIC_MODEL_CHUNKS, latched_qos(len(chunks)))
        for header, data in parts:
            pub.publish(data if header is None else chunk_message(header, data))
        deadline = time.monotonic() + 10
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(2.0)  # reliable delivery of what was published, before the publisher goes
        node.destroy_publisher(pub)

    def predicted(frame) -> np.ndarray:
        color.publish(encode(codec.encode_color(frame.rgb, frame.stamp_ns)))
        deadline = time.monotonic() + 60
        while frame.stamp_ns not in predictions:
            assert time.monotonic() < deadline, g.log("segmentation_node")[-2000:]
            rclpy.spin_once(node, timeout_sec=0.1)
        return predictions[frame.stamp_ns]

    try:
        g.start("segmentation_node", f"model:={random_model}", f"run_dir:={run}", "model_transfer_timeout_s:=3.0",
                "log_period_s:=1.0")
        deadline = time.monotonic() + 60
        while color.get_subscription_count() == 0 or node.count_subscribers(TOPIC_MODEL_CHUNKS) == 0:
            assert time.monotonic() < deadline and g.alive("segmentation_node"), g.log("segmentation_node")[-2000:]
            time.sleep(0.2)

        send([(None, b"\x00\x01\x00\x00 not a message"), *chunks[:len(chunks) // 2]])
        g.wait_log("segmentation_node", "/uda/model/update/chunks: not a valid std_msgs/msg/UInt8MultiArray", timeout=30)
        g.wait_log("segmentation_node", f"incomplete: {len(chunks) // 2} of {len(chunks)} chunks", timeout=30)
        bad = bytearray(chunks[3][1])
        bad[100] ^= 0xFF
        send([*chunks[:3], (chunks[3][0], bad), *chunks[4:]])
        g.wait_log("segmentation_node", "is corrupt", timeout=30)
        np.testing.assert_array_equal(predicted(frames[0]), old.predict(frames[0].rgb))
        assert "swapped in" not in g.log("segmentation_node")
        models = run / "segmentation" / "models"
        assert not models.exists() or not any(models.iterdir()), "nothing of a bad transfer may reach the disk"

        send(chunks)
        g.wait_log("segmentation_node", "swapped in", timeout=60)
        received = models / f"{sha256[:16]}.pt"
        assert f"swapped in {received}" in g.log("segmentation_node") and file_sha256(received) == sha256
        np.testing.assert_array_equal(predicted(frames[1]), new.predict(frames[1].rgb))
    finally:
        node.destroy_node()
        rclpy.shutdown()
        codes = g.stop()
    assert codes == {"segmentation_node": 0}, g.log("segmentation_node")[-3000:]
    assert g.log("segmentation_node").count("swapped in") == 1
