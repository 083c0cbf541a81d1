"""The graph over two hosts with no shared filesystem, on one machine: the trainer in one network namespace, every
other node in another, joined by a veth pair with link-local addresses (test/graph_helpers.py NetnsPair).

Each "host" runs scripts/run_graph.sh with its own run directory and cannot see the other's: its command
mounts an empty tmpfs over the other host's directory (`ip netns exec` gives it a mount namespace of its
own), so a checkpoint reaches the robot only as bytes over DDS. The same bag also runs on one host (in
the robot's namespace), and the two reports must agree.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pytest

from graph_helpers import ROOT, ROS_ENV, NetnsPair, private_domain

from uda_ros.graph.transfer import file_sha256

PARAMS = ["trainer_node:epochs:=1", "trainer_node:label_timeout_s:=30.0"]


@pytest.fixture(scope="module")  # module scope, first in the test's arguments: skipped before the bag is made
def hosts():
    if (why := NetnsPair.unavailable()) is not None:
        pytest.skip(why)
    with NetnsPair() as pair:  # removed again however the test ends
        yield pair


def run_graph(pair: NetnsPair, side: int, hidden: Path, args: list[str], logs: Path) -> subprocess.Popen:
    """scripts/run_graph.sh in namespace `side`, with `hidden` (the other host's directory) out of its sight."""
    hidden.mkdir(parents=True, exist_ok=True)
    lock_dir = logs.parent / f"locks{side}"  # each host its own domain locks (scripts/ros_env.sh)
    lock_dir.mkdir(exist_ok=True)
    env = {**os.environ, **ROS_ENV, "UDA_ROS_LOCK_DIR": str(lock_dir)}
    cmd = [*pair.exec(side), "sh", "-c", 'mount -t tmpfs uda_other_host "$0" && exec "$@"', str(hidden),
           str(ROOT / "scripts" / "run_graph.sh"), *args]
    return subprocess.Popen(cmd, env=env, stdout=open(logs, "w"), stderr=subprocess.STDOUT)  # noqa: SIM115


def finished(proc: subprocess.Popen, log: Path, run: Path, timeout: float) -> None:
    try:
        code = proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        code = proc.wait()
    node_logs = "\n".join(f"--- {p.name}\n{p.read_text()[-2500:]}" for p in sorted((run / "logs").glob("*.log")))
    assert code == 0, f"{log.read_text()[-3000:]}\n{node_logs}"


def comparable(report: dict, runs: list[Path]) -> dict:
    """The report without its timings, without the config entries that name a run directory, and with its
    provenance less the command line and host (the trainer's argv names its run directory)."""
    config = {k: v for k, v in report["config"].items()
              if not (isinstance(v, str) and any(str(r) in v for r in runs))}
    provenance = {k: v for k, v in report["provenance"].items() if k not in ("argv", "host")}
    return {**{k: v for k, v in report.items() if k != "timing_s"}, "config": config, "provenance": provenance}


@pytest.mark.slow
@pytest.mark.ros
def test_trainer_on_another_host_gives_the_one_host_report_and_swaps_the_robots_model(hosts, tmp_path, sim_bag,
                                                                                      briefly_trained_model):
    trainer_side, robot_side = 0, 1
    model = [f"trainer_node:model:={briefly_trained_model}", f"segmentation_node:model:={briefly_trained_model}"]
    params = [a for p in model + PARAMS for a in ("-p", p)]
    domain = str(private_domain())

    one = tmp_path / "one_host" / "run"
    proc = run_graph(hosts, robot_side, tmp_path / "elsewhere", [str(sim_bag), "--out", str(one), "--domain", domain,
                                                                 "--timeout", "900", *params],
                     tmp_path / "one_host.log")
    finished(proc, tmp_path / "one_host.log", one, 1200)

    workstation, robot = tmp_path / "workstation", tmp_path / "robot"
    subset = ["--domain", domain, "--discovery", "SUBNET", "--timeout", "900", *params]
    trainer = run_graph(hosts, trainer_side, robot, ["--nodes", "trainer", "--out", str(workstation / "run"),
                                                     "--peers", hosts.addresses[robot_side], *subset],
                        tmp_path / "workstation.log")
    received_before = hosts.received_bytes(robot_side)
    rest = run_graph(hosts, robot_side, workstation, [str(sim_bag), "--nodes", "robot", "--out", str(robot / "run"),
                                                      "--peers", hosts.addresses[trainer_side], *subset],
                     tmp_path / "robot.log")
    finished(rest, tmp_path / "robot.log", robot / "run", 1200)
    finished(trainer, tmp_path / "workstation.log", workstation / "run", 300)

    assert not (robot / "run" / "report.json").exists() and not (workstation / "run" / "mapping").exists()
    two_hosts = json.loads((workstation / "run" / "report.json").read_text())
    one_host = json.loads((one / "report.json").read_text())
    runs = [one, workstation / "run", robot / "run"]
    assert comparable(two_hosts, runs) == comparable(one_host, runs)
    # The robot's nodes' busy seconds and settings reached the trainer's report over /uda/status.
    assert list(two_hosts["timing_s"]) == list(one_host["timing_s"]) and two_hosts["config"]["segmenter"] == "geometric"

    deployed = workstation / "run" / "trainer" / "round_000" / "ir_gi.pt"
    received = robot / "run" / "segmentation" / "models" / f"{file_sha256(deployed)[:16]}.pt"
    log = (robot / "run" / "logs" / "segmentation_node.log").read_text()
    assert f"{deployed} is not on this host" in log and f"received {deployed}" in log, log[-3000:]
    assert f"swapped in {received}" in log and file_sha256(received) == file_sha256(deployed)
    # Every byte of it came over the veth pair.
    assert hosts.received_bytes(robot_side) - received_before > deployed.stat().st_size
