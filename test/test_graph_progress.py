"""The console status line of `uda-ros graph`, from the nodes' own counters (uda_ros.graph.progress)."""

from uda_ros.graph.progress import TrainingProgress, read_progress, round_line, status_line, write_progress
from uda_ros.pipeline.config import AdaptConfig


def test_status_line_names_every_stage_from_the_nodes_counters(tmp_path):
    assert status_line(read_progress(tmp_path)) == "no node has reported yet"
    write_progress(tmp_path, "bag_player_node", {"played": 40, "frames": 150})
    write_progress(tmp_path, "segmentation_node", {"segmented": 39})
    write_progress(tmp_path, "mapping_node", {"integrated": 38})
    write_progress(tmp_path, "render_node", {"keyframes": 30, "rendered": 0})
    write_progress(tmp_path, "refine_node", {"refined": 0})
    (tmp_path / "status" / "trainer_node.json").write_text("{trunc")  # mid-write: left out, not an error
    line = status_line(read_progress(tmp_path))
    assert line == "played 40/150; segmented 39; integrated 38; keyframes 30, rendered 0; refined 0"
    now = [1000.0]
    progress = TrainingProgress.for_round(["mc", "ir_gi"], 8, AdaptConfig(), clock=lambda: now[0])
    assert progress.fields()["eta_s"] is None  # nothing trained yet: no rate to go by
    progress.add("mc", 8 * 10)  # 10 and 5 epochs of 8 and 16 images: 160 in all
    progress.add("ir_gi", 16 * 2 + 4)  # third epoch of ir_gi under way
    now[0] += 100.0
    fields = progress.fields()
    assert (fields["strategy"], fields["strategy_index"], fields["strategies"], fields["epoch"], fields["epochs"]) == (
        "ir_gi", 2, 2, 3, 5)
    assert fields["eta_s"] == 37.9  # 116 images in 100 s, 44 to go
    write_progress(tmp_path, "trainer_node", {"state": "training", "round": 0, **fields})
    assert "trainer: training round 0, ir_gi (2/2) epoch 3/5, ETA 38s" in status_line(read_progress(tmp_path))
    assert round_line(read_progress(tmp_path)) is None
    write_progress(tmp_path, "trainer_node", {"state": "done", "round": 0, "train_s": 75.0,
                                              "summary": {"adapted": {"pt": 30.0, "ir_gi": 31.25}}})
    assert round_line(read_progress(tmp_path)) == "round 0 done in 1m15s: adapted mIoU PT 30.0, IR_GI 31.2"


def test_graph_report_names_the_nodes_settings_and_carries_adapts_timing_table(tmp_path):
    from uda_ros.eval.report import render_markdown
    from uda_ros.graph.progress import node_settings, stage_seconds

    assert node_settings({}) == dict.fromkeys(["segmenter", "grid_spacing", "min_area_frac", "mc_fill"], "unknown")
    write_progress(tmp_path, "segmentation_node", {"segmented": 9, "segment_s": 12.5})
    write_progress(tmp_path, "mapping_node", {"integrated": 9, "integrate_s": 3.25})
    write_progress(tmp_path, "render_node", {"rendered": 9, "render_s": 1.0, "mc_fill": "nearest"})
    write_progress(tmp_path, "refine_node", {"refined": 9, "refine_s": 4.0, "segmenter": "sam", "grid_spacing": 16,
                                             "min_area_frac": 0.001})
    progress = read_progress(tmp_path)
    assert node_settings(progress) == {"segmenter": "sam", "grid_spacing": 16, "min_area_frac": 0.001,
                                       "mc_fill": "nearest"}
    assert stage_seconds(progress) == {"segment": 12.5, "integrate": 3.25, "render": 1.0, "refine": 4.0}

    # what pipeline.round.run_round writes with stage_timing: the nodes' stages first, then its own
    timing = {**stage_seconds(progress), "train": 20.0, "evaluate": 2.0, "total": 22.5}
    report = {"config": {"bag": "b", "voxel_size": 0.05, **node_settings(progress)}, "frames": {"adapt": 9},
              "adapted": {"pt": 30.0}, "timing_s": timing}
    assert list(timing) == ["segment", "integrate", "render", "refine", "train", "evaluate", "total"]
    md = render_markdown(report, ["pseudo_labels.png", "miou.png"])
    assert "segmenter: sam" in md and "Y^MC fill: nearest" in md
    assert "| segment | integrate | render | refine | train | evaluate | total |" in md
    assert "| 12.5 | 3.2 | 1.0 | 4.0 | 20.0 | 2.0 | 22.5 |" in md  # 3.25 -> 3.2: Python rounds half to even
    assert "![pseudo_labels](pseudo_labels.png)" in md and "![miou](miou.png)" in md


def test_a_host_without_the_trainer_sees_the_final_round_through_the_render_node(tmp_path):
    from uda_ros.graph.progress import final_state

    sha = "ab" * 32
    write_progress(tmp_path, "render_node", {"keyframes": 9, "final_round": None,
                                             "trainer": {"round": 0, "state": "collecting"}})
    write_progress(tmp_path, "segmentation_node", {"segmented": 9, "model_sha256": "cd" * 32})
    assert final_state(read_progress(tmp_path)) is None and round_line(read_progress(tmp_path)) is None
    write_progress(tmp_path, "render_node", {"final_round": 0, "trainer": {"round": 0, "state": "done", "sha256": sha}})
    # Over once the segmentation node here runs the model the trainer deployed, not before.
    assert final_state(read_progress(tmp_path)) is None
    assert round_line(read_progress(tmp_path)) == "round 0 done"
    write_progress(tmp_path, "segmentation_node", {"segmented": 9, "model_sha256": sha})
    assert final_state(read_progress(tmp_path)) == "done"
    write_progress(tmp_path, "render_node", {"final_round": 1, "trainer": {"round": 1, "state": "failed"}})
    assert final_state(read_progress(tmp_path)) == "failed"


def test_the_trainer_knows_when_the_segmentation_node_runs_its_model(tmp_path):
    from uda_ros.graph.progress import deployed

    def trainer(**fields):
        write_progress(tmp_path, "trainer_node", {"state": "done", "round": 0, "final": True, "sha256": "ab" * 32,
                                                  "segmentation_sha256": "ab" * 32, **fields})
        return deployed(read_progress(tmp_path))

    assert trainer()
    assert not trainer(sha256=None, segmentation_sha256=None)
    assert not trainer(segmentation_sha256="cd" * 32)
    # The report is written before the final model goes out: until then the trainer is still "training" the final
    # round, or "done" with a round before it, and the segmentation node runs the source model the trainer names.
    assert not trainer(state="training")
    assert not trainer(final=False)
