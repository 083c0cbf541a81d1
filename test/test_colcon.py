"""Built the way a ROS user builds it: a colcon workspace holding the package, `colcon build`, install/setup.bash,
and two of the installed executables (install/lib/uda_ros, where `ros2 run` finds them) against a short bag."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from graph_helpers import ROOT, ROS_ENV, private_domain

from uda_ros.graph.progress import read_progress

SOURCES = ("uda_ros", "config", "resource", "package.xml", "setup.py", "setup.cfg")


@pytest.fixture(scope="module")
def colcon(tmp_path_factory) -> Path:
    """colcon-core and colcon-ros as test/requirements-colcon.txt pins them, in a directory of their own."""
    target = tmp_path_factory.mktemp("colcon")
    done = subprocess.run([sys.executable, "-m", "pip", "install", "--disable-pip-version-check", "-q", "--target",
                           str(target), "-r", str(ROOT / "test" / "requirements-colcon.txt")],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    return target


def node(ws: Path, name: str, log: Path, env: dict, *params: str) -> subprocess.Popen:
    args = " ".join(f"-p '{p}'" for p in params)
    return subprocess.Popen(["bash", "-c", f"source install/setup.bash && exec install/uda_ros/lib/uda_ros/{name} "
                             f"--ros-args {args}"], cwd=ws, env=env, stdout=open(log, "w"),  # noqa: SIM115
                            stderr=subprocess.STDOUT)


@pytest.mark.slow
@pytest.mark.ros
def test_colcon_build_installs_nodes_that_run_from_the_install_space(colcon, tmp_path, sim_bag, random_model):
    ws = tmp_path / "ws"
    for name in SOURCES:
        copy = shutil.copytree if (ROOT / name).is_dir() else shutil.copy2
        copy(ROOT / name, ws / "src" / "uda_ros" / name,
             **({"ignore": shutil.ignore_patterns("__pycache__")} if (ROOT / name).is_dir() else {}))
    base = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}  # nothing of this checkout: the install only
    done = subprocess.run([sys.executable, str(colcon / "bin" / "colcon"), "build", "--base-paths", "src"], cwd=ws,
                          env={**base, "PYTHONPATH": str(colcon)}, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    share = ws / "install" / "uda_ros" / "share" / "uda_ros"
    assert (share / "package.xml").is_file() and (share / "config" / "uda_ros.yaml").is_file()

    env = {**base, **ROS_ENV, "ROS_DOMAIN_ID": str(private_domain())}
    where = subprocess.run(["bash", "-c", "source install/setup.bash && python -c 'import uda_ros; "
                            "print(uda_ros.__file__)'"], cwd=ws, env={**env, "PATH": f"{Path(sys.executable).parent}:"
                           f"{env['PATH']}"}, capture_output=True, text=True, timeout=60)
    assert where.stdout.startswith(str(ws / "install" / "uda_ros" / "lib")), where.stdout + where.stderr

    run, logs = tmp_path / "run", {n: tmp_path / f"{n}.log" for n in ("segmentation_node", "bag_player_node")}
    procs = {"segmentation_node": node(ws, "segmentation_node", logs["segmentation_node"], env,
                                       f"model:={random_model}", f"run_dir:={run}")}
    procs["bag_player_node"] = node(ws, "bag_player_node", logs["bag_player_node"], env, f"bag:={sim_bag}",
                                    f"run_dir:={run}", "wait_for_nodes:=[segmentation_node]", "wait_for_posed:=[]",
                                    "adapt_at_end:=false")
    def segmented() -> int:  # as the node reports it, every couple of seconds
        return read_progress(run).get("segmentation_node", {}).get("segmented", 0)

    try:
        deadline = time.monotonic() + 180
        while "end of bag" not in logs["bag_player_node"].read_text() and time.monotonic() < deadline:
            assert all(p.poll() is None for p in procs.values()), {n: logs[n].read_text()[-2000:] for n in logs}
            time.sleep(0.5)
        frames = read_progress(run)["bag_player_node"]["frames"]
        while segmented() < frames and time.monotonic() < deadline + 30:
            time.sleep(0.5)
    finally:
        for p in procs.values():
            p.send_signal(signal.SIGINT)
        codes = {n: p.wait(60) for n, p in procs.items()}
    player = logs["bag_player_node"].read_text()
    # Every frame's prediction came back to the player (flow control), and the node counted each one once.
    assert f"end of bag: {frames} frames sent, 0 acknowledgement timeouts" in player, player[-3000:]
    assert segmented() == frames > 0
    assert codes == {n: 0 for n in codes}, {n: logs[n].read_text()[-2000:] for n in logs}
