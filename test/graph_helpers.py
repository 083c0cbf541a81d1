"""Helpers of the node-graph tests: node processes on a private DDS domain, recorded bags, run_graph.sh."""

from __future__ import annotations

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

from uda_ros.graph import domain as ros_domain
from uda_ros.io import image_codec as codec

ROOT = Path(__file__).resolve().parents[1]
ROS_ENV = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp",
           "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}


_HELD: dict[int, int] = {}  # domain -> its lock's descriptor, held while this test process runs


def private_domain() -> int:
    """A domain id for one test graph: 101..230 (above scripts/ros_env.sh's 1..100, below DDS's 232 limit), or
    within UDA_ROS_TEST_DOMAINS=LOW-HIGH, that no other test run on this machine holds: locked as the launcher
    locks its domain (uda_ros/graph/domain.py), for the rest of this process. Two suites side by side that drew
    the same domain at random heard each other's graphs (one swapped in the other's model)."""
    low, high = map(int, os.environ.get("UDA_ROS_TEST_DOMAINS", "101-230").split("-"))
    candidates = list(range(low, high + 1))
    random.Random(f"{os.getpid()}-{time.time_ns()}").shuffle(candidates)
    directory = ros_domain.lock_dir(os.environ)
    for domain in candidates:
        if domain not in _HELD and (fd := ros_domain.lock(directory, domain)) is not None:
            _HELD[domain] = fd
            return domain
    raise RuntimeError(f"no free ROS domain in {low}..{high} (locks in {directory})")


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

    def probe_node(self, monkeypatch, name: str):
        """An rclpy node of the test process in this graph's DDS domain (rclpy.init here; the caller shuts down)."""
        import rclpy

        for key, value in ROS_ENV.items():
            monkeypatch.setenv(key, value)
        rclpy.init(domain_id=int(self.env["ROS_DOMAIN_ID"]))
        return rclpy.create_node(name)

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
                 options: tuple[str, ...] = (), *, domain: int | None = None,
                 record: bool = True) -> tuple[Path, Path, str]:
    """scripts/run_graph.sh on `bag` with -p for each NODE:PARAM:=VALUE and `options` (in `domain`, default a
    private one; recorded unless record is False); asserts it succeeded; (run dir, recording, its standard output)."""
    run, rec = tmp_path / "graph", tmp_path / "recorded"
    domain = str(domain or private_domain())  # held by this process: the launcher keeps it as it is
    env = {**os.environ, **ROS_ENV, "ROS_DOMAIN_ID": domain, "UDA_ROS_DOMAIN_LOCKED": domain}
    cmd = [str(ROOT / "scripts" / "run_graph.sh"), str(bag), "--out", str(run), *(("--record", str(rec)) if record else ()),
           "--timeout", str(timeout), *options] + [a for p in params for a in ("-p", p)]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout + 300)
    logs = "\n".join(f"--- {p.name}\n{p.read_text()[-2500:]}" for p in sorted((run / "logs").glob("*.log")))
    assert done.returncode == 0, done.stdout + done.stderr + logs
    return run, rec, done.stdout


class NetnsPair:
    """Two hosts on one machine: network namespaces joined by a veth pair with link-local addresses
    (169.254.x.1 and .2), loopback up in each. Traffic between them crosses only that pair; nothing
    leaves them. Needs root and `ip netns`; both namespaces (and with them the pair) are removed on exit,
    also after a failure."""

    def __init__(self) -> None:
        tag = os.getpid() % 100_000
        self.names = (f"uda{tag}a", f"uda{tag}b")
        octet = 1 + tag % 254
        self.addresses = (f"169.254.{octet}.1", f"169.254.{octet}.2")
        self._veth = (f"uv{tag}a", f"uv{tag}b")

    @staticmethod
    def unavailable() -> str | None:
        """Why the pair cannot be made here, or None."""
        if os.geteuid() != 0:
            return "network namespaces need root"
        if shutil.which("ip") is None:
            return "no `ip` command (iproute2)"
        probe = f"udaprobe{os.getpid() % 100_000}"
        made = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
        if made.returncode != 0:
            return f"`ip netns add` failed: {made.stderr.strip()}"
        subprocess.run(["ip", "netns", "del", probe], capture_output=True)
        return None

    def __enter__(self) -> NetnsPair:
        a, b = self.names
        try:
            for ns in self.names:
                _ip("netns", "add", ns)
            _ip("link", "add", self._veth[0], "type", "veth", "peer", "name", self._veth[1])
            for ns, dev, addr in zip(self.names, self._veth, self.addresses, strict=True):
                _ip("link", "set", dev, "netns", ns)
                _ip("-n", ns, "addr", "add", f"{addr}/16", "dev", dev)
                _ip("-n", ns, "link", "set", dev, "up")
                _ip("-n", ns, "link", "set", "lo", "up")
        except BaseException:
            self.__exit__()
            raise
        return self

    def __exit__(self, *_: object) -> None:
        for ns in self.names:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)
        subprocess.run(["ip", "link", "del", self._veth[0]], capture_output=True)  # if it never moved into one

    def exec(self, side: int) -> list[str]:
        """The command prefix that runs a command in namespace `side` (0 or 1)."""
        return ["ip", "netns", "exec", self.names[side]]

    def received_bytes(self, side: int) -> int:
        """Bytes namespace `side` has received over the pair."""
        out = subprocess.run(["ip", "-n", self.names[side], "-s", "-j", "link", "show", self._veth[side]],
                             capture_output=True, text=True, check=True).stdout
        return int(json.loads(out)[0]["stats64"]["rx"]["bytes"])


def _ip(*args: str) -> None:
    done = subprocess.run(["ip", *args], capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {done.stderr.strip()}")
