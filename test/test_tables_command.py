"""`uda-ros tables`: the plan of the published results (uda_ros/eval/published.py), --dry-run, --lock."""

from __future__ import annotations

import fcntl
import json
import re

from uda_ros.cli.main import main
from uda_ros.eval.published import GRAPH_COMMAND, MADE_AGAIN, SAME, Step, graph_current, inputs_state, kept_on_bags_made_again
from uda_ros.sim import seeds


def test_dry_run_prints_every_command_on_the_evaluation_sets_only(capsys):
    assert main(["tables", "--all", "--dry-run"]) == 0
    lines = capsys.readouterr().out.splitlines()
    commands = [line for line in lines if not line.startswith("#")]
    assert len(commands) == sum(line.startswith("# ") for line in lines)  # a label above each command
    adapts = [c for c in commands if c.startswith("uda-ros adapt")]
    rooms, trains = len(seeds.TARGET_EVAL_SEEDS), len(seeds.TRAINING_SEEDS)
    # same + cross (every training seed, unweighted and weighted), and the offline buildings
    assert len(adapts) == 2 * rooms * trains * 2 + len(seeds.BUILDING_EVAL_SEEDS)
    assert all("--keep-current" in c for c in adapts)
    main_runs = [c for c in adapts if "_5cm/" in c]
    weighted = [c for c in adapts if "--pseudo-weight" in c]
    assert len(main_runs) == 2 * rooms * trains and len(weighted) == 2 * rooms * trains
    assert all("--strategies pt,mc,ir_g,ir_i,ir_gi,ir_3d " in c for c in main_runs)
    # PT does not train: the weighted runs fine-tune MC, IR_GI and IR_3D again, in directories of their own
    assert all("--strategies mc,ir_gi,ir_3d --pseudo-weight confidence " in c
               and re.search(r"--seed (\d) .*_5cm_confidence/train_seed\1/", c) for c in weighted)
    assert lines[:4] == [
        "## rooms 300,301,302,303,304,305,306,307,308,309: pt,mc,ir_g,ir_i,ir_gi,ir_3d with training seeds 0, 1, 2",
        "## --pseudo-weight confidence: mc,ir_gi,ir_3d with training seeds 0, 1, 2, tables of their own "
        "(<protocol>_5cm_confidence)",
        "## cost: 264 fine-tunings a protocol, 2.00 x the paper's five strategies alone",
        f"## {len(commands)} steps: 23 sim, {len(adapts)} adapt, 9 table, 3 graph"]
    # no step touches a room or building of development, pre-training or the domain gap
    development = {*seeds.TARGET_DEV_SEEDS, *seeds.BUILDING_DEV_SEEDS, *seeds.SOURCE_TRAIN_SEEDS,
                   *seeds.SOURCE_EVAL_SEEDS, *seeds.TARGET_GAP_SEEDS}
    assert not development & {int(n) for c in commands for n in re.findall(r"(?:target_seed|building/?)(\d+)", c)}
    used = {int(n) for c in commands for n in re.findall(r"--seed (\d+) ", c + " ") if "sim" in c}
    assert used == set(seeds.TARGET_EVAL_SEEDS) | set(seeds.BUILDING_EVAL_SEEDS)
    assert {int(n) for c in adapts for n in re.findall(r"--seed (\d+)", c)} == set(seeds.TRAINING_SEEDS)
    assert all("--voxel-size 0.05" in c for c in adapts if "target_seed" in c)
    graphs = [c for c in commands if "run_graph.sh" in c]
    assert len(graphs) == len(seeds.BUILDING_EVAL_SEEDS)
    # The shipped defaults: only evaluation options besides the rounds, no node's method parameter.
    for c in graphs:
        assert "--rounds-every 80" in c and "--test-bag" in c and "trainer_node" not in c
        assert re.findall(r"-p (\S+)", c) == ["bag_player_node:pause_for_rounds:=true",
                                              "bag_player_node:test_rate:=0.0"]
    tables = [c for c in commands if c.startswith("uda-ros table ")]
    assert [c.rsplit("/", 1)[1] for c in tables] == ["pseudo_labels_5cm", "same_5cm", "cross_5cm",
                                                     "same_5cm_confidence", "cross_5cm_confidence"]
    assert tables[1].count("/report.json") == 0 and tables[1].count("target_seed") == rooms * trains
    # no table mixes weighted and unweighted runs; a weighted run's pseudo-labels are the unweighted one's
    assert all(c.count("_5cm_confidence/train_seed") == c.count("target_seed") == rooms * trains
               and "--sections adapted" in c for c in tables[3:])
    assert not any("_confidence" in c for c in tables[:3])
    assert "--sections pseudo_labels" in tables[0] and tables[0].count("train_seed0/") == rooms
    # each table after the last run it reads; every run of the first training seed, buildings included,
    # before any other seed's, the weighted runs last
    for table in tables:
        assert all(commands.index(table) > commands.index(c) for c in adapts if c.split("--out ")[1].split()[0]
                   in table)
    seeds_in_order = [int(re.search(r"--seed (\d)", c).group(1)) for c in commands
                      if c.startswith("uda-ros adapt") and "target_seed" in c]
    last_first = max(i for i, c in enumerate(commands) if "--seed 0 " in c and "_5cm/" in c or "run_graph.sh" in c)
    assert seeds_in_order[:2 * rooms] == [0] * 2 * rooms
    assert all("--seed 0 " not in c or "_confidence/" in c for c in commands[last_first + 1:])
    assert commands.index(next(c for c in adapts if "--pseudo-weight" in c)) > commands.index(tables[2])
    # one table a building, and their summary (mean ± standard error over the buildings)
    building_tables = [c for c in commands if "building_table.py" in c]
    assert len(building_tables) == len(seeds.BUILDING_EVAL_SEEDS) + 1
    assert building_tables[-1].count("runs/published/building/") == len(seeds.BUILDING_EVAL_SEEDS)


def test_one_table_a_held_lock_and_bad_choices_are_one_line_and_exit_2(tmp_path, capsys):
    assert main(["tables", "--tables", "cross", "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "same_5cm" not in out and "run_graph.sh" not in out and "cross_5cm" in out
    assert main(["tables", "--tables", "pseudo_labels", "--dry-run"]) == 0
    out = capsys.readouterr().out  # the pseudo-label table needs no weighted run and one training seed
    assert "confidence" not in out and out.count("uda-ros adapt") == len(seeds.TARGET_EVAL_SEEDS)
    for args, message in ((["--all", "--tables", "same"], "one of them"), ([], "give --all"),
                          (["--tables", "same,rooms"], "unknown rooms")):
        assert main(["tables", *args, "--dry-run"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], err
    lock = tmp_path / "tables.lock"
    with open(lock, "w") as held:
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        assert main(["tables", "--tables", "same", "--lock", str(lock), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "held by another" in err[0]
    assert not (tmp_path / "out").exists()


def test_a_graph_run_is_current_for_this_code_these_bags_and_this_command(tmp_path):
    from uda_ros.eval.provenance import code_fingerprint, input_fingerprint

    bag, run = tmp_path / "seq0", tmp_path / "run"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("walk")
    run.mkdir()
    step = Step("graph", ("scripts/run_graph.sh", str(bag), "--rounds-every", "80"), "graph", run)
    prov = {"code": code_fingerprint(), "inputs": {"bag": {"path": str(bag), "sha256": input_fingerprint(bag)}}}
    (run / "report.json").write_text(json.dumps({"adapted": {"pt": 1.0}, "provenance": prov}))
    assert not graph_current(step)  # not made by this command (no record of it)
    (run / GRAPH_COMMAND).write_text(json.dumps(list(step.argv)))
    assert graph_current(step)
    assert not graph_current(Step("graph", (*step.argv, "--replay", "0"), "graph", run))
    (bag / "metadata.yaml").write_text("another walk")
    assert not graph_current(step)  # not the simulator's bag: another walk
    _simulated(bag, frames=10)
    assert not graph_current(step)  # the report does not say how many frames it saw
    report = json.loads((run / "report.json").read_text())
    (run / "report.json").write_text(json.dumps({**report, "frames": {"adapt": 3, "test": 2, "integrated": 8}}))
    assert graph_current(step)  # a simulated walk made again


def _simulated(bag, *, frames):
    """bag gets the sim.json of a `uda-ros sim` bag of `frames` frames."""
    (bag / "sim.json").write_text(json.dumps({"sim_version": 2, "config": {"seed": 1, "frames": frames}}))


def test_an_adapt_run_is_kept_when_only_its_simulated_bags_were_made_again_for_this_code_and_command(tmp_path):
    from uda_ros.eval.provenance import code_fingerprint, input_fingerprint

    bag, model, run = tmp_path / "seq0", tmp_path / "model.pt", tmp_path / "run"
    bag.mkdir()
    run.mkdir()
    (bag / "metadata.yaml").write_text("walk")
    model.write_bytes(b"weights")
    step = Step("run", ("uda-ros", "adapt", str(bag), "--out", str(run), "--keep-current"), "adapt", run)

    def record(**changes):
        _simulated(bag, frames=10)
        prov = {"code": code_fingerprint(), "argv": ["/x/uda_ros/cli/main.py", *step.argv[1:]],
                "inputs": {"bag": {"path": str(bag), "sha256": input_fingerprint(bag)},
                           "model": {"path": str(model), "sha256": input_fingerprint(model)}}, **changes}
        report = {"adapted": {"pt": 1.0}, "frames": {"adapt": 8, "test": 2, "integrated": 8}, "provenance": prov}
        (run / "report.json").write_text(json.dumps(report))
        return report

    assert inputs_state(record()) == SAME
    assert not kept_on_bags_made_again(step)  # unchanged inputs: `uda-ros adapt --keep-current` decides
    (bag / "metadata.yaml").write_text("walk, rendered again on another machine")
    assert inputs_state(json.loads((run / "report.json").read_text())) == MADE_AGAIN
    assert kept_on_bags_made_again(step)
    assert not kept_on_bags_made_again(Step("run", (*step.argv, "--seed", "1"), "adapt", run))  # another command
    record(code="0" * 64)
    assert not kept_on_bags_made_again(step)  # another code
    record()
    (bag / "metadata.yaml").write_text("walk, rendered a third time")
    _simulated(bag, frames=12)
    assert inputs_state(json.loads((run / "report.json").read_text())) is None  # a longer walk now
    assert not kept_on_bags_made_again(step)
    record()
    model.write_bytes(b"other weights")
    assert not kept_on_bags_made_again(step)  # a model is not made again
    record()
    (bag / "metadata.yaml").write_text("a recorded walk")
    (bag / "sim.json").unlink()
    assert not kept_on_bags_made_again(step)  # not the simulator's


def test_with_a_test_walk_every_test_frame_counts_and_the_walk_bounds_what_was_integrated(tmp_path):
    from uda_ros.eval.provenance import input_fingerprint

    walk, test = tmp_path / "seq0", tmp_path / "seq1"
    for bag, frames in ((walk, 10), (test, 6)):
        bag.mkdir()
        _simulated(bag, frames=frames)
    inputs = {"bag": {"path": str(walk), "sha256": "0" * 64}, "test_bag": {"path": str(test),
                                                                        "sha256": input_fingerprint(test)}}

    def state(integrated, tested):
        return inputs_state({"frames": {"integrated": integrated, "test": tested}, "provenance": {"inputs": inputs}})

    assert state(9, 6) == MADE_AGAIN  # the node graph skipped a frame while it mapped
    assert state(10, 6) == MADE_AGAIN
    assert state(11, 6) is None and state(9, 5) is None  # another walk's length


def test_steps_run_in_order_and_a_second_invocation_keeps_the_runs(tmp_path, monkeypatch, capfd):
    from uda_ros.constants import TOPIC_SEMANTIC_GT
    from uda_ros.eval import published

    bag, run = tmp_path / "bag", tmp_path / "run"
    plan = [Step("bag", ("uda-ros", "sim", "--domain", "target", "--seed", str(seeds.TARGET_DEV_SEEDS[0]), "--frames",
                         "8", "--size", "160x120", "--out", str(bag), "--keep-current"), "sim"),
            Step("run", ("uda-ros", "adapt", str(bag), "--labels-topic", TOPIC_SEMANTIC_GT, "--strategies", "pt",
                         "--out", str(run), "--keep-current"), "adapt", run)]
    monkeypatch.setattr(published.Plan, "steps", lambda self, paths, tables: plan)
    assert main(["tables", "--tables", "same", "--lock", str(tmp_path / "lock")]) == 0
    out = capfd.readouterr().out
    assert "[tables] 1/2 bag" in out and "[tables] 2/2 run" in out and "[tables] done" in out
    written = (run / "report.json").stat().st_mtime_ns
    assert main(["tables", "--tables", "same"]) == 0
    assert "its report records this code, configuration and inputs" in capfd.readouterr().out
    assert (run / "report.json").stat().st_mtime_ns == written
    # The bag made again elsewhere (other bytes, same simulator command): the run is still kept.
    with open(bag / "metadata.yaml", "a") as f:
        f.write("# rendered on another machine\n")
    monkeypatch.setattr(published.Plan, "steps", lambda self, paths, tables: plan[1:])
    assert main(["tables", "--tables", "same"]) == 0
    assert "[tables] 1/1 run: kept" in capfd.readouterr().out
    assert (run / "report.json").stat().st_mtime_ns == written


def test_a_failing_step_is_named_and_the_steps_after_it_still_run(tmp_path, monkeypatch, capfd):
    from uda_ros.eval import published

    done = tmp_path / "done"
    plan = [Step("broken", ("python", "-c", "raise SystemExit(3)"), "adapt", tmp_path / "a"),
            Step("after it", ("python", "-c", f"open({str(done)!r}, 'w')"), "table")]
    monkeypatch.setattr(published.Plan, "steps", lambda self, paths, tables: plan)
    assert main(["tables", "--tables", "same"]) == 1
    err = capfd.readouterr().err.strip().splitlines()
    assert done.exists()
    assert "step 1 (broken) exited 3" in err[0] and err[-1].endswith("1 of 2 steps failed: 1 (broken)")
