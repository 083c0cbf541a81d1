"""The bag recorder node: Jazzy metadata (version 9), the publishers' offered QoS, latched topics, zstd chunks."""

from __future__ import annotations

import json
import time

import pytest
import yaml

from test_io_bag import read_mcap
from graph_helpers import Graph
from uda_ros.constants import TOPIC_POSE
from uda_ros.graph import TOPIC_SEQUENCE
from uda_ros.io import image_codec as codec


@pytest.mark.ros
def test_recorder_joining_late_records_the_latched_topic_with_its_offered_qos(tmp_path, sim_bag):
    from rosbags.rosbag2 import Reader

    rec = tmp_path / "recorded"
    g = Graph(tmp_path)
    try:
        g.start("bag_player_node", f"bag:={sim_bag}", f"run_dir:={tmp_path / 'run'}", "flow_control:=false",
                "adapt_at_end:=false")
        g.wait_log("bag_player_node", "end of bag", timeout=60)
        # /uda/sequence was published (once, latched) before the recorder existed.
        g.start("bag_recorder_node", f"output:={rec}", f"topics:=[{TOPIC_SEQUENCE},{TOPIC_POSE}]", "compression:=zstd")
        g.wait_log("bag_recorder_node", f"recording {TOPIC_SEQUENCE} (std_msgs/msg/String, reliable, transient_local)", 30)
        g.wait_log("bag_recorder_node", f"recording {TOPIC_POSE} (geometry_msgs/msg/PoseStamped, reliable, volatile)", 30)
        time.sleep(2.0)
    finally:
        codes = g.stop()
    assert codes == {n: 0 for n in codes}, {n: g.log(n)[-2000:] for n in codes}

    info = yaml.safe_load((rec / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert (info["version"], info["ros_distro"]) == (9, "jazzy")
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    sequence, pose = topics[TOPIC_SEQUENCE], topics[TOPIC_POSE]
    assert sequence["message_count"] == 1
    # DDS discovery does not carry history and depth (they read "unknown", 0), as in bags Jazzy records.
    (offered,) = sequence["topic_metadata"]["offered_qos_profiles"]
    assert (offered["reliability"], offered["durability"]) == ("reliable", "transient_local")
    (offered,) = pose["topic_metadata"]["offered_qos_profiles"]
    assert (offered["reliability"], offered["durability"]) == ("reliable", "volatile")

    with Reader(rec) as reader:
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
        assert qos[TOPIC_SEQUENCE][0].durability.name == "TRANSIENT_LOCAL" and qos[TOPIC_POSE]
        ((conn, _, raw),) = [m for m in reader.messages() if m[0].topic == TOPIC_SEQUENCE]
        assert json.loads(codec.deserialize(raw, conn.msgtype).data)["frames"] == 15
    messages, _, chunks = read_mcap(rec / "recorded.mcap")
    assert set(chunks) == {"zstd"} and json.loads(messages[0][3].data)["frames"] == 15
