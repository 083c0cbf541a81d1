"""End-to-end `uda-ros adapt` on small simulated target scenes (docs/CONTRACT.md sections 3-4)."""

import itertools
import json

import pytest

from uda_ros.cli.main import main
from uda_ros.constants import STRATEGIES, TOPIC_SEMANTIC_GT
from uda_ros.io.bag_reader import BagReader
from uda_ros.sim.config import SimConfig
from uda_ros.sim.generate import write_sim_bag


@pytest.fixture(scope="module")
def sim_bag(tmp_path_factory):
    out = tmp_path_factory.mktemp("bags") / "target_seed100"
    write_sim_bag(SimConfig(domain="target", seed=100, frames=300), out)
    return out


def test_oracle_labels_give_multiview_labels_above_85(sim_bag, tmp_path):
    # Fed the ground truth as Y*, the map and renderer alone decide Y^MC: an oracle test of both.
    run = tmp_path / "oracle"
    assert main(["adapt", str(sim_bag), "--labels-topic", TOPIC_SEMANTIC_GT, "--strategies", "pt",
                 "--out", str(run)]) == 0
    report = json.loads((run / "report.json").read_text())
    assert report["pseudo_labels"]["pt"] == pytest.approx(100.0)
    # Window panes give the structured-light sensor no depth (as real glass), so the map holds only
    # their frames and sills; the nearest-hit fill labels the panes from those (with --mc-fill none
    # window was the one class below 60), so every class is now well rendered.
    per_class = report["per_class"]["pseudo_labels"]["mc"]
    assert min(per_class.values()) >= 70.0
    assert report["coverage"]["mc_hit"] < 0.99
    assert report["pseudo_labels"]["mc"] >= 85.0
    assert report["frames"] == {"adapt": 240, "test": 60, "integrated": 240, "scored": 240, "lost": 0}
    assert set(report["adapted"]) == {"pt"}


def test_all_strategies_write_every_contract_key(tmp_path):
    bag = tmp_path / "tiny"
    write_sim_bag(SimConfig(domain="target", seed=102, frames=16, width=160, height=120), bag)
    run = tmp_path / "run"
    assert main(["adapt", str(bag), "--epochs", "1", "--out", str(run)]) == 0
    report = json.loads((run / "report.json").read_text())
    assert list(report["adapted"]) == list(STRATEGIES)
    assert set(report["pseudo_labels"]) == {"pt", "mc", "ir_g", "ir_i"}
    assert set(report["coverage"]) == {"mc_hit"}  # ir_3d only when run
    assert {"per_class", "frames", "config", "timing_s"} <= set(report)
    assert set(report["timing_s"]) >= {"segment", "integrate", "render", "refine", "train", "total"}
    assert all(0.0 <= v <= 100.0 for v in report["adapted"].values())
    for name in ("report.md", "pseudo_labels.png", "adapted.png", "miou.png"):
        assert (run / name).stat().st_size > 0


def test_ir_3d_and_confidence_weighting_offline(tmp_path):
    bag = tmp_path / "tiny"
    write_sim_bag(SimConfig(domain="target", seed=102, frames=16, width=160, height=120), bag)
    run = tmp_path / "run"
    assert main(["adapt", str(bag), "--epochs", "1", "--strategies", "pt,mc,ir_3d", "--pseudo-weight", "confidence",
                 "--out", str(run)]) == 0
    report = json.loads((run / "report.json").read_text())
    assert list(report["adapted"]) == ["pt", "mc", "ir_3d"]
    assert set(report["pseudo_labels"]) == {"pt", "mc", "ir_3d"}
    assert set(report["instance_purity"]) == {"pt", "mc", "ir_3d"}
    assert 0.5 < report["coverage"]["ir_3d"] <= 1.0
    assert report["pseudo_labels"]["ir_3d"] != report["pseudo_labels"]["mc"]  # the instances repainted Y^MC
    assert report["config"]["pseudo_weight"] == "confidence" and report["config"]["pseudo_threshold"] == 0.5
    assert "instances" in report["timing_s"]
    assert report["config"]["instance_layer"]["merge_overlap"] == 0.8


def test_ir_g3d_trains_on_grid_and_3d_labels(tmp_path):
    bag = tmp_path / "tiny"
    write_sim_bag(SimConfig(domain="target", seed=102, frames=12, width=160, height=120), bag)
    run = tmp_path / "run"
    assert main(["adapt", str(bag), "--epochs", "2", "--strategies", "pt,ir_g3d", "--out", str(run)]) == 0
    report = json.loads((run / "report.json").read_text())
    assert list(report["adapted"]) == ["pt", "ir_g3d"]
    assert set(report["pseudo_labels"]) == {"pt", "mc", "ir_g", "ir_3d"}  # the two sets it trains on, made
    assert "ir_3d" in report["coverage"]


def test_bad_bag_is_one_line_and_exit_2(tmp_path, capsys):
    assert main(["adapt", str(tmp_path / "missing"), "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "missing" in err[0]
    assert not (tmp_path / "run").exists()


def test_unknown_strategy_is_rejected(tmp_path, capsys):
    bag = tmp_path / "b"
    write_sim_bag(SimConfig(domain="target", seed=103, frames=4, width=160, height=120), bag)
    assert main(["adapt", str(bag), "--strategies", "pt,xx", "--out", str(tmp_path / "run")]) == 2
    assert "xx" in capsys.readouterr().err


@pytest.fixture(scope="module")
def dropout_bag(tmp_path_factory):
    out = tmp_path_factory.mktemp("bags") / "dropout"
    write_sim_bag(SimConfig(domain="target", seed=103, frames=60, width=160, height=120, pose_dropout=0.1), out)
    return out


def test_frames_without_pose_are_scored_for_no_set(dropout_bag, tmp_path):
    # Oracle Y*: every set would be 100 % on posed frames; a pose-less frame's all-0 Y^MC counted as wrong
    # would pull Y^MC down by its share of the frames.
    runs = {}
    for fill in ("nearest", "none"):
        runs[fill] = tmp_path / fill
        assert main(["adapt", str(dropout_bag), "--labels-topic", TOPIC_SEMANTIC_GT, "--strategies", "pt,mc",
                     "--epochs", "1", "--mc-fill", fill, "--out", str(runs[fill])]) == 0
    dense, holes = (json.loads((runs[f] / "report.json").read_text()) for f in ("nearest", "none"))
    assert dense["frames"]["adapt"] == 48
    posed = sum(f.pose is not None for f in itertools.islice(BagReader(dropout_bag), 48))
    assert 0 < posed < 48
    assert dense["frames"]["scored"] == holes["frames"]["scored"] == posed
    assert dense["pseudo_labels"]["pt"] == pytest.approx(100.0)
    assert dense["config"]["mc_fill"] == "nearest" and holes["config"]["mc_fill"] == "none"
    assert dense["coverage"]["mc_hit"] == holes["coverage"]["mc_hit"] < 1.0
    assert dense["pseudo_labels"]["mc"] > holes["pseudo_labels"]["mc"] >= 80.0
    assert set(dense["pseudo_labels_oracle"]) == {"ir_g", "ir_i"}
    purity = dense["instance_purity"]
    assert purity["pt"]["purity"] == pytest.approx(100.0) and purity["pt"]["wrong"] == 0.0
    assert purity["mc"]["instances"] == purity["pt"]["instances"] > 0
