"""Helpers of the node-graph tests: node processes on a private DDS domain, recorded bags, run_graph.sh."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

from uda_ros.io import image_codec as codec

ROOT = Path(__file__).resolve().parents[1]
ROS_ENV = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp",
           "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}


def private_domain() -> int:
    """A domain id for one test graph (101..230: above scripts/ros_env.sh's 1..100, below DDS's 232 limit)."""
    return random.Random(f"{os.getpid()}-{time.time_ns()}").randint(101, 230)


class Graph:
    """Node processes of one test, logs in tmp_path/logs; stop() ends them with SIGINT like run_graph.sh."""

    def __init__(self, tmp_path: Path, domain: int | None = None) -> None:
        self.logs = tmp_path / "logs"
        self.logs.mkdir(parents=True, exist_ok=True)
        self.env = {**os.environ, **ROS_ENV, "ROS_DOMAIN_ID": str(domain or private_domain())}
        self.procs: dict[str, subprocess.Popen] = {}
        self._starts: dict[str, int] = {}

    def start(self, node: str, *params: str, remap: tuple[str, ...] = ()) -> subprocess.Popen:
        """Start `node` (module uda_ros.nodes.<node>) with `-p` for each "name:=value", `-r` for each "from:=to"."""
        n = self._starts[node] = self._starts.get(node, 0) + 1
        args = [sys.executable, "-m", f"uda_ros.nodes.{node}", "--ros-args"]
        for p in params:
            args += ["-p", p]
        for r in remap:
            args += ["-r", r]
        log = open(self.logs / f"{node}.{n}.log", "w")  # noqa: SIM115 - closed with the process
        self.procs[node] = subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, env=self.env, cwd=ROOT)
        return self.procs[node]

    def log(self, node: str) -> str:
        """Everything `node` logged, over all its (re)starts."""
        return "".join(p.read_text() for p in sorted(self.logs.glob(f"{node}.*.log")))

    def wait_log(self, node: str, text: str, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if text in self.log(node):
                return
            dead = {n: p.returncode for n, p in self.procs.items() if p.poll() is not None and p.returncode != 0}
            assert not dead, f"nodes died: {dead}\n" + "\n".join(f"--- {n}\n{self.log(n)[-3000:]}" for n in dead)
            time.sleep(0.5)
        raise AssertionError(f"{node} did not log {text!r} within {timeout} s:\n{self.log(node)[-3000:]}")

    def alive(self, node: str) -> bool:
        return self.procs[node].poll() is None

    def kill(self, node: str) -> None:
        self.procs[node].send_signal(signal.SIGKILL)
        self.procs[node].wait(10)

    def stop(self, timeout: float = 30.0) -> dict[str, int]:
        """SIGINT every node, then SIGKILL what is left after `timeout`; returns the exit codes."""
        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        deadline = time.monotonic() + timeout
        codes = {}
        for name, p in self.procs.items():
            try:
                codes[name] = p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                codes[name] = p.wait()
        return codes


def recorded(bag: Path) -> dict[str, list]:
    """topic -> deserialized messages of a recorded bag, in log order."""
    from rosbags.rosbag2 import Reader

    out: dict[str, list] = {}
    with Reader(bag) as reader:
        for conn, _, raw in reader.messages():
            out.setdefault(conn.topic, []).append(codec.deserialize(raw, conn.msgtype))
    return out


def small_sim_bag(tmp_path_factory, seed: int, frames: int) -> Path:
    """A 160x120 target-domain scan of room `seed`."""
    from uda_ros.sim.config import SimConfig
    from uda_ros.sim.generate import write_sim_bag

    path = tmp_path_factory.mktemp("bags") / f"target{seed}_{frames}"
    write_sim_bag(SimConfig(domain="target", seed=seed, frames=frames, width=160, height=120), path)
    return path



def run_graph_sh(tmp_path: Path, bag: Path, params: list[str], timeout: int,
                 options: tuple[str, ...] = ()) -> tuple[Path, Path, str]:
    """scripts/run_graph.sh on `bag` with -p for each NODE:PARAM:=VALUE and `options`; asserts it succeeded;
    (run dir, recording, its standard output)."""
    run, rec = tmp_path / "graph", tmp_path / "recorded"
    env = {**os.environ, **ROS_ENV, "ROS_DOMAIN_ID": str(private_domain())}
    cmd = [str(ROOT / "scripts" / "run_graph.sh"), str(bag), "--out", str(run), "--record", str(rec),
           "--timeout", str(timeout), *options] + [a for p in params for a in ("-p", p)]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout + 300)
    logs = "\n".join(f"--- {p.name}\n{p.read_text()[-2500:]}" for p in sorted((run / "logs").glob("*.log")))
    assert done.returncode == 0, done.stdout + done.stderr + logs
    return run, rec, done.stdout
