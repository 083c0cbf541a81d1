"""`uda-ros graph` without ROS: what it starts with which parameters, its run directory, its domain lock, its shutdown."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

from uda_ros.cli.main import main
from uda_ros.errors import InputError
from uda_ros.graph import domain as ros_domain
from uda_ros.graph.launcher import RECORDER, GraphOptions, Launcher, LauncherParams, Plan, plan
from uda_ros.io import outputs


@pytest.fixture
def bag(tmp_path):
    path = tmp_path / "walk.mcap"
    path.write_bytes(b"")
    return path


@pytest.fixture
def env(tmp_path):
    locks = tmp_path / "locks"
    locks.mkdir()
    return {"UDA_ROS_LOCK_DIR": str(locks)}


def no_bags(*_):
    raise AssertionError("no source-domain bags for these options")


def params_of(args: list[str]) -> list[str]:
    return [args[i + 1] for i, a in enumerate(args) if a == "-p"]


def test_the_default_graph_starts_every_node_with_its_parameters_and_marks_its_run(tmp_path, bag, env):
    opts = GraphOptions(bag=bag, out=tmp_path / "run", record=tmp_path / "rec",
                        params=("trainer_node:epochs:=1", "bag_player_node:rate:=2.0"))
    p = plan(opts, LauncherParams(), env, no_bags)
    assert p.nodes == ["segmentation_node", "mapping_node", "render_node", "refine_node", "trainer_node", RECORDER,
                       "bag_player_node"]
    assert outputs.is_run(p.run) and (p.run / "logs").is_dir() and p.run == tmp_path / "run"
    for node in p.nodes:
        assert p.args[node][:4] == ["--ros-args", "--params-file", str(opts.config), "-p"]
        assert params_of(p.args[node])[0] == f"run_dir:={p.run}"
    assert params_of(p.args["trainer_node"])[1:] == ["epochs:=1"]
    player = params_of(p.args["bag_player_node"])
    assert player[1:] == ["rate:=2.0", f"bag:={bag}", "wait_for_nodes:=[segmentation_node,mapping_node,"
                          "render_node,refine_node,trainer_node,bag_recorder_node]"]
    assert params_of(p.args[RECORDER])[1:] == [f"output:={tmp_path / 'rec'}"]
    # DDS on this host, in a domain of 1..100 locked for the run; a second run takes another one.
    assert p.env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST" and p.lock.fd is not None
    assert p.env["UDA_ROS_DOMAIN_LOCKED"] == p.env["ROS_DOMAIN_ID"] == str(p.lock.domain) and 1 <= p.lock.domain <= 100
    other = ros_domain.take_domain(dict(env))
    assert other.domain != p.lock.domain and other.fd is not None


def test_rounds_options_set_the_render_and_trainer_parameters_and_make_the_experiments_source_bags(tmp_path, bag,
                                                                                                    env):
    made = []

    def bags(directory, seeds, frames, period):
        made.append((directory.name, tuple(seeds), frames, period))
        return [directory / f"seed{s}" for s in seeds]

    policy = LauncherParams(forgetting_seeds=(50, 51), rehearsal_seeds=(1, 2, 3))
    opts = GraphOptions(bag=bag, test_bag=bag, out=tmp_path / "run", rounds_every=8, replay=4,
                        continual="cumulative", source_replay=7, pose_relay=True, foxglove=9000,
                        params=("render_node:every_n:=9",))
    p = plan(opts, policy, env, bags)
    assert made == [("source_test", (50, 51), 20, 1.0), ("source_replay", (1, 2, 3), 9, 0.1)]  # ceil(7 / 3) * 3
    assert params_of(p.args["render_node"])[1:] == ["mode:=every_n_keyframes", "every_n:=8", "replay:=4",
                                                    "continual:=cumulative", "every_n:=9"]
    run = p.run
    assert params_of(p.args["trainer_node"])[1:] == [
        "source_replay:=7", f"source_replay_bags:=[{run}/source_replay/seed1,{run}/source_replay/seed2,"
        f"{run}/source_replay/seed3]", f"test_bag:={bag}",
        f"source_test_bags:=[{run}/source_test/seed50,{run}/source_test/seed51]"]
    assert p.nodes[-3:] == ["pose_relay_node", "foxglove_bridge_node", "bag_player_node"]
    assert "-r" in p.args["bag_player_node"] and "foxglove_bridge_node" not in params_of(p.args["bag_player_node"])[-1]
    assert params_of(p.args["foxglove_bridge_node"])[-1] == "port:=9000"


def test_strategies_that_train_on_y_ir3d_turn_the_instance_layer_on_in_the_refine_and_render_nodes(tmp_path, bag,
                                                                                                   env):
    def flags(p: Plan) -> list[str]:
        return [a for n in ("refine_node", "render_node") for a in params_of(p.args[n])[1:]]

    p = plan(GraphOptions(bag=bag, out=tmp_path / "a", strategies=("pt", "mc", "ir_3d")), LauncherParams(), env,
             no_bags)
    assert params_of(p.args["trainer_node"])[1:] == ["strategies:=[pt,mc,ir_3d]"]
    assert flags(p) == ["instance_masks:=true", "instance_layer:=true"]
    assert flags(plan(GraphOptions(bag=bag, out=tmp_path / "b"), LauncherParams(), env, no_bags)) == []
    # The trainer's parameters as the run sets them: a -p, or the parameter file's.
    deployed = plan(GraphOptions(bag=bag, out=tmp_path / "c", params=("trainer_node:strategy:=ir_g3d",)),
                    LauncherParams(), env, no_bags)
    assert flags(deployed) == ["instance_masks:=true", "instance_layer:=true"]
    config = tmp_path / "params.yaml"
    config.write_text("trainer_node:\n  ros__parameters:\n    strategies: [pt, ir_g3d]\n")
    assert flags(plan(GraphOptions(bag=bag, out=tmp_path / "d", config=config), LauncherParams(), env, no_bags)) == [
        "instance_masks:=true", "instance_layer:=true"]
    robot = plan(GraphOptions(bag=bag, out=tmp_path / "e", nodes="robot", domain="7", peers="10.0.0.2",
                              strategies=("pt", "ir_3d")), LauncherParams(), env, no_bags)
    assert flags(robot) == ["instance_masks:=true", "instance_layer:=true"]  # the other host's trainer: same options
    with pytest.raises(InputError, match="unknown or empty 'ir_4d'"):
        GraphOptions(bag=bag, strategies=("pt", "ir_4d"))


def test_a_graph_over_two_hosts_needs_a_shared_domain_and_a_way_to_the_other_host(tmp_path, bag, env):
    with pytest.raises(InputError, match="share a domain"):
        plan(GraphOptions(nodes="trainer", out=tmp_path / "t"), LauncherParams(), env, no_bags)
    with pytest.raises(InputError, match="reaches no other host"):
        plan(GraphOptions(nodes="trainer", out=tmp_path / "t", domain="7", discovery="LOCALHOST"), LauncherParams(),
             env, no_bags)
    p = plan(GraphOptions(nodes="trainer", out=tmp_path / "t", domain="7"), LauncherParams(), env, no_bags)
    assert p.nodes == ["trainer_node"] and p.env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET"
    assert p.env["ROS_DOMAIN_ID"] == "7" and p.lock.fd is not None
    robot = plan(GraphOptions(bag=bag, nodes="robot", out=tmp_path / "r", domain="7", peers="10.0.0.2"),
                 LauncherParams(), env, no_bags)
    assert "trainer_node" not in robot.nodes and robot.env["ROS_STATIC_PEERS"] == "10.0.0.2"
    assert robot.lock.fd is None and "in use by another run" in robot.lock.warning  # the trainer's run holds 7
    with pytest.raises(InputError, match="run on one host"):
        plan(GraphOptions(bag=bag, nodes="mapping_node", domain="7", out=tmp_path / "m"), LauncherParams(), env,
             no_bags)
    with pytest.raises(InputError, match="does not start"):
        plan(GraphOptions(bag=bag, nodes="trainer", domain="7", out=tmp_path / "x"), LauncherParams(), env, no_bags)


def test_a_run_is_not_overwritten_and_bad_options_are_one_line_errors(tmp_path, bag, env, capsys):
    run = tmp_path / "run"
    (run / "logs").mkdir(parents=True)
    (run / "report.json").write_text("{}")
    with pytest.raises(InputError, match="already holds a run"):
        plan(GraphOptions(bag=bag, out=run), LauncherParams(), env, no_bags)
    assert plan(GraphOptions(bag=bag, out=run, resume=True), LauncherParams(), env, no_bags).run == run
    with pytest.raises(InputError, match="already exists"):
        plan(GraphOptions(bag=bag, out=tmp_path / "new", record=run), LauncherParams(), env, no_bags)
    for args, text in ((["--rounds-every", "5", "--replay", "100", "-p", "x"], "-p x: expected NODE:PARAM:=VALUE"),
                       (["--replay", "3"], "need --rounds-every"),
                       (["--domain", "233"], "--domain 233: expected 0..232"),
                       (["--discovery", "WIDE"], "--discovery WIDE: expected LOCALHOST"),
                       (["--foxglove", "--out", str(run)], "already holds a run"),
                       (["--config", str(tmp_path / "none.yaml")], "no such parameter file")):
        assert main(["graph", str(bag), *args]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and text in err, err


def test_the_launcher_section_of_a_parameter_file_overrides_the_defaults(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text("trainer_node:\n  ros__parameters: {epochs: 1}\n"
                    "graph_launcher:\n  ros__parameters: {forgetting_seeds: [50], stop_timeout_s: 5.0}\n")
    assert LauncherParams.from_file(path) == LauncherParams(forgetting_seeds=(50,), stop_timeout_s=5.0)
    path.write_text("graph_launcher:\n  ros__parameters: {forgeting_seeds: [50]}\n")
    with pytest.raises(InputError, match="no setting forgeting_seeds"):
        LauncherParams.from_file(path)


STOPPER = """
import signal, sys, time
out, ignore = sys.argv[1], sys.argv[2] == "ignore"
def stop(*_):
    time.sleep(0.3)
    open(out, "w").write(repr(time.time()))
    sys.exit(0)
signal.signal(signal.SIGINT, signal.SIG_IGN if ignore else stop)
open(out + ".up", "w").close()
while True:
    time.sleep(0.05)
"""


def test_the_recorder_stops_last_and_a_node_that_ignores_sigint_is_killed(tmp_path, env):
    nodes = ["trainer_node", RECORDER, "mapping_node"]
    p = Plan(nodes, tmp_path, {}, ros_domain.DomainLock(1, None), None)
    launcher = Launcher(GraphOptions(), LauncherParams(stop_timeout_s=3.0), p)
    for node in nodes:
        mode = "ignore" if node == "mapping_node" else "stop"
        launcher.procs[node] = subprocess.Popen([sys.executable, "-c", STOPPER, str(tmp_path / node), mode])
    deadline = time.monotonic() + 30
    while not all((tmp_path / f"{n}.up").exists() for n in nodes) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert launcher.stop_all() == 1  # mapping_node had to be killed
    trainer, recorder = (float((tmp_path / n).read_text()) for n in ("trainer_node", RECORDER))
    assert recorder > trainer + 0.25  # SIGINT reached the recorder only once the others had stopped
    assert launcher.procs["mapping_node"].returncode == -9 and not (tmp_path / "mapping_node").exists()


def test_the_status_line_reads_the_nodes_counters_and_a_round_is_announced_once(tmp_path, capsys):
    from uda_ros.graph.progress import write_progress

    now = [50.0]
    launcher = Launcher(GraphOptions(), LauncherParams(), Plan([], tmp_path, {}, ros_domain.DomainLock(1, None), None),
                        clock=lambda: now[0])
    write_progress(tmp_path, "bag_player_node", {"played": 4, "frames": 9})
    now[0] += 12.7
    launcher.status()
    write_progress(tmp_path, "trainer_node", {"state": "done", "round": 0, "summary": {"adapted": {"mc": 20.0}}})
    launcher.status()
    launcher.status()
    assert capsys.readouterr().out.splitlines() == [
        "[run_graph] 12 s: played 4/9", "[run_graph] 12 s: played 4/9; trainer: done round 0",
        "[run_graph] round 0 done: adapted mIoU MC 20.0", "[run_graph] 12 s: played 4/9; trainer: done round 0"]
