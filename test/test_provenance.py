"""report.json provenance (uda_ros/eval/provenance.py) and `uda-ros adapt --keep-current`."""

from __future__ import annotations

import dataclasses
import json
import subprocess

import pytest

from uda_ros.eval import provenance
from uda_ros.mapping.config import MapConfig
from uda_ros.pipeline.config import AdaptConfig
from uda_ros.pipeline.round import round_provenance


def test_round_provenance_records_every_field_of_every_config():
    cfg = AdaptConfig(mc_fill="none", loss="softmax_ce", seed=2, epochs=8)
    prov = round_provenance(cfg, ("pt", "mc", "ir_gi"), settings={"deploy": "final"}, inputs={"bag": None})
    assert {"commit", "dirty", "code", "versions", "host", "argv", "config", "inputs"} <= set(prov)
    assert set(prov["versions"]) == {"uda_ros", "torch", "torchvision", "open3d"}
    config = prov["config"]
    # Generic over the dataclasses: every field, so a field added later appears without a change here.
    assert set(config["adapt"]) == {f.name for f in dataclasses.fields(AdaptConfig)}
    assert set(config["map"]) == {f.name for f in dataclasses.fields(MapConfig)}
    assert config["map"]["vote_weight"] == MapConfig.vote_weight
    assert config["render"]["fill"] == "none" and config["adapt"]["loss"] == "softmax_ce"
    assert set(config["train"]) == {"mc", "ir_gi"}  # pt trains on nothing
    assert config["train"]["mc"]["epochs"] == 8 and config["train"]["ir_gi"]["epochs"] == 4
    assert config["train"]["mc"]["seed"] == 2 and config["train"]["mc"]["loss"] == "softmax_ce"
    assert config["run"] == {"deploy": "final"} and prov["inputs"] == {}
    json.dumps(prov)  # JSON types only


def _git(repo, *args):
    subprocess.run(["git", "-C", str(repo), *args], check=True, capture_output=True)


def test_git_state_reports_commit_and_dirty_tree(tmp_path):
    repo = tmp_path / "repo"
    (repo / "uda_ros").mkdir(parents=True)
    (repo / "uda_ros" / "__init__.py").write_text("")
    (repo / "uda_ros" / "a.py").write_text("x = 1\n")
    _git(repo, "init", "-q")
    _git(repo, "add", ".")
    _git(repo, "-c", "user.email=t@t", "-c", "user.name=t", "commit", "-qm", "one")
    commit, dirty = provenance.git_state(repo)
    assert len(commit) == 40 and dirty is False
    (repo / "uda_ros" / "a.py").write_text("x = 2\n")
    assert provenance.git_state(repo) == (commit, True)
    _git(repo, "checkout", "-q", "--", ".")
    (repo / "uda_ros" / "new.py").write_text("")  # untracked code would be imported
    assert provenance.git_state(repo) == (commit, True)
    assert provenance.git_state(tmp_path / "elsewhere") == (None, None)  # not a checkout: no commit, not a guess
    installed = repo / ".venv" / "site-packages"  # a package inside some repository that does not track it
    installed.mkdir(parents=True)
    assert provenance.git_state(installed) == (None, None)


def test_code_fingerprint_changes_when_a_file_changes(tmp_path):
    package = tmp_path / "uda_ros"
    (package / "sub").mkdir(parents=True)
    (package / "sub" / "m.py").write_text("a = 1\n")
    (tmp_path / "config").mkdir()
    (tmp_path / "config" / "uda_ros.yaml").write_text("x: 1\n")
    first = provenance.code_fingerprint(package)
    assert provenance.code_fingerprint(package) == first
    (package / "sub" / "m.py").write_text("a = 2\n")
    second = provenance.code_fingerprint(package)
    assert second != first
    (tmp_path / "config" / "uda_ros.yaml").write_text("x: 2\n")
    third = provenance.code_fingerprint(package)
    assert third not in (first, second)
    (package / "sub" / "notes.txt").write_text("not code")
    assert provenance.code_fingerprint(package) == third
    # the published tables' plan chooses runs, it computes none: a new plan keeps the runs it names
    for plan in provenance.PLAN_FILES:
        (package / plan).parent.mkdir(parents=True, exist_ok=True)
        (package / plan).write_text("rooms = (300,)\n")
    assert provenance.code_fingerprint(package) == third


def test_same_run_ignores_commit_argv_and_paths_but_not_config_code_or_inputs(tmp_path):
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("one")
    a = provenance.collect({"adapt": AdaptConfig()}, {"bag": bag}, argv=["uda-ros", "adapt"])
    moved = tmp_path / "moved"
    bag.rename(moved)
    b = {**provenance.collect({"adapt": AdaptConfig()}, {"bag": moved}, argv=["x"]), "commit": "other"}
    assert provenance.same_run(a, b)
    assert not provenance.same_run(a, provenance.collect({"adapt": AdaptConfig(epochs=3)}, {"bag": moved}))
    (moved / "metadata.yaml").write_text("two")
    assert not provenance.same_run(a, provenance.collect({"adapt": AdaptConfig()}, {"bag": moved}))
    assert not provenance.same_run(a, {**a, "code": "0" * 64})
    assert not provenance.same_run(a, None)


def test_differences_name_the_settings_that_differ():
    diff = provenance.differences({"r1": {"adapt": {"epochs": 10, "loss": "ce"}},
                                   "r2": {"adapt": {"epochs": 5, "loss": "ce"}, "map": {"vote_weight": "rays"}}})
    assert diff == {"adapt.epochs": {"r1": 10, "r2": 5}, "map.vote_weight": {"r1": None, "r2": "rays"}}


@pytest.fixture(scope="module")
def tiny_bag(tmp_path_factory):
    from uda_ros.sim.config import SimConfig
    from uda_ros.sim.generate import write_sim_bag

    bag = tmp_path_factory.mktemp("bags") / "tiny"
    write_sim_bag(SimConfig(domain="target", seed=110, frames=12, width=160, height=120), bag)
    return bag


def test_keep_current_keeps_an_equal_run_and_reruns_another_configuration(tiny_bag, tmp_path, capsys):
    from uda_ros.cli.main import main
    from uda_ros.constants import TOPIC_SEMANTIC_GT

    run = tmp_path / "run"
    # Y* from the ground truth and PT only: no training, the map and the report are what is exercised.
    args = ["adapt", str(tiny_bag), "--labels-topic", TOPIC_SEMANTIC_GT, "--strategies", "pt", "--out", str(run)]
    assert main(args) == 0
    report = json.loads((run / "report.json").read_text())
    prov = report["provenance"]
    assert prov["inputs"]["bag"]["sha256"] and prov["inputs"]["model"]["sha256"]
    assert prov["config"]["run"]["labels_topic"] == TOPIC_SEMANTIC_GT
    written = (run / "report.json").stat().st_mtime_ns
    capsys.readouterr()

    assert main([*args, "--keep-current"]) == 0
    assert "kept" in capsys.readouterr().out
    assert (run / "report.json").stat().st_mtime_ns == written

    assert main([*args, "--keep-current", "--mc-fill", "none"]) == 0
    assert "kept" not in capsys.readouterr().out
    rerun = json.loads((run / "report.json").read_text())["provenance"]
    assert rerun["config"]["render"]["fill"] == "none" and rerun["config"]["adapt"]["mc_fill"] == "none"
