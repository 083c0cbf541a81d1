"""The node graph under malformed traffic, and a bag played twice through one graph (a backward time jump).

While scripts/run_graph.sh plays a 40-frame bag, a second participant on the same domain publishes malformed
messages on every topic a node subscribes to, in every QoS kind the nodes use, stamped 0, years back or years
ahead of the bag. The report must equal a clean run's, no node may log an unexpected error, and the run must
take about the clean run's time. One clean run serves both cases (module-scoped).
"""

from __future__ import annotations

import json
import math
import random
import re
import threading
import time

import numpy as np
import pytest

from graph_helpers import ROS_ENV, private_domain, run_graph_sh, small_sim_bag
from uda_ros.io import image_codec as codec

pytestmark = [pytest.mark.slow, pytest.mark.ros]

FRAMES = 40
BAG_START = 1_700_000_000 * 10**9  # SimConfig.start_stamp_ns
HEADER, CHUNK = "std_msgs/msg/Header", "std_msgs/msg/UInt8MultiArray"
LABELS = ("/uda/labels/prediction", "/camera/semantic/ground_truth", "/uda/labels/multiview",
          "/uda/labels/refined/grid", "/uda/labels/refined/informed", "/uda/labels/multiview/hit")
#: Every topic a node of the default graph subscribes to, with its type.
TOPICS = {
    "/camera/color/image_raw": codec.IMAGE, "/camera/depth/image_raw": codec.IMAGE,
    "/camera/color/camera_info": codec.CAMERA_INFO, "/camera/pose": codec.POSE_STAMPED,
    **{t: codec.IMAGE for t in LABELS},
    "/uda/keyframe": HEADER, "/uda/keyframe/drop": HEADER, "/uda/map/integrated": HEADER,
    "/uda/sequence": codec.STRING, "/uda/round": codec.STRING, "/uda/round/status": codec.STRING,
    "/uda/status": codec.STRING, "/uda/model/update": codec.STRING, "/uda/model/update/chunks": CHUNK,
}


def _params(model) -> list[str]:
    return [f"trainer_node:model:={model}", f"segmentation_node:model:={model}", "trainer_node:epochs:=1",
            "trainer_node:strategy:=mc", "trainer_node:strategies:=[pt,mc,ir_g]", "refine_node:label_sets:=[ir_g]",
            "trainer_node:label_timeout_s:=30.0", "render_node:keyframe_stride:=2"]


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    return small_sim_bag(tmp_path_factory, 102, FRAMES)


@pytest.fixture(scope="module")
def clean(tmp_path_factory, bag, briefly_trained_model):
    """(report, wall seconds, playback seconds) of the bag through the graph with nothing else on the domain."""
    t0 = time.monotonic()
    run, _, _ = run_graph_sh(tmp_path_factory.mktemp("clean"), bag, _params(briefly_trained_model), timeout=600,
                             record=False)
    return json.loads((run / "report.json").read_text()), time.monotonic() - t0, playback_s(run)


def playback_s(run) -> float:
    """Seconds from the player's start to its end of the bag, from its log's ROS time stamps."""
    stamps = {}
    for line in (run / "logs" / "bag_player_node.log").read_text().splitlines():
        if (m := re.match(r"\[\w+\] \[(\d+\.\d+)\] \[bag_player_node\]: (.*)", line)) is not None:
            what = "start" if " adapt, test from " in m[2] else "end" if m[2].startswith("end of bag") else None
            if what is not None:
                stamps.setdefault(what, float(m[1]))
    return stamps["end"] - stamps["start"]


def bad_stamp(rng: random.Random) -> int:
    """0, decades before the bag, or years after it (up to 2038: header.stamp.sec is an int32)."""
    kind = rng.randrange(3)
    if kind == 0:
        return 0
    if kind == 1:
        return rng.randrange(10**9, BAG_START - 365 * 86400 * 10**9)
    return rng.randrange(BAG_START + 5 * 365 * 86400 * 10**9, (2**31 - 1) * 10**9)


def malformed(topic: str, msgtype: str, stamp: int, rng: random.Random, messages):
    """One malformed message for `topic` (bytes, or a rosbags message to encode), stamped `stamp`."""
    garbage = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 64)))
    if rng.random() < 0.2:
        return garbage
    if msgtype == codec.IMAGE:
        kind = rng.randrange(3)
        if topic == "/camera/color/image_raw":
            msg = codec.encode_color(np.zeros((5, 7, 3), np.uint8), stamp)
        elif topic == "/camera/depth/image_raw":
            msg = codec.encode_depth(np.full((5, 7), np.nan, np.float32), stamp, "32FC1")
        else:
            msg = codec.encode_mono8(np.full((5, 7), 255, np.uint8), stamp)
        if kind == 1:
            msg.encoding = rng.choice(["rgb16", "32FC3", "mono16", "yuv422", ""])
        elif kind == 2:
            msg.data = msg.data[: len(msg.data) // 2]  # shorter than step * height
        return msg  # kind 0: the right encoding, a size no frame has
    if msgtype == codec.CAMERA_INFO:
        from uda_ros.frames import CameraIntrinsics

        msg = codec.encode_camera_info(CameraIntrinsics(160, 120, 100.0, 100.0, 79.5, 59.5), stamp)
        if rng.random() < 0.5:
            msg.k = np.full(9, math.nan)
        else:
            msg.width = msg.height = 0
        return msg
    if msgtype == codec.POSE_STAMPED:
        msg = codec.encode_pose(np.eye(4), stamp)
        msg.pose.position.x = math.nan
        return msg
    if msgtype == HEADER:
        return codec.header(stamp, rng.choice(["integrated", "adapt", "drop", "x" * 300]))
    if msgtype == codec.STRING:
        text = rng.choice(["{", "[1, 2]", '{"index": "zero"}', '{"round": -1, "state": 7}', "null", "\x00",
                           "x" * 5000, "/no/such/dir/model.pt", '{"node": 5}', '{"test_start_ns": "soon"}'])
        return codec.encode_string(text)
    # chunks: a header that is no JSON, one of the wrong types, or two layout dimensions
    t = codec.typestore().types
    label = rng.choice(["{", '{"path": 1, "size": "big", "sha256": 0, "chunk_size": -1, "index": 0}', "[]"])
    dims = [t["std_msgs/msg/MultiArrayDimension"](label=label, size=4, stride=4)] * rng.choice([1, 2])
    return t[CHUNK](layout=t["std_msgs/msg/MultiArrayLayout"](dim=dims, data_offset=0),
                    data=np.zeros(4, np.uint8))


class Fuzzer:
    """A participant that publishes malformed messages on TOPICS, round-robin over the QoS kinds, until stopped."""

    def __init__(self, domain: int, period_s: float = 0.5) -> None:
        import rclpy
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

        from uda_ros.nodes import messages

        self.messages, self.period = messages, period_s
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node("fuzzer", context=self.ctx)
        kinds = [QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=r, durability=d)
                 for r in (ReliabilityPolicy.RELIABLE, ReliabilityPolicy.BEST_EFFORT)
                 for d in (DurabilityPolicy.VOLATILE, DurabilityPolicy.TRANSIENT_LOCAL)]
        self.pubs = {topic: [self.node.create_publisher(messages.ros_type(msgtype), topic, q) for q in kinds]
                     for topic, msgtype in TOPICS.items()}
        self.sent = 0
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        rng = random.Random(29)
        k = 0
        try:
            while not self._stop.wait(self.period):
                for topic, msgtype in TOPICS.items():
                    msg = malformed(topic, msgtype, bad_stamp(rng), rng, self.messages)
                    self.pubs[topic][k % 4].publish(msg if isinstance(msg, bytes) else self.messages.encode(msg))
                    self.sent += 1
                k += 1
        except BaseException as exc:  # noqa: BLE001 - reported by the test, not lost in a daemon thread
            self.error = exc

    def __enter__(self) -> Fuzzer:
        self._thread.start()
        return self

    def __exit__(self, *_: object) -> None:
        self._stop.set()
        self._thread.join(5.0)
        self.node.destroy_node()
        self.ctx.shutdown()


def _assert_no_unexpected_error(run) -> dict[str, str]:
    logs = {p.stem: p.read_text() for p in (run / "logs").glob("*.log")}
    for name, text in logs.items():
        assert "unexpected error" not in text and "Traceback" not in text, (name, text[-3000:])
    return logs


def test_malformed_traffic_on_every_topic_changes_nothing(tmp_path, monkeypatch, bag, briefly_trained_model, clean):
    clean_report, clean_s, clean_play_s = clean
    for key, value in ROS_ENV.items():
        monkeypatch.setenv(key, value)
    domain = private_domain()
    t0 = time.monotonic()
    with Fuzzer(domain) as fuzzer:
        run, _, stdout = run_graph_sh(tmp_path, bag, _params(briefly_trained_model), timeout=600, domain=domain,
                                      record=False)
    fuzz_s = time.monotonic() - t0
    fuzz_play_s = playback_s(run)
    print(f"clean run {clean_s:.0f} s (playback {clean_play_s:.0f} s), fuzzed run {fuzz_s:.0f} s (playback "
          f"{fuzz_play_s:.0f} s), {fuzzer.sent} malformed messages")
    assert fuzzer.error is None and fuzzer.sent > 1000, (fuzzer.error, fuzzer.sent)
    report = json.loads((run / "report.json").read_text())
    assert report["frames"] == clean_report["frames"] and report["frames"]["lost"] == 0
    for section in ("pseudo_labels", "adapted"):
        assert set(report[section]) == set(clean_report[section]), section
        for strategy, value in clean_report[section].items():
            assert abs(report[section][strategy] - value) <= 0.1, (section, report[section], clean_report[section])
    # A stalled frame costs the player ack_timeout_s (30 s) per resend: the playback shows it. The whole run (mostly
    # fine-tuning) only has to stay in the same range, as other jobs on the machine slow training either way.
    assert fuzz_play_s <= 1.5 * clean_play_s + 20, (fuzz_play_s, clean_play_s)
    assert fuzz_s <= 2 * clean_s + 60, (fuzz_s, clean_s)
    logs = _assert_no_unexpected_error(run)
    # The malformed messages did arrive, and each was named where it was skipped.
    assert "/uda/model/update: 'xxxx" in logs["segmentation_node"] and "File name too long" in logs["segmentation_node"]
    assert "/camera/pose" in logs["mapping_node"] and "/camera/depth/image_raw" in logs["mapping_node"]
    assert "/uda/round: not a round announcement" in logs["trainer_node"]


def test_a_bag_played_twice_is_one_time_jump_and_keeps_the_map(tmp_path, bag, briefly_trained_model, clean):
    clean_report = clean[0]
    run, _, _ = run_graph_sh(tmp_path, bag, [*_params(briefly_trained_model), "bag_player_node:passes:=2"],
                             timeout=900, record=False)
    logs = _assert_no_unexpected_error(run)
    assert "pass 2 of 2" in logs["bag_player_node"]
    for node in ("mapping_node", "render_node", "refine_node"):
        assert logs[node].count("time jump: ") == 1, (node, logs[node][-3000:])
    # The trainer's two syncs (keyframes, test frames) each see the jump once.
    assert logs["trainer_node"].count("time jump: ") == 2, logs["trainer_node"][-3000:]
    assert "map of " in logs["mapping_node"] and "kept (on_time_jump keep_map)" in logs["mapping_node"]
    report = json.loads((run / "report.json").read_text())
    # keep_map: the second pass's frames go into the same map; the keyframes (same stamps) are the same ones.
    assert report["frames"]["integrated"] == 2 * clean_report["frames"]["integrated"]
    assert {k: v for k, v in report["frames"].items() if k != "integrated"} == {
        k: v for k, v in clean_report["frames"].items() if k != "integrated"}
