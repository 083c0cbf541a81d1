"""Faults: bad messages are logged (naming the topic) and skipped; a node killed mid-run restarts where it was."""

from __future__ import annotations

import math
import time
import numpy as np
import pytest
import torch

from graph_helpers import Graph, private_domain
from uda_ros.constants import NYU40_PALETTE
from uda_ros.frames import CameraIntrinsics
from uda_ros.io import image_codec as codec

K = CameraIntrinsics(320, 240, 288.0, 288.0, 159.5, 119.5).scaled(160, 120)


class Probe:
    """An in-process rclpy node on the test's domain: publishes raw bytes, collects stamps it hears."""

    def __init__(self, domain: int, monkeypatch) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        from uda_ros.nodes import messages

        monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        monkeypatch.setenv("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
        self.messages = messages
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node("fault_probe", context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.pubs: dict = {}
        self.heard: dict[str, list] = {}

    def publisher(self, topic: str, msgtype: str):
        if topic not in self.pubs:
            self.pubs[topic] = self.node.create_publisher(self.messages.ros_type(msgtype), topic, self.messages.stream_qos(10))
        return self.pubs[topic]

    def listen(self, topic: str, msgtype: str) -> None:
        self.heard[topic] = []
        self.node.create_subscription(self.messages.ros_type(msgtype), topic,
                                      lambda raw: self.heard[topic].append(codec.deserialize(raw, msgtype)),
                                      self.messages.stream_qos(100), raw=True)

    def spin(self, seconds: float, until=None) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline and not (until and until()):
            self.executor.spin_once(timeout_sec=0.05)

    def wait_subscribers(self, topics: dict[str, str], timeout: float = 60.0) -> None:
        pubs = [self.publisher(t, m) for t, m in topics.items()]
        self.spin(timeout, until=lambda: all(p.get_subscription_count() > 0 for p in pubs))
        assert all(p.get_subscription_count() > 0 for p in pubs), "nodes did not subscribe in time"

    def send(self, topic: str, msgtype: str, msg) -> None:
        self.publisher(topic, msgtype).publish(msg if isinstance(msg, bytes) else self.messages.encode(msg))

    def close(self) -> None:
        self.node.destroy_node()
        self.ctx.shutdown()


def frame_messages(stamp: int, *, depth_shape=(120, 160), pose=None):
    rgb = np.full((120, 160, 3), 128, np.uint8)
    pose = np.eye(4) if pose is None else pose
    return {
        "/camera/color/camera_info": (codec.CAMERA_INFO, codec.encode_camera_info(K, stamp)),
        "/camera/depth/image_raw": (codec.IMAGE, codec.encode_depth(np.full(depth_shape, 1.5, np.float32), stamp, "32FC1")),
        "/camera/pose": (codec.POSE_STAMPED, codec.encode_pose(pose, stamp)),
        "/camera/color/image_raw": (codec.IMAGE, codec.encode_color(rgb, stamp)),
    }


def nan_pose(stamp: int):
    msg = codec.encode_pose(np.eye(4), stamp)
    msg.pose.position.x = math.nan
    return msg


@pytest.mark.ros
def test_bad_messages_are_logged_and_skipped_and_no_node_crashes(tmp_path, random_model, monkeypatch):
    domain = private_domain()
    g = Graph(tmp_path, domain)
    probe = Probe(domain, monkeypatch)
    try:
        g.start("segmentation_node", f"model:={random_model}")
        g.start("mapping_node", f"run_dir:={tmp_path / 'run'}", "mesh_period_s:=0.5")
        probe.listen("/uda/labels/prediction", codec.IMAGE)
        probe.listen("/uda/map/integrated", "std_msgs/msg/Header")
        probe.listen("/uda/map/mesh", "visualization_msgs/msg/Marker")
        topics = {t: m for t, (m, _) in frame_messages(0).items()}
        probe.wait_subscribers(topics)
        probe.spin(3.0)  # for the nodes' own publishers and subscribers to match, as the player's start delay

        def heard(topic, stamp):
            return stamp in {probe.messages.stamp_of(m) for m in probe.heard[topic]}

        def send_frame(stamp, pose=None, **kw):
            for topic, (msgtype, msg) in frame_messages(stamp, **kw).items():
                probe.send(topic, msgtype, pose if topic == "/camera/pose" and pose is not None else msg)
            # Paced like the player's flow control: the segmentation node keeps only the newest frame.
            probe.spin(30.0, until=lambda: heard("/uda/map/integrated", stamp))

        s = 1_000_000_000
        send_frame(s)  # a good frame first
        bad_color = codec.encode_color(np.zeros((120, 160, 3), np.uint8), 2 * s)
        bad_color.encoding = "yuv422"
        short = codec.encode_color(np.zeros((120, 160, 3), np.uint8), 3 * s)
        short.data = short.data[:100]
        for bad in (bad_color, short, b"\x00\x01\x00\x00not an image"):  # unknown encoding, size mismatch, garbage
            probe.send("/camera/color/image_raw", codec.IMAGE, bad)
            probe.spin(1.0)  # one at a time: the segmentation node would keep only the newest
        send_frame(4 * s, depth_shape=(60, 80))  # depth size differs from camera_info
        send_frame(5 * s, pose=nan_pose(5 * s))  # NaN pose
        probe.send("/camera/depth/image_raw", codec.IMAGE, codec.encode_depth(np.ones((120, 160), np.float32), s // 2))
        send_frame(6 * s)  # a good frame last: the graph still works

        acks = {probe.messages.stamp_of(m): m.frame_id for m in probe.heard["/uda/map/integrated"]}
        assert acks.get(s) == "integrated" and acks.get(6 * s) == "integrated", acks
        assert acks.get(4 * s) == "skipped" and acks.get(5 * s) == "skipped", acks
        assert {codec.stamp_ns(m) for m in probe.heard["/uda/labels/prediction"]} >= {s, 4 * s, 5 * s, 6 * s}
        probe.spin(10.0, until=lambda: any(m.points for m in probe.heard["/uda/map/mesh"]))
        mesh = probe.heard["/uda/map/mesh"][-1]  # the flat wall 1.5 m in front of the camera, in class colours
        assert mesh.type == mesh.TRIANGLE_LIST and mesh.header.frame_id == "map"
        assert len(mesh.points) > 0 and len(mesh.points) % 3 == 0 and len(mesh.colors) == len(mesh.points)
        assert np.allclose([p.z for p in mesh.points], 1.5, atol=0.05)
        predicted = set()  # the classes Y* gave the wall in the integrated frames
        for m in probe.heard["/uda/labels/prediction"]:
            if codec.stamp_ns(m) in (s, 6 * s):
                predicted |= set(np.unique(codec.decode_mono8(m, "prediction")).tolist())
        colour_of = {tuple(np.round(NYU40_PALETTE[c] / 255.0, 4)): c for c in range(len(NYU40_PALETTE))}
        vertex_classes = [colour_of[(round(c.r, 4), round(c.g, 4), round(c.b, 4))] for c in mesh.colors]
        assert set(vertex_classes) <= predicted | {0}
        assert np.mean(np.array(vertex_classes) == 0) < 0.5  # most vertices found their voxel's class
        assert g.alive("segmentation_node") and g.alive("mapping_node")
    finally:
        probe.close()
        codes = g.stop()
    seg, mapping = g.log("segmentation_node"), g.log("mapping_node")
    assert codes == {"segmentation_node": 0, "mapping_node": 0}, (seg[-2000:], mapping[-2000:])
    warnings = [line for line in (seg + mapping).splitlines() if line.startswith("[WARN]")]
    text = "\n".join(warnings)
    assert "/camera/color/image_raw: image encoding 'yuv422' is not supported" in text, text
    assert "/camera/color/image_raw: image of 160x120 rgb8" in text, text  # size mismatch
    assert "/camera/color/image_raw: not a valid sensor_msgs/msg/Image message" in text, text
    assert "/camera/depth/image_raw: frame at 4000000000 ns not integrated" in text, text
    assert "/camera/pose: pose at 5000000000 ns has NaN/inf values" in text, text
    assert "/camera/depth/image_raw: stamp 500000000 ns is older than the frames matched up to" in text, text
    assert "Traceback" not in seg + mapping


@pytest.mark.ros
def test_mesh_by_instance_follows_the_instance_file_and_is_by_class_without_a_good_one(tmp_path, monkeypatch):
    from uda_ros.constants import NYU40_ID, instance_colors
    from uda_ros.mapping.instance_layer import InstanceLayer, mask_image

    domain = private_domain()
    g = Graph(tmp_path, domain)
    probe = Probe(domain, monkeypatch)
    instances = tmp_path / "run" / "render" / "instances.npz"
    table = NYU40_ID["table"]
    try:
        g.start("mapping_node", f"run_dir:={tmp_path / 'run'}", "mesh_period_s:=0.3", "mesh_color:=instance")
        probe.listen("/uda/map/integrated", "std_msgs/msg/Header")
        probe.listen("/uda/map/mesh", "visualization_msgs/msg/Marker")
        depth = np.full((120, 160), 1.5, np.float32)
        parts = {"/camera/color/camera_info": (codec.CAMERA_INFO, codec.encode_camera_info(K, 1)),
                 "/camera/depth/image_raw": (codec.IMAGE, codec.encode_depth(depth, 1, "32FC1")),
                 "/camera/pose": (codec.POSE_STAMPED, codec.encode_pose(np.eye(4), 1)),
                 "/uda/labels/prediction": (codec.IMAGE, codec.encode_mono8(np.full((120, 160), table, np.uint8), 1))}
        probe.wait_subscribers({t: m for t, (m, _) in parts.items()})
        probe.spin(3.0)
        for topic, (msgtype, msg) in parts.items():
            probe.send(topic, msgtype, msg)

        def mesh_in(rgb) -> bool:  # the newest mesh: its vertices mostly in this colour
            meshes = [m for m in probe.heard["/uda/map/mesh"] if m.points]
            colours = np.array([[c.r, c.g, c.b] for c in meshes[-1].colors]) if meshes else np.zeros((0, 3))
            return len(colours) > 0 and np.mean(np.all(np.abs(colours - np.asarray(rgb) / 255.0) < 1e-3, 1)) > 0.5

        probe.spin(30.0, until=lambda: mesh_in(NYU40_PALETTE[table]))
        assert mesh_in(NYU40_PALETTE[table]), "no mesh in class colours before the first round"
        layer = InstanceLayer()  # the wall in front of the camera as one instance: id 1
        assert layer.lift(mask_image(np.ones((1, 120, 160), bool)), depth, K, np.eye(4)).tolist() == [0, 1]
        layer.save(instances)
        probe.spin(30.0, until=lambda: mesh_in(instance_colors(np.array([1]))[0]))  # the map itself is unchanged
        assert mesh_in(instance_colors(np.array([1]))[0]), "the mesh was not recoloured by instance"
        instances.write_bytes(b"not an npz")
        probe.spin(30.0, until=lambda: mesh_in(NYU40_PALETTE[table]))
        assert mesh_in(NYU40_PALETTE[table]), "a bad instance file did not bring the class colours back"
        assert g.alive("mapping_node")
    finally:
        probe.close()
        codes = g.stop()
    log = g.log("mapping_node")
    assert codes == {"mapping_node": 0}, log[-2000:]
    assert log.count(f"{instances}: no instance layer yet (no adaptation round); mesh coloured by class") == 1, log
    warned = [line for line in log.splitlines() if line.startswith("[WARN]")]
    assert any(f"{instances}: not a valid instance layer file" in line for line in warned), log
    assert "Traceback" not in log, log


def wait_for(predicate, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.5)
    raise AssertionError(f"timed out waiting for {what}")


@pytest.mark.slow
@pytest.mark.ros
def test_killed_mapper_and_trainer_restart_where_they_were(tmp_path, sim_bag, random_model):
    from uda_ros.graph.frame_store import FrameStore
    from uda_ros.mapping.semantic_tsdf import SemanticTSDF
    from uda_ros.models.checkpoint import load_checkpoint

    run = tmp_path / "run"
    g = Graph(tmp_path)
    mapper = [f"run_dir:={run}", "snapshot_every:=2", "mesh_period_s:=1.0"]
    trainer = [f"run_dir:={run}", f"model:={random_model}", "epochs:=6", "strategy:=mc", "strategies:=[pt,mc]",
               "label_timeout_s:=20.0"]
    nodes = ["segmentation_node", "mapping_node", "render_node", "refine_node", "trainer_node"]
    try:
        g.start("segmentation_node", f"model:={random_model}")
        g.start("mapping_node", *mapper)
        g.start("render_node", f"run_dir:={run}")
        g.start("refine_node", f"run_dir:={run}", "label_sets:=[ir_g]")
        g.start("trainer_node", *trainer)
        g.start("bag_player_node", f"bag:={sim_bag}", f"run_dir:={run}", "ack_timeout_s:=5.0",
                f"wait_for_nodes:=[{','.join(nodes)}]")
        snapshot = run / "mapping" / "map.npz"
        wait_for(snapshot.exists, 120, "the first map snapshot")
        g.kill("mapping_node")  # mid-run: the others go on
        time.sleep(2.0)
        assert all(g.alive(n) for n in nodes if n != "mapping_node")
        assert SemanticTSDF.load(snapshot).frames_integrated >= 2  # what was written is intact
        g.start("mapping_node", *mapper)
        g.wait_log("mapping_node", "restored", timeout=60)

        g.wait_log("trainer_node", "epoch 2/6: loss", timeout=300)  # training round 0, after its second epoch
        wait_for((run / "trainer" / "round_000" / "mc.train.pt").exists, 30, "the training checkpoint")
        g.kill("trainer_node")
        assert all(g.alive(n) for n in nodes if n != "trainer_node")
        g.start("trainer_node", *trainer)
        g.wait_log("trainer_node", "round 0 done", timeout=300)
        g.wait_log("segmentation_node", "swapped in", timeout=60)
        assert all(g.alive(n) for n in nodes)
    finally:
        codes = g.stop()
    trainer_log = g.log("trainer_node")
    assert "resuming after epoch" in trainer_log, trainer_log[-3000:]
    assert "epoch 1/6: loss" not in trainer_log.split("resuming after epoch")[1]  # it did not start over
    assert codes == {n: 0 for n in codes}, {n: g.log(n)[-1500:] for n in codes}
    assert "Traceback" not in "".join(g.log(n) for n in codes)
    assert (run / "report.json").is_file()
    # The restarted trainer's model is the one the segmentation node runs, and it was trained (not the source's).
    deployed = run / "trainer" / "round_000" / "mc.pt"
    assert f"swapped in {deployed} (" in g.log("segmentation_node")
    (model, _), (source, _) = load_checkpoint(deployed), load_checkpoint(random_model)
    trained, before = model.state_dict(), source.state_dict()
    assert trained.keys() == before.keys() and any(not torch.equal(trained[k], before[k]) for k in trained)
    frames = FrameStore(run / "trainer" / "frames")
    for stamp in frames.stamps("rgb", "pt"):  # every stored sample still reads back
        assert frames.get(stamp, "rgb").shape == (120, 160, 3) and frames.get(stamp, "pt").shape == (120, 160)
    assert SemanticTSDF.load(run / "mapping" / "map.npz").frames_integrated > 0


@pytest.mark.slow
@pytest.mark.ros
def test_killed_segmentation_render_refine_and_player_restart_and_lose_nothing_written(
        tmp_path, online_bag, random_model):
    import json

    from graph_helpers import recorded
    from uda_ros.graph.frame_store import FrameStore
    from uda_ros.graph.rounds import RoundScheduler
    from uda_ros.io.bag_reader import BagReader

    run, rec = tmp_path / "run", tmp_path / "recorded"

    def kept_keyframes() -> list[int]:  # the render node's keyframes, from its saved scheduler state
        return RoundScheduler(state=json.loads((run / "render" / "state.json").read_text())["scheduler"]).keyframes

    g = Graph(tmp_path)
    nodes = ["segmentation_node", "mapping_node", "render_node", "refine_node", "trainer_node", "bag_recorder_node"]
    params = {
        "segmentation_node": [f"model:={random_model}"],
        "mapping_node": [f"run_dir:={run}", "mesh_period_s:=0.0"],
        "render_node": [f"run_dir:={run}"],
        "refine_node": [f"run_dir:={run}", "label_sets:=[ir_g]"],
        "trainer_node": [f"run_dir:={run}", f"model:={random_model}", "epochs:=1", "strategy:=mc",
                         "strategies:=[pt,mc]", "label_timeout_s:=20.0"],
        "bag_recorder_node": [f"output:={rec}", "topics:=[/uda/labels/prediction,/uda/labels/refined/grid]"],
        "bag_player_node": [f"bag:={online_bag}", f"run_dir:={run}", "ack_timeout_s:=3.0", "resend_attempts:=10",
                            f"wait_for_nodes:=[{','.join(nodes)}]"],
    }

    def sent() -> int:
        path = run / "player" / "progress.json"
        return json.loads(path.read_text())["sent"] if path.exists() else 0

    def restart(*killed: str) -> None:
        for node in killed:
            g.kill(node)
        time.sleep(1.0)
        assert all(g.alive(n) for n in nodes + ["bag_player_node"] if n not in killed)
        for node in killed:
            g.start(node, *params[node])

    try:
        for node in nodes + ["bag_player_node"]:
            g.start(node, *params[node])
        wait_for(lambda: sent() >= 5, 180, "the player to send 5 frames")
        restart("segmentation_node")  # acknowledges frames: the player resends what it missed
        wait_for(lambda: sent() >= 20, 180, "the player to send 20 frames")
        before = kept_keyframes()
        stored = set(FrameStore(run / "refine" / "keyframes").stamps("rgb", "depth", "camera"))
        restart("render_node", "refine_node")
        g.wait_log("render_node", "resumed:", timeout=60)
        wait_for(lambda: sent() >= 35, 180, "the player to send 35 frames")
        restart("bag_player_node")
        g.wait_log("bag_player_node", "end of bag", timeout=300)
        wait_for((run / "report.json").exists, 300, "the final report")
    finally:
        codes = g.stop()
    logs = {n: g.log(n) for n in codes}
    assert codes == {n: 0 for n in codes}, {n: text[-1500:] for n, text in logs.items()}
    assert "Traceback" not in "".join(logs.values())
    assert "sending it again" in logs["bag_player_node"] and "resuming after" in logs["bag_player_node"]

    frames = list(BagReader(online_bag))
    topics = recorded(rec)
    # Every frame got a prediction although the segmentation node was down for a while.
    assert {codec.stamp_ns(m) for m in topics["/uda/labels/prediction"]} == {f.stamp_ns for f in frames}
    # Keyframes selected, and colour stored, before render and refine were killed are still in the round.
    final = kept_keyframes()
    assert len(before) >= 10 and final[:len(before)] == before
    refined = {codec.stamp_ns(m) for m in topics["/uda/labels/refined/grid"]}
    assert stored and stored <= refined
    report = json.loads((run / "report.json").read_text())
    assert report["frames"]["adapt"] >= len(stored) and set(report["adapted"]) == {"pt", "mc"}
