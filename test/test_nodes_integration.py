"""The real node graph, each node its own process, on loopback DDS over a small simulated bag.

Every test runs in a private ROS_DOMAIN_ID with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST. The quick
test plays a bag through the segmentation node into the recorder; the slow one runs
scripts/run_graph.sh end to end and checks its report against `uda-ros adapt` on the same bag.
The Graph helper is in graph_helpers.py, the bag and model fixtures in conftest.py.
"""

from __future__ import annotations

import json
import re
import time
from pathlib import Path

import numpy as np
import pytest

from graph_helpers import Graph, recorded, run_graph_sh

from uda_ros.constants import colorize
from uda_ros.io import image_codec as codec

def play_through_segmentation(tmp_path: Path, bag: Path, model: Path, *, segmentation: tuple[str, ...] = (),
                              player: tuple[str, ...] = ()) -> tuple["Graph", Path]:
    """Player -> segmentation node -> recorder of /uda/labels/prediction, to the end of `bag`; (graph, recording)."""
    out = tmp_path / "recorded"
    g = Graph(tmp_path)
    try:
        g.start("segmentation_node", f"model:={model}", *segmentation)
        g.start("bag_recorder_node", f"output:={out}", "topics:=[/uda/labels/prediction]")
        g.start("bag_player_node", f"bag:={bag}", f"run_dir:={tmp_path / 'run'}", *player,
                "wait_for_nodes:=[segmentation_node,bag_recorder_node]", "wait_for_posed:=[]", "adapt_at_end:=false")
        g.wait_log("bag_player_node", "end of bag", timeout=75)
    finally:
        codes = g.stop()
    assert codes == {n: 0 for n in codes}, {n: g.log(n)[-2000:] for n in codes}
    return g, out


@pytest.mark.ros
@pytest.mark.parametrize("color_format, transport", [("rgb8", "raw"), ("png", "compressed")])
def test_player_segmentation_recorder_give_the_offline_prediction_of_every_frame(tmp_path, sim_bag, random_model,
                                                                                 color_format, transport):
    from uda_ros.io.bag_reader import BagReader
    from uda_ros.models.predictor import Predictor

    g, out = play_through_segmentation(tmp_path, sim_bag, random_model, segmentation=(f"color_transport:={transport}",),
                                       player=(f"color_format:={color_format}",))
    assert "0 acknowledgement timeouts" in g.log("bag_player_node")

    frames = list(BagReader(sim_bag))
    predictions = recorded(out)["/uda/labels/prediction"]
    assert [codec.stamp_ns(m) for m in predictions] == [f.stamp_ns for f in frames]
    predictor = Predictor.from_checkpoint(random_model)
    for frame, msg in zip(frames, predictions, strict=True):
        assert msg.encoding == "mono8" and msg.header.frame_id == "camera_color_optical_frame"
        np.testing.assert_array_equal(codec.decode_mono8(msg, "prediction"), predictor.predict(frame.rgb))
    assert not list(tmp_path.glob(".recorded.*.partial")), "the recorder left its temporary directory"


@pytest.mark.ros
def test_predictions_after_a_model_update_come_from_the_new_weights(tmp_path, sim_bag, random_model, monkeypatch):
    import rclpy
    import torch
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    from uda_ros.io.bag_reader import BagReader
    from uda_ros.models.checkpoint import save_checkpoint
    from uda_ros.models.predictor import Predictor
    from uda_ros.models.registry import DEFAULT_MODEL, build_model

    torch.manual_seed(1)
    new_model = tmp_path / "new.pt"
    save_checkpoint(build_model(DEFAULT_MODEL, pretrained_backbone=False), new_model, model_name=DEFAULT_MODEL, meta={})
    out = tmp_path / "recorded"
    g = Graph(tmp_path)
    node = g.probe_node(monkeypatch, "test_model_update")
    try:
        g.start("segmentation_node", f"model:={random_model}")
        # Model updates are latched (transient local), as the trainer publishes them.
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        publisher = node.create_publisher(String, "/uda/model/update", latched)
        deadline = time.monotonic() + 60
        # Re-sent until the node reports the swap: discovery of the subscriber takes a moment.
        while "swapped in" not in g.log("segmentation_node"):
            assert time.monotonic() < deadline, g.log("segmentation_node")[-2000:]
            publisher.publish(String(data=str(new_model)))
            time.sleep(1.0)
        g.start("bag_recorder_node", f"output:={out}", "topics:=[/uda/labels/prediction]")
        g.start("bag_player_node", f"bag:={sim_bag}", f"run_dir:={tmp_path / 'run'}",
                "wait_for_nodes:=[segmentation_node,bag_recorder_node]", "wait_for_posed:=[]", "adapt_at_end:=false")
        g.wait_log("bag_player_node", "end of bag", timeout=75)
    finally:
        node.destroy_node()
        rclpy.shutdown()
        codes = g.stop()
    assert codes == {n: 0 for n in codes}, {n: g.log(n)[-2000:] for n in codes}

    frames = list(BagReader(sim_bag))
    predictions = recorded(out)["/uda/labels/prediction"]
    assert len(predictions) == len(frames)
    old, new = Predictor.from_checkpoint(random_model), Predictor.from_checkpoint(new_model)
    differ = 0
    for frame, msg in zip(frames, predictions, strict=True):
        got = codec.decode_mono8(msg, "prediction")
        np.testing.assert_array_equal(got, new.predict(frame.rgb))
        differ += not np.array_equal(got, old.predict(frame.rgb))
    assert differ == len(frames), "the two random models should disagree on every frame"


# --- the whole graph ------------------------------------------------------------------------------


@pytest.mark.ros
def test_run_graph_prints_progress_of_every_stage_and_records_palette_labels(tmp_path, sim_bag, random_model):
    import socket

    params = [f"trainer_node:model:={random_model}", f"segmentation_node:model:={random_model}",
              "trainer_node:epochs:=1", "trainer_node:strategy:=mc", "trainer_node:strategies:=[pt,mc]",
              "trainer_node:label_timeout_s:=30.0"]
    with socket.socket() as s:  # a free port for the Foxglove bridge, which runs beside the graph (no viewer)
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    run, rec, stdout = run_graph_sh(tmp_path, sim_bag, params, timeout=600, options=("--foxglove", str(port)))
    assert f"Foxglove WebSocket server on ws://127.0.0.1:{port}" in (run / "logs" / "foxglove_bridge_node.log").read_text()
    status = [line for line in stdout.splitlines() if re.match(r"\[run_graph\] \d+ s: ", line)]
    assert status, stdout
    for stage in ("played", "segmented", "integrated", "keyframes", "rendered", "refined", "trainer:"):
        assert any(stage in line for line in status), (stage, stdout)
    assert sum(line.startswith("[run_graph] round 0 done") for line in stdout.splitlines()) == 1, stdout
    report = json.loads((run / "report.json").read_text())
    assert report["frames"]["scored"] == report["frames"]["adapt"] > 0 and 0 < report["coverage"]["mc_hit"] <= 1
    # The report names the refine node's segmenter and times every stage, as `uda-ros adapt`'s does.
    assert (report["config"]["segmenter"], report["config"]["mc_fill"]) == ("geometric", "nearest")
    assert list(report["timing_s"]) == ["segment", "integrate", "render", "refine", "train", "evaluate", "total"]
    # Refinement is not waited for here (mc trains on Y^MC alone), so its time may still be 0.
    assert all(v > 0 for k, v in report["timing_s"].items() if k != "refine"), report["timing_s"]
    assert "segmenter: geometric" in (run / "report.md").read_text()
    topics = recorded(rec)
    for topic in ("/uda/labels/prediction", "/uda/labels/multiview", "/uda/labels/refined/grid"):
        colour = topics[f"{topic}/color"]
        assert len(colour) == len(topics[topic]) and colour[0].encoding == "rgb8"
        mono = {codec.stamp_ns(m): codec.decode_mono8(m, topic) for m in topics[topic]}
        first = colour[0]
        np.testing.assert_array_equal(codec.decode_color(first, topic), colorize(mono[codec.stamp_ns(first)]))


@pytest.mark.ros
def test_with_deploy_never_the_segmentation_node_keeps_the_source_model(tmp_path, sim_bag, random_model):
    params = [f"trainer_node:model:={random_model}", f"segmentation_node:model:={random_model}",
              "trainer_node:epochs:=1", "trainer_node:strategy:=mc", "trainer_node:strategies:=[pt,mc]",
              "trainer_node:label_timeout_s:=30.0", "trainer_node:deploy:=never"]
    run, rec, stdout = run_graph_sh(tmp_path, sim_bag, params, timeout=600)
    report = json.loads((run / "report.json").read_text())
    assert report["config"]["deploy"] == "never" and "mc" in report["adapted"]
    # The graph's report carries the provenance `uda-ros adapt` writes, with the graph's own settings.
    prov = report["provenance"]
    assert prov["config"]["run"]["deploy"] == "never" and prov["config"]["run"]["command"] == "graph"
    assert prov["config"]["adapt"]["strategies"] == ["pt", "mc"] and "vote_weight" in prov["config"]["map"]
    assert prov["config"]["train"]["mc"]["epochs"] == 1 and prov["inputs"]["bag"]["sha256"]
    assert prov["inputs"]["model"]["path"] == str(random_model) and prov["code"]
    assert (run / "trainer" / "round_000" / "mc.pt").is_file()  # trained and scored, only not deployed
    assert not recorded(rec).get("/uda/model/update"), "deploy never must publish no model"
    # The run ends as soon as the round is done: the segmentation node runs the model it is to run, the source one.
    assert "no segmentation node reported the last model" not in stdout, stdout
    assert "kept here (deploy never)" in (run / "logs" / "trainer_node.log").read_text()


@pytest.mark.slow
@pytest.mark.ros
def test_run_graph_report_equals_uda_ros_adapt(tmp_path, sim_bag, briefly_trained_model):
    from uda_ros.io.bag_reader import BagReader
    from uda_ros.mapping.instance_layer import InstanceLayer
    from uda_ros.pipeline.adapt import AdaptRun, run_adapt
    from uda_ros.pipeline.config import AdaptConfig

    params = [f"trainer_node:model:={briefly_trained_model}", f"segmentation_node:model:={briefly_trained_model}",
              "trainer_node:epochs:=2", "trainer_node:label_timeout_s:=30.0"]
    strategies = ("pt", "mc", "ir_g", "ir_i", "ir_gi", "ir_3d")  # the paper's five and the 3D instance layer's
    run, rec, _ = run_graph_sh(tmp_path, sim_bag, params, timeout=900, options=("--strategies", ",".join(strategies)))
    graph = json.loads((run / "report.json").read_text())
    assert (run / "report.md").is_file() and (run / "pseudo_labels.png").is_file()

    offline = run_adapt(AdaptRun(bag=sim_bag, out=tmp_path / "adapt", model=briefly_trained_model,
                                 config=AdaptConfig(epochs=2, strategies=strategies)))
    for section in ("pseudo_labels", "adapted"):
        assert set(graph[section]) == set(offline[section]), section
        for strategy, value in offline[section].items():
            assert abs(graph[section][strategy] - value) <= 1.0, (section, strategy, graph[section], offline[section])
    assert graph["frames"] == offline["frames"]

    frames = list(BagReader(sim_bag))
    n_adapt = offline["frames"]["adapt"]
    topics = recorded(rec)
    assert [codec.stamp_ns(m) for m in topics["/uda/labels/prediction"]] == [f.stamp_ns for f in frames]
    for topic in ("/uda/labels/multiview", "/uda/labels/refined/grid", "/uda/labels/refined/informed",
                  "/uda/labels/refined/instance3d"):
        assert sorted(codec.stamp_ns(m) for m in topics[topic]) == [f.stamp_ns for f in frames[:n_adapt]], topic
    assert set(graph["instance_purity"]) == set(offline["instance_purity"])
    assert abs(graph["coverage"]["ir_3d"] - offline["coverage"]["ir_3d"]) <= 0.02
    assert graph["config"]["instance_layer"] == offline["config"]["instance_layer"]
    assert InstanceLayer.load(run / "render" / "instances.npz").num_instances > 0  # for the mesh by instance
    update = topics["/uda/model/update"][-1].data
    assert Path(update).is_file() and Path(update).name == "ir_gi.pt"
    assert "swapped in" in (run / "logs" / "segmentation_node.log").read_text()


@pytest.mark.slow
@pytest.mark.ros
def test_every_n_keyframes_swaps_the_model_while_mapping_goes_on(tmp_path, online_bag, briefly_trained_model):
    from uda_ros.io.bag_reader import BagReader
    from uda_ros.mapping.semantic_tsdf import SemanticTSDF
    from uda_ros.models.predictor import Predictor

    # Played at a quarter of real time (12 s of frames): round 0 (after 10 keyframes) ends mid-stream. The player
    # pauses while a round trains: on a loaded CPU round 0 took longer than the rest of the walk.
    params = [f"trainer_node:model:={briefly_trained_model}", f"segmentation_node:model:={briefly_trained_model}",
              "trainer_node:epochs:=1", "trainer_node:strategy:=mc", "trainer_node:strategies:=[pt,mc]",
              "refine_node:label_sets:=[ir_g]", "render_node:mode:=every_n_keyframes", "render_node:every_n:=10",
              "bag_player_node:rate:=0.25", "bag_player_node:pause_for_rounds:=true",
              "trainer_node:deploy:=every_round"]
    run, rec, _ = run_graph_sh(tmp_path, online_bag, params, timeout=600)

    frames = list(BagReader(online_bag))
    n_adapt = int(round(len(frames) * 0.8))
    report = json.loads((run / "report.json").read_text())
    assert report["config"]["final"] and report["config"]["round"] >= 1  # online round(s), then the final one
    round0 = json.loads((run / "trainer" / "round_000" / "report.json").read_text())
    assert round0["config"]["round"] == 0 and not round0["config"]["final"]
    assert 10 <= round0["frames"]["adapt"] < n_adapt  # the map and keyframes built so far, not the whole sequence
    # Mapping went on past round 0's map. At a fixed real-time rate the mapper keeps the latest frame and drops the
    # rest while it is behind, which on a loaded CPU (CI beside other jobs) was a third of them: at least half.
    assert SemanticTSDF.load(run / "mapping" / "map.npz").frames_integrated >= max(round0["frames"]["adapt"] + 1,
                                                                                   n_adapt // 2)

    topics = recorded(rec)
    updates = [m.data for m in topics["/uda/model/update"]]
    assert len(updates) >= 2 and updates[0].endswith("round_000/mc.pt"), updates
    assert f"swapped in {updates[0]}" in (run / "logs" / "segmentation_node.log").read_text()
    # Round 0's checkpoint is pruned once round 2 is done, so the evidence is against the source model: a
    # prediction it would not have made came from an adapted model.
    source = Predictor.from_checkpoint(briefly_trained_model)
    by_stamp = {f.stamp_ns: f for f in frames}
    adapted = [stamp for msg in topics["/uda/labels/prediction"] if not np.array_equal(
        codec.decode_mono8(msg, "prediction"), source.predict(by_stamp[stamp := codec.stamp_ns(msg)].rgb))]
    assert adapted, "no prediction came from an adapted model"
    assert adapted[0] < frames[n_adapt - 1].stamp_ns, "the round-0 model should label adapt frames still being mapped"


@pytest.mark.ros
def test_player_plays_the_test_bag_after_the_bag_restamped(tmp_path, sim_bag, random_model):
    from uda_ros.io.bag_reader import BagReader
    from uda_ros.models.predictor import Predictor
    from uda_ros.sim.config import SimConfig
    from uda_ros.sim.generate import write_sim_bag

    test_bag = tmp_path / "seq1"  # a second walk through the same room: its stamps overlap the first's
    write_sim_bag(SimConfig(domain="target", seed=100, frames=6, width=160, height=120, sequence=1), test_bag)
    g, out = play_through_segmentation(tmp_path, sim_bag, random_model, player=(f"test_bag:={test_bag}",))

    adapt, test = list(BagReader(sim_bag)), list(BagReader(test_bag))
    topics = recorded(out)
    n, n_adapt, test_start = map(int, re.search(r"(\d+) frames, (\d+) adapt, test from (\d+) ns",
                                                g.log("bag_player_node")).groups())
    assert n_adapt == len(adapt) and n == len(adapt) + len(test)
    stamps = [codec.stamp_ns(m) for m in topics["/uda/labels/prediction"]]
    assert stamps[:len(adapt)] == [f.stamp_ns for f in adapt] and len(stamps) == len(adapt) + len(test)
    shifted = stamps[len(adapt):]
    assert shifted[0] == test_start > adapt[-1].stamp_ns and shifted == sorted(shifted)
    assert np.diff(shifted).tolist() == np.diff([f.stamp_ns for f in test]).tolist()  # spacing kept
    predictor = Predictor.from_checkpoint(random_model)
    for frame, msg in zip(test, topics["/uda/labels/prediction"][len(adapt):], strict=True):
        np.testing.assert_array_equal(codec.decode_mono8(msg, "prediction"), predictor.predict(frame.rgb))


@pytest.mark.slow
@pytest.mark.ros
def test_render_node_publishes_the_confidence_the_trainer_weighs_by(tmp_path, sim_bag, random_model):
    params = [f"trainer_node:model:={random_model}", f"segmentation_node:model:={random_model}",
              "trainer_node:epochs:=1", "trainer_node:strategy:=mc", "trainer_node:strategies:=[pt,mc]",
              "trainer_node:label_timeout_s:=30.0", "trainer_node:pseudo_weight:=confidence"]
    run, rec, _ = run_graph_sh(tmp_path, sim_bag, params, timeout=600)
    report = json.loads((run / "report.json").read_text())
    assert report["config"]["pseudo_weight"] == "confidence" and "mc" in report["adapted"]
    topics = recorded(rec)  # recorded by default, like the other label topics
    labels = {codec.stamp_ns(m): codec.decode_mono8(m, "mc") for m in topics["/uda/labels/multiview"]}
    confidence = {codec.stamp_ns(m): codec.decode_mono8(m, "conf") for m in topics["/uda/labels/multiview/confidence"]}
    assert set(confidence) == set(labels) and len(labels) == report["frames"]["adapt"]
    values = np.concatenate([c.ravel() for c in confidence.values()])
    assert 0 < np.mean(values > 0) and values.max() > 40  # 0..255, not label ids
    for stamp, y in labels.items():
        assert confidence[stamp].shape == y.shape
        assert not confidence[stamp][y == 0].any()  # no label, no confidence
