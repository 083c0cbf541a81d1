"""A command replaces only what this project wrote (docs/CONTRACT.md section 3, "Outputs"; uda_ros/io/outputs.py)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from uda_ros.cli.main import main
from uda_ros.errors import InputError
from uda_ros.io import outputs
from uda_ros.sim.config import SimConfig
from uda_ros.sim.generate import write_sim_bag

SIM = ["sim", "--domain", "target", "--seed", "5", "--frames", "2", "--size", "64x48"]


def _user_dir(path: Path) -> Path:
    """A directory of a user's files that no command may delete."""
    (path / "sub").mkdir(parents=True)
    (path / "thesis.tex").write_text("\\section{Results}")
    (path / "sub" / "data.csv").write_text("1,2\n")
    return path


def _intact(path: Path) -> bool:
    return (path / "thesis.tex").read_text() == "\\section{Results}" and (path / "sub" / "data.csv").is_file()


def _one_error_line(capsys, command: str, *words: str) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith(f"uda-ros {command}: error: "), err[0]
    for w in words:
        assert w in err[0], err[0]
    return err[0]


def _tiny_run(tmp_path: Path, name: str = "run") -> Path:
    """A run directory as `uda-ros adapt` leaves it (report.json, its mark, a figure)."""
    run = tmp_path / name
    run.mkdir()
    (run / "report.json").write_text(json.dumps({"pseudo_labels": {"pt": 40.0, "mc": 45.0},
                                                 "adapted": {"pt": 41.0, "mc": 44.0}, "config": {"seed": 0}}))
    (run / "stale_figure.png").write_bytes(b"old run")
    return run


# --- sim ------------------------------------------------------------------------------------------


def test_sim_refuses_a_directory_of_user_files_before_any_work(tmp_path, capsys, monkeypatch):
    out = _user_dir(tmp_path / "thesis")
    monkeypatch.setattr("uda_ros.sim.generate.build_scene", lambda cfg: pytest.fail("work began before the check"))
    assert main([*SIM, "--out", str(out)]) == 2
    _one_error_line(capsys, "sim", str(out), "did not write", "--force")
    assert _intact(out) and sorted(p.name for p in tmp_path.iterdir()) == ["thesis"]
    assert main([*SIM, "--sequences", "2", "--out", str(out)]) == 2
    _one_error_line(capsys, "sim", str(out))
    assert _intact(out)


def test_sim_force_replaces_user_files(tmp_path):
    out = _user_dir(tmp_path / "x")
    assert main([*SIM, "--out", str(out), "--force"]) == 0
    assert outputs.is_bag(out) and not (out / "thesis.tex").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x"]  # no partial directory left


@pytest.mark.parametrize("sequences", ["1", "2"])
def test_sim_out_that_is_a_file_is_one_line_before_any_work(tmp_path, capsys, sequences):
    out = tmp_path / "notes.txt"
    out.write_text("mine")
    assert main([*SIM, "--sequences", sequences, "--out", str(out)]) == 2
    _one_error_line(capsys, "sim", str(out), "is a file")
    assert out.read_text() == "mine"


def test_sim_replaces_its_own_bag_and_a_bag_of_an_older_version(tmp_path):
    out = tmp_path / "bag"
    assert main([*SIM, "--out", str(out)]) == 0
    assert (out / outputs.BAG_MARKER).is_file()
    (out / outputs.BAG_MARKER).unlink()  # a bag written before the mark: sim.json alone
    (out / "extra.txt").write_text("left by the old bag")
    assert main([*SIM, "--out", str(out)]) == 0
    assert (out / outputs.BAG_MARKER).is_file() and not (out / "extra.txt").exists()


def test_sim_sequences_rewrite_their_own_directory_and_drop_stale_sequences(tmp_path):
    out = tmp_path / "cross"
    assert main([*SIM, "--sequences", "3", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == [outputs.SEQUENCES_MARKER, "seq0", "seq1", "seq2"]
    (out / outputs.SEQUENCES_MARKER).unlink()  # written before the mark: only seq<k> bags
    assert outputs.is_sequences(out)
    assert main([*SIM, "--sequences", "2", "--out", str(out), "--keep-current"]) == 0
    assert sorted(p.name for p in out.iterdir()) == [outputs.SEQUENCES_MARKER, "seq0", "seq1"]


def test_sim_keep_current_into_a_user_directory_is_refused(tmp_path, capsys):
    out = _user_dir(tmp_path / "d")
    assert main([*SIM, "--keep-current", "--out", str(out)]) == 2
    assert _intact(out)


# --- scannet2bag ----------------------------------------------------------------------------------


def _exported(root: Path) -> Path:
    import scannet_fixtures as fx

    return fx.write_exported(root, fx.make_scene(3, color_size=(160, 120), depth_size=(80, 60), seed=1))


def test_scannet2bag_never_writes_over_or_into_its_input(tmp_path, capsys):
    scene = _exported(tmp_path / "scene")
    before = sorted(str(p.relative_to(scene)) for p in scene.rglob("*"))
    for out, force in ((scene, []), (scene, ["--force"]), (scene / "bag", ["--force"]), (tmp_path, ["--force"])):
        assert main(["scannet2bag", "--scannet-dir", str(scene), "--out", str(out), *force]) == 2
        line = _one_error_line(capsys, "scannet2bag", "input", "refused even with --force")
        assert str(scene) in line
    assert sorted(str(p.relative_to(scene)) for p in scene.rglob("*")) == before


def test_scannet2bag_refuses_user_files_and_replaces_its_own_bag(tmp_path, capsys):
    scene = _exported(tmp_path / "scene")
    out = _user_dir(tmp_path / "out")
    args = ["scannet2bag", "--scannet-dir", str(scene), "--size", "64x48", "--out", str(out)]
    assert main(args) == 2
    _one_error_line(capsys, "scannet2bag", str(out), "--force")
    assert _intact(out)
    assert main([*args, "--force"]) == 0 and outputs.is_bag(out) and not (out / "thesis.tex").exists()
    assert main(args) == 0  # its own bag: replaced without --force


# --- pretrain / checkpoints -----------------------------------------------------------------------


def test_pretrain_refuses_a_directory_and_a_foreign_file_before_any_work(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr("uda_ros.train.pretrain.training_set", lambda *a, **k: pytest.fail("work began"))
    args = ["pretrain", "--sim-seeds", "0", "--frames-per-scene", "2", "--epochs", "1"]
    existing = _user_dir(tmp_path / "models")
    assert main([*args, "--out", str(existing)]) == 2
    _one_error_line(capsys, "pretrain", str(existing), "is a directory")
    assert _intact(existing)
    foreign = tmp_path / "sam_b.pt"
    foreign.write_bytes(b"someone else's weights")
    assert main([*args, "--out", str(foreign)]) == 2
    _one_error_line(capsys, "pretrain", str(foreign), "not a checkpoint")
    assert foreign.read_bytes() == b"someone else's weights"


def test_pretrain_out_inside_a_training_bag_is_refused(tmp_path, capsys):
    bag = tmp_path / "bag"
    write_sim_bag(SimConfig(domain="source", seed=0, frames=2, width=32, height=24), bag)
    assert main(["pretrain", "--sim-seeds", "none", "--bag", str(bag), "--out", str(bag / "m.pt"), "--force"]) == 2
    _one_error_line(capsys, "pretrain", "inside the input")


def test_save_checkpoint_replaces_only_checkpoints(tmp_path):
    from uda_ros.models.checkpoint import save_checkpoint
    from uda_ros.models.registry import DEFAULT_MODEL, build_model

    model = build_model(DEFAULT_MODEL, pretrained_backbone=False)
    path = save_checkpoint(model, tmp_path / "m.pt", model_name=DEFAULT_MODEL, meta={})
    assert outputs.is_checkpoint(path)
    save_checkpoint(model, path, model_name=DEFAULT_MODEL, meta={"again": 1})  # its own: replaced
    other = tmp_path / "notes.pt"
    other.write_text("not a checkpoint")
    with pytest.raises(InputError, match="did not write"):
        save_checkpoint(model, other, model_name=DEFAULT_MODEL, meta={})
    assert other.read_text() == "not a checkpoint"
    save_checkpoint(model, other, model_name=DEFAULT_MODEL, meta={}, force=True)
    assert outputs.is_checkpoint(other)


def test_a_reference_layout_checkpoint_of_this_project_is_recognised(tmp_path):
    import torch

    from uda_ros.models.checkpoint import REFERENCE_PREFIX

    state = {REFERENCE_PREFIX + "backbone.conv1.weight": torch.zeros(1)}
    torch.save({"state_dict": state, "epoch": 0, "global_step": 0, "uda_ros": {"model_name": "x"}}, tmp_path / "a.ckpt")
    torch.save({"state_dict": state, "epoch": 0, "global_step": 0}, tmp_path / "paper.ckpt")  # the paper's own file
    assert outputs.is_checkpoint(tmp_path / "a.ckpt") and not outputs.is_checkpoint(tmp_path / "paper.ckpt")


# --- adapt ----------------------------------------------------------------------------------------


def test_adapt_refuses_user_files_a_file_and_its_inputs_before_any_work(tmp_path, capsys, monkeypatch):
    bag = tmp_path / "bag"
    write_sim_bag(SimConfig(domain="target", seed=5, frames=2, width=64, height=48), bag)
    monkeypatch.setattr("uda_ros.pipeline.adapt.BagReader", lambda *a, **k: pytest.fail("work began before the check"))
    user = _user_dir(tmp_path / "results")
    assert main(["adapt", str(bag), "--out", str(user)]) == 2
    _one_error_line(capsys, "adapt", str(user), "did not write", "--force")
    assert _intact(user)
    afile = tmp_path / "run.txt"
    afile.write_text("x")
    assert main(["adapt", str(bag), "--out", str(afile)]) == 2
    _one_error_line(capsys, "adapt", "is a file")
    for out in (bag, bag / "run", tmp_path):
        assert main(["adapt", str(bag), "--out", str(out), "--force"]) == 2
        _one_error_line(capsys, "adapt", "input", "refused even with --force")
    model = tmp_path / "m.pt"
    model.write_bytes(b"")
    assert main(["adapt", str(bag), "--model", str(model), "--out", str(model)]) == 2
    _one_error_line(capsys, "adapt", "is the input")
    assert outputs.is_bag(bag)


def test_adapt_replaces_an_old_run_whole(tmp_path):
    bag = tmp_path / "bag"
    write_sim_bag(SimConfig(domain="target", seed=5, frames=6, width=64, height=48), bag)
    run = _tiny_run(tmp_path)
    (run / "table").mkdir()
    assert main(["adapt", str(bag), "--strategies", "pt,mc", "--epochs", "1", "--out", str(run)]) == 0
    names = {p.name for p in run.iterdir()}
    assert {"report.json", "report.md", outputs.RUN_MARKER} <= names
    assert "stale_figure.png" not in names and "table" not in names
    assert json.loads((run / "report.json").read_text())["frames"]["adapt"] == 5
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bag", "run"]


def test_a_run_that_stopped_before_its_report_is_recognised_by_its_mark(tmp_path):
    run = tmp_path / "graph_run"
    (run / "logs").mkdir(parents=True)
    assert not outputs.owned(run, outputs.RUN)
    outputs.write_marker(run, outputs.RUN_MARKER, kind="run")
    assert outputs.owned(run, outputs.RUN)


# --- table ----------------------------------------------------------------------------------------


def test_table_refuses_user_files_a_file_and_a_run_directory(tmp_path, capsys):
    run = _tiny_run(tmp_path)
    user = _user_dir(tmp_path / "paper")
    assert main(["table", str(run), "--out", str(user)]) == 2
    _one_error_line(capsys, "table", str(user), "table.md", "--force")
    assert _intact(user) and not (user / "table.md").exists()
    afile = tmp_path / "table.txt"
    afile.write_text("x")
    assert main(["table", str(run), "--out", str(afile)]) == 2
    _one_error_line(capsys, "table", "is a file")
    assert main(["table", str(run), "--out", str(run), "--force"]) == 2
    _one_error_line(capsys, "table", "run directory", "refused even with --force")
    assert (run / "stale_figure.png").exists()


def test_table_rewrites_its_own_files_and_leaves_others(tmp_path):
    run = _tiny_run(tmp_path)
    out = run / "table"  # inside the run directory, as scripts/demo.sh writes it
    assert main(["table", str(run), "--out", str(out)]) == 0
    assert {"table.md", "pseudo_labels.png", "adapted.png"} <= {p.name for p in out.iterdir()}
    (out / "target_seed100").mkdir()
    (out / "target_seed100" / "report.json").write_text("{}")  # copies kept beside a table (docs/results)
    (out / "scenes_adapted.png").write_bytes(b"from a table with figure rows")
    assert main(["table", str(run), "--out", str(out)]) == 0
    assert (out / "target_seed100" / "report.json").is_file()
    assert not (out / "scenes_adapted.png").exists()  # this table has no figure rows: the stale grid is gone
    assert main(["table", str(run), "--out", str(_user_dir(tmp_path / "u")), "--force"]) == 0


def test_a_directory_of_runs_before_its_first_table_is_a_table_directory(tmp_path):
    from uda_ros.eval.table import SCENE_GRIDS, SECTIONS, TABLE_FILES

    assert set(TABLE_FILES) == {"table.md", *(f"{s}.png" for s in SECTIONS), *(f"scenes_{g}.png" for g in SCENE_GRIDS)}
    out = tmp_path / "same_5cm"  # scripts/scannet_tables.sh: OUT/<name>/<scene>_00 runs, then the table in OUT/<name>
    runs = [_tiny_run(out.mkdir(exist_ok=True) or out, f"scene000{i}_00") for i in range(2)]
    assert main(["table", *map(str, runs), "--out", str(out)]) == 0
    assert (out / "table.md").is_file() and all((r / "report.json").is_file() for r in runs)
    (out / "notes.txt").write_text("mine")
    (out / "table.md").unlink()
    assert not outputs.owned(out, outputs.TABLE_DIR)


# --- the primitives --------------------------------------------------------------------------------


def test_check_out_messages_are_one_line():
    with pytest.raises(InputError) as exc:
        outputs.check_out(Path(__file__).parent, outputs.RUN)
    assert "\n" not in str(exc.value) and "--force" in str(exc.value)
