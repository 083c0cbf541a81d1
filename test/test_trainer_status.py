"""What the trainer node reports, without ROS (uda_ros.graph.trainer_status)."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

from uda_ros.graph.rounds import Round
from uda_ros.graph.trainer_status import TrainerStatus, done_line
from uda_ros.pipeline.config import AdaptConfig


def test_the_state_goes_to_the_round_status_and_the_progress_fields():
    status = TrainerStatus(AdaptConfig())
    assert status.fields(None) == {"state": "idle", "round": None, "final": False, "sha256": None,
                                   "segmentation_sha256": None, "stall": None}
    text = status.enter(Round(2, (10,), final=True), "done", sha256="ab")
    assert json.loads(text) == {"round": 2, "state": "done", "sha256": "ab"}
    status.deployed = "ab"
    status.node_status({"node": "segmentation_node", "model_sha256": "cd"})
    fields = status.fields("trainer frames: stalled")
    assert (fields["state"], fields["round"], fields["final"]) == ("done", 2, True)
    assert (fields["sha256"], fields["segmentation_sha256"], fields["stall"]) == ("ab", "cd", "trainer frames: stalled")
    assert status.nodes() == {"segmentation_node": {"model_sha256": "cd"}}


def test_training_progress_shows_while_training_only():
    status = TrainerStatus(AdaptConfig(epochs=2))
    status.enter(Round(0, (10,), final=False), "training")
    on_batch = status.start_training(["mc"], 3)
    on_batch("mc", 3)
    fields = status.fields(None)
    assert (fields["strategy"], fields["epoch"], fields["epochs"]) == ("mc", 2, 2)
    status.enter(Round(0, (10,), final=False), "done")
    assert "strategy" not in status.fields(None)


def test_a_finished_round_s_summary_is_kept_for_the_console():
    status = TrainerStatus(AdaptConfig())
    outcome = SimpleNamespace(report={"pseudo_labels": {"mc": 0.4}, "adapted": {"mc": 0.5}, "timing_s": {"train": 3.0}})
    result = SimpleNamespace(outcome=outcome, entry={"miou": {"seen": {"mc": 0.5}, "unseen": {}, "source": {}}})
    summary = status.round_done(result)
    assert summary == {"pseudo_labels": {"mc": 0.4}, "adapted": {"mc": 0.5}, "rounds": {"seen": {"mc": 0.5}}}
    assert status.fields(None)["summary"] == summary and status.fields(None)["train_s"] == 3.0


def test_a_finished_round_s_log_line_says_whether_its_model_was_published():
    rnd, model = Round(1, (10,), final=False), Path("round_001/mc.pt")
    assert done_line(rnd, model, None, {"rounds": {}}) == 'round 1 done: round_001/mc.pt published; {"rounds": {}}'
    assert done_line(rnd, model, "final", {}) == "round 1 done: round_001/mc.pt kept here (deploy final); {}"
