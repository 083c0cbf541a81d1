"""The trainer node's rounds without ROS (uda_ros.graph.trainer): what they start from, their record, their report."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import pytest

from uda_ros.errors import InputError
from uda_ros.graph.params.trainer import TrainerParams
from uda_ros.graph.rounds import Round
from uda_ros.graph.trainer import Trainer, round_failure
from uda_ros.graph.trainer_round import RoundReport
from uda_ros.graph.transfer import file_sha256


def test_a_round_fails_with_its_message_when_given_bad_input_and_with_its_traceback_on_a_bug():
    assert round_failure(InputError("no keyframes")) == "no keyframes"
    assert round_failure(ValueError("bad size")) == "bad size"
    try:
        raise KeyError("x")
    except KeyError as exc:
        text = round_failure(exc)
    assert text.startswith("Traceback (most recent call last):") and text.endswith("KeyError: 'x'\n")


def test_the_trainer_starts_from_the_source_model_and_records_its_rounds(tmp_path, random_model):
    lines = []
    trainer = Trainer(TrainerParams(run_dir=str(tmp_path), model=str(random_model)), lines.append)
    assert trainer.model_path == random_model and trainer.source_sha256 == file_sha256(random_model)
    assert lines == [] and trainer.source_frames == [] and trainer.rehearsal == []  # no source-domain bags
    assert trainer.record.state_dir == tmp_path / "trainer"
    assert Trainer(TrainerParams(run_dir=str(tmp_path), model=str(random_model), deploy="every_round"),
                   lines.append).source_sha256 is None  # every round's model replaces it
    with pytest.raises(InputError, match="no such bag"):
        Trainer(TrainerParams(run_dir=str(tmp_path), model=str(random_model), test_bag=str(tmp_path / "none")),
                lines.append)

    first, final = Round(0, (10,), final=False), Round(1, (10,), final=True)
    trainer.fail(first, "no keyframes")
    assert trainer.record.state(0) == "failed" and not (tmp_path / "failed.json").exists()
    trainer.fail(final, "no keyframes")
    assert json.loads((tmp_path / "failed.json").read_text()) == {"round": 1, "error": "no keyframes"}

    for index in range(3):
        trainer.record.dir(index).mkdir(parents=True, exist_ok=True)
        (trainer.record.dir(index) / "mc.pt").write_bytes(b"model")
    result = SimpleNamespace(deployed=trainer.record.dir(2) / "mc.pt", report_path=tmp_path / "report.json",
                             outcome=SimpleNamespace(checkpoints={"mc": trainer.record.dir(2) / "mc.pt"}),
                             entry={"round": 2})
    trainer.done(Round(2, (10,), final=False), result, lines.append)
    assert trainer.record.state(2) == "done" and trainer.record.entries() == [{"round": 2}]
    assert lines == ["round 2: deleted 1 checkpoints of rounds before 1"]  # round 1's stays, round 0's goes
    assert not (trainer.record.dir(0) / "mc.pt").exists() and (trainer.record.dir(1) / "mc.pt").exists()


def test_a_graph_round_s_report_records_the_other_nodes():
    nodes = {"refine_node": {"segmenter": "sam", "refine_s": 2.5}, "bag_player_node": {"lost": 3}}
    report = RoundReport.of_graph(Path("run"), {"graph": True}, nodes)
    assert report.dir == Path("run") and report.lost == 3 and report.stage_timing == {"refine": 2.5}
    assert report.config == {"graph": True, "segmenter": "sam", "grid_spacing": "unknown", "min_area_frac": "unknown",
                             "mc_fill": "unknown"}
    assert RoundReport.of_graph(Path("run"), {}, {}).lost == 0
