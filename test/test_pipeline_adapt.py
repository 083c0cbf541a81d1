"""End-to-end `uda-ros adapt` on small simulated target scenes (shared/CONTRACT.md sections 3-4)."""

import json

import pytest

from uda_ros.cli.main import main
from uda_ros.constants import STRATEGIES, TOPIC_SEMANTIC_GT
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
    # their frames and sills and Y^MC leaves the panes 0: window is the one class well below the rest.
    per_class = report["per_class"]["pseudo_labels"]["mc"]
    assert per_class.pop("window") < 60.0
    assert min(per_class.values()) >= 70.0
    assert report["pseudo_labels"]["mc"] >= 85.0
    assert report["frames"] == {"adapt": 240, "test": 60, "integrated": 240}
    assert set(report["adapted"]) == {"pt"}


def test_all_strategies_write_every_contract_key(tmp_path):
    bag = tmp_path / "tiny"
    write_sim_bag(SimConfig(domain="target", seed=102, frames=16, width=160, height=120), bag)
    run = tmp_path / "run"
    assert main(["adapt", str(bag), "--epochs", "1", "--out", str(run)]) == 0
    report = json.loads((run / "report.json").read_text())
    assert list(report["adapted"]) == list(STRATEGIES)
    assert set(report["pseudo_labels"]) == {"pt", "mc", "ir_g", "ir_i"}
    assert {"per_class", "frames", "config", "timing_s"} <= set(report)
    assert set(report["timing_s"]) >= {"segment", "integrate", "render", "refine", "train", "total"}
    assert all(0.0 <= v <= 100.0 for v in report["adapted"].values())
    for name in ("report.md", "pseudo_labels.png", "adapted.png", "miou.png"):
        assert (run / name).stat().st_size > 0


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
