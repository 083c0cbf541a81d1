"""`uda-ros graph`: the node graph on a bag, every node its own process, until the adaptation round(s) are done.

ROS-free: the nodes are processes (`python -m uda_ros.nodes.<node> --ros-args ...`), the run's state is read from
the files the nodes write (RUN_DIR/status, report.json, failed.json; uda_ros.graph.progress). What the launcher
decides:

* the nodes to start (`--nodes`; the player waits for every other node it starts but the Foxglove bridge) and
  each one's parameters: the parameter file, run_dir, what the options set, then the user's `-p`, which win;
* the run directory, marked as one (io/outputs) before any node starts, so that `uda-ros adapt --out` may later
  replace it even when the run stops before its report;
* the ROS environment (graph/domain.py: a private, locked ROS_DOMAIN_ID; DDS on this host unless told otherwise);
* the source-domain bags of an experiment (forgetting set, rehearsal set: LauncherParams, the `graph_launcher`
  section of config/uda_ros.yaml);
* when the run is over: where the trainer runs, once report.json is written and the segmentation node (on any
  host) runs the last model; elsewhere once the trainer has finished the final round as the render node heard it;
* the shutdown: SIGINT to every node, the recorder last (what the others sent before they stopped is still taken
  off the wire and written), SIGKILL after stop_timeout_s.

Exit status: 0 when the run ended as above and every node ran and stopped cleanly; 1 when a node died, the
timeout passed or a node had to be killed; 2 for bad usage (InputError, one line).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import yaml

from uda_ros.errors import InputError
from uda_ros.graph import domain as ros_domain
from uda_ros.graph import progress
from uda_ros.graph.rounds import RoundConfig
from uda_ros.io import outputs
from uda_ros.io.bag_writer import COMPRESSIONS
from uda_ros.pipeline.config import AdaptConfig, needs_instances
from uda_ros.sim.seeds import SOURCE_EVAL_SEEDS, SOURCE_TRAIN_SEEDS

ROOT = Path(__file__).resolve().parents[2]
_CHECKOUT = (ROOT / "config" / "uda_ros.yaml").is_file()
# A checkout's config/ and runs/, else those of an installed package (pip or colcon: PREFIX/lib/pythonX.Y/
# site-packages/uda_ros, its data files in PREFIX/share/uda_ros) and runs/ where it is started.
DEFAULT_CONFIG = (ROOT if _CHECKOUT else Path(__file__).resolve().parents[5] / "share" / "uda_ros") / "config" / \
    "uda_ros.yaml"
RUNS = ROOT / "runs" if _CHECKOUT else Path("runs")
#: The parameter file's section of the launcher's own settings (no node has this name).
LAUNCHER_SECTION = "graph_launcher"
PREFIX = "[run_graph]"

#: Every node executable the launcher may start.
ALL_NODES = ("segmentation_node", "mapping_node", "render_node", "refine_node", "trainer_node", "bag_recorder_node",
             "pose_relay_node", "foxglove_bridge_node", "bag_player_node")
RECORDER = "bag_recorder_node"


@dataclass(frozen=True)
class LauncherParams:
    """The launcher's settings and an experiment's policy (config/uda_ros.yaml, section graph_launcher)."""

    timeout_s: float = 7200.0  # --timeout's default
    status_period_s: float = 10.0  # between two status lines
    stop_timeout_s: float = 30.0  # after SIGINT, before SIGKILL
    deploy_wait_s: float = 60.0  # for the segmentation node to run the last model, after the report
    # The forgetting set (--rounds-every): the 5 held-out source rooms (one of each type), 20 frames 1 s apart in
    # each, as the model card measures the source model (20 frames 0.1 s apart would be 2 s of one corner of a room).
    forgetting_seeds: tuple[int, ...] = SOURCE_EVAL_SEEDS
    forgetting_frames: int = 20
    forgetting_frame_period_s: float = 1.0
    # The rehearsal set (--source-replay K): 5 rooms the default model was trained on (one of each type), with
    # rehearsal_frame_factor times the frames picked in each, so that those picked are 0.3 s apart along each walk
    # (as pre-training samples them).
    rehearsal_seeds: tuple[int, ...] = SOURCE_TRAIN_SEEDS[:5]
    rehearsal_frame_factor: int = 3
    rehearsal_frame_period_s: float = 0.1

    def __post_init__(self) -> None:
        for name in ("timeout_s", "status_period_s", "stop_timeout_s", "forgetting_frame_period_s",
                     "rehearsal_frame_period_s"):
            if not getattr(self, name) > 0:
                raise InputError(f"{LAUNCHER_SECTION}.{name} must be > 0, got {getattr(self, name)!r}")
        if self.deploy_wait_s < 0 or self.forgetting_frames < 1 or self.rehearsal_frame_factor < 1:
            raise InputError(f"{LAUNCHER_SECTION}: deploy_wait_s must be >= 0, forgetting_frames and "
                             "rehearsal_frame_factor >= 1")
        if not self.forgetting_seeds or not self.rehearsal_seeds:
            raise InputError(f"{LAUNCHER_SECTION}: forgetting_seeds and rehearsal_seeds must not be empty")

    @classmethod
    def from_file(cls, path: Path) -> LauncherParams:
        """The defaults, overridden by the graph_launcher section of the parameter file at `path` (if it has one)."""
        try:
            data = yaml.safe_load(Path(path).read_text()) or {}
        except (OSError, yaml.YAMLError) as exc:
            raise InputError(f"{path}: not a readable parameter file ({str(exc).splitlines()[0]})") from None
        section = (data.get(LAUNCHER_SECTION) or {}).get("ros__parameters") or {} if isinstance(data, dict) else {}
        known = {f.name: f for f in fields(cls)}
        if unknown := sorted(set(section) - set(known)):
            raise InputError(f"{path}: {LAUNCHER_SECTION} has no setting {', '.join(unknown)} "
                             f"(settings: {', '.join(known)})")
        values = {k: tuple(v) if isinstance(v, list) else v for k, v in section.items()}
        return cls(**values)

    def rehearsal_frames(self, picked: int) -> int:
        """Frames to simulate in each rehearsal room for `picked` frames picked evenly over all of them."""
        return -(-picked // len(self.rehearsal_seeds)) * self.rehearsal_frame_factor


@dataclass(frozen=True)
class GraphOptions:
    """`uda-ros graph`'s options (cli/graph.py); checked here, with the nodes' own rules, before anything runs."""

    bag: Path | None = None
    test_bag: Path | None = None
    rounds_every: int | None = None
    replay: int | None = None
    continual: str | None = None
    source_replay: int = 0
    record: Path | None = None
    record_compression: str | None = None
    config: Path = DEFAULT_CONFIG
    name: str | None = None
    out: Path | None = None
    timeout: float | None = None  # None: LauncherParams.timeout_s
    resume: bool = False
    quiet: bool = False
    foxglove: int | None = None  # the bridge's port
    pose_relay: bool = False
    nodes: str = "all"
    domain: str | None = None
    discovery: str | None = None
    peers: str | None = None
    params: tuple[str, ...] = ()  # NODE:PARAM:=VALUE
    strategies: tuple[str, ...] | None = None  # the trainer's (None: its parameter's)

    def __post_init__(self) -> None:
        if self.strategies is not None:
            AdaptConfig(strategies=self.strategies)  # InputError, one line, for an unknown strategy
        for spec in self.params:
            node, sep, rest = spec.partition(":")
            if not sep or ":=" not in rest:
                raise InputError(f"-p {spec}: expected NODE:PARAM:=VALUE")
            if node not in ALL_NODES:
                raise InputError(f"-p {spec}: no node {node} (nodes: {' '.join(ALL_NODES)})")
        if self.rounds_every is not None:
            try:  # the render node's own rules for what these set
                RoundConfig(mode="every_n_keyframes", every_n=self.rounds_every, continual=self.continual or "previous",
                            replay=self.replay if self.replay is not None else RoundConfig.replay)
            except ValueError as exc:
                raise InputError(f"--rounds-every {self.rounds_every}"
                                 + (f" --replay {self.replay}" if self.replay is not None else "")
                                 + (f" --continual {self.continual}" if self.continual else "") + f": {exc}") from None
        elif self.replay is not None or self.continual is not None:
            raise InputError("--replay and --continual need --rounds-every N")
        if self.source_replay < 0:
            raise InputError(f"--source-replay {self.source_replay}: expected a frame count >= 0")
        if self.record_compression is not None:
            if self.record_compression not in COMPRESSIONS:
                raise InputError(f"--record-compression {self.record_compression}: expected "
                                 f"{' or '.join(COMPRESSIONS)}")
            if self.record is None:
                raise InputError("--record-compression needs --record OUTBAG")
        if self.timeout is not None and not self.timeout > 0:
            raise InputError(f"--timeout {self.timeout:g}: expected seconds > 0")
        if self.domain is not None:
            ros_domain.parse_domain(self.domain)
        if self.discovery is not None and self.discovery not in ros_domain.DISCOVERY_RANGES:
            raise InputError(f"--discovery {self.discovery}: expected {', '.join(ros_domain.DISCOVERY_RANGES)}")


@dataclass
class Plan:
    """What one run starts: its nodes in start order, each one's arguments, the run directory, the environment."""

    nodes: list[str]
    run: Path
    env: dict[str, str]
    lock: ros_domain.DomainLock
    bag: Path | None
    args: dict[str, list[str]] = field(default_factory=dict)  # node -> its arguments

    def has(self, node: str) -> bool:
        return node in self.nodes


def select_nodes(opts: GraphOptions) -> tuple[list[str], list[str]]:
    """(the nodes these options start, in start order; those the player waits for)."""
    nodes = ["segmentation_node", "mapping_node", "render_node", "refine_node", "trainer_node"]
    if opts.record is not None:
        nodes.append(RECORDER)
    if opts.pose_relay:
        nodes.append("pose_relay_node")
    waited = list(nodes)  # every node of the graph, on this host or another (DDS discovery sees them all)
    if opts.foxglove is not None:
        nodes.append("foxglove_bridge_node")  # a viewer, not waited for: the graph runs the same without it
    nodes.append("bag_player_node")
    if opts.nodes == "trainer":
        nodes = ["trainer_node"]
    elif opts.nodes == "robot":
        nodes.remove("trainer_node")
    elif opts.nodes != "all":
        wanted = opts.nodes.split(",")
        for node in wanted:
            if node not in nodes:
                raise InputError(f"--nodes: {node} is not a node these options start ({' '.join(nodes)})")
        nodes = [n for n in nodes if n in wanted]
    if ("mapping_node" in nodes) != ("render_node" in nodes):
        raise InputError("--nodes: mapping_node and render_node run on one host (the render node reads the mapper's "
                         "map snapshot file; docs/ROBOT.md)")
    return nodes, waited


def ros_environment(opts: GraphOptions, base: Mapping[str, str]) -> dict[str, str]:
    """The nodes' environment: the options' domain, discovery and peers over `base`, checked for a graph over hosts."""
    env = dict(base)
    if opts.domain is not None:
        env["ROS_DOMAIN_ID"] = opts.domain
    if opts.discovery is not None:
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = opts.discovery
    if opts.peers is not None:
        env["ROS_STATIC_PEERS"] = opts.peers
    if opts.nodes != "all":
        if not env.get("ROS_DOMAIN_ID"):
            raise InputError(f"--nodes {opts.nodes}: the hosts must share a domain: give the same --domain ID on each")
        env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "SUBNET")
        if env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST" and not env.get("ROS_STATIC_PEERS"):
            raise InputError(f"--nodes {opts.nodes} with LOCALHOST discovery reaches no other host: use --discovery "
                             "SUBNET or --peers")
    env["PYTHONUNBUFFERED"] = "1"
    return env


def run_directory(opts: GraphOptions, has_player: bool) -> Path:
    """The run directory these options name (not made yet); InputError for a bag or run that cannot be used."""
    if has_player:
        if opts.bag is None:
            raise InputError("give the BAG to play (bag_player_node runs here)")
        for bag in (opts.bag, opts.test_bag):
            if bag is not None and not os.path.lexists(bag):
                raise InputError(f"{bag}: no such bag")
    else:
        if opts.bag is not None:
            raise InputError(f"{opts.bag}: the bag is played by bag_player_node, which --nodes {opts.nodes} does not "
                             "start")
        if opts.out is None and opts.name is None:
            raise InputError(f"--nodes {opts.nodes}: give --out RUNDIR or --name NAME (there is no bag to name the "
                             "run after)")
    if not opts.config.is_file():
        raise InputError(f"{opts.config}: no such parameter file")
    if opts.record is not None and os.path.lexists(opts.record):
        raise InputError(f"{opts.record}: already exists")
    name = opts.name or (opts.bag.name.removesuffix(".mcap") if opts.bag else "")
    run = Path(os.path.abspath(opts.out or RUNS / name))
    if run.exists() and outputs.entries(run) and not opts.resume:
        raise InputError(f"{run} already holds a run; choose another --name/--out or pass --resume")
    return run


def plan(opts: GraphOptions, policy: LauncherParams, base_env: Mapping[str, str],
         make_bags: Callable[[Path, Sequence[int], int, float], list[Path]]) -> Plan:
    """Everything a run starts, checked; takes its ROS domain, makes the run directory, its mark and the experiment's
    source-domain bags (make_bags(directory, seeds, frames, period) -> one bag per seed)."""
    nodes, waited = select_nodes(opts)
    env = ros_environment(opts, base_env)
    run = run_directory(opts, "bag_player_node" in nodes)
    lock = ros_domain.take_domain(env)
    bag = Path(os.path.abspath(opts.bag)) if opts.bag else None
    test_bag = Path(os.path.abspath(opts.test_bag)) if opts.test_bag else None
    (run / "logs").mkdir(parents=True, exist_ok=True)
    if not (run / outputs.RUN_MARKER).is_file():
        outputs.write_marker(run, outputs.RUN_MARKER, kind="run", command="uda-ros graph")
    p = Plan(nodes, run, env, lock, bag)
    params: dict[str, list[str]] = {n: [] for n in nodes}
    if opts.rounds_every is not None:
        params["render_node"] = ["mode:=every_n_keyframes", f"every_n:={opts.rounds_every}"]
        if opts.replay is not None:
            params["render_node"].append(f"replay:={opts.replay}")
        if opts.continual is not None:
            params["render_node"].append(f"continual:={opts.continual}")
        if p.has("trainer_node"):
            if test_bag is not None:
                params["trainer_node"].append(f"test_bag:={test_bag}")
            forgetting = make_bags(run / "source_test", policy.forgetting_seeds, policy.forgetting_frames,
                                   policy.forgetting_frame_period_s)
            params["trainer_node"].append(f"source_test_bags:=[{','.join(map(str, forgetting))}]")
    if opts.source_replay and p.has("trainer_node"):
        rehearsal = make_bags(run / "source_replay", policy.rehearsal_seeds,
                              policy.rehearsal_frames(opts.source_replay), policy.rehearsal_frame_period_s)
        params["trainer_node"][:0] = [f"source_replay:={opts.source_replay}",
                                      f"source_replay_bags:=[{','.join(map(str, rehearsal))}]"]
    if opts.strategies is not None and p.has("trainer_node"):
        params["trainer_node"].append(f"strategies:=[{','.join(opts.strategies)}]")
    if needs_instances((*node_parameter(opts, "trainer_node", "strategies", AdaptConfig.strategies),
                        node_parameter(opts, "trainer_node", "strategy", AdaptConfig.strategy))):
        # Y^IR3D: the refine node sends each keyframe's masks, the render node (beside the map) lifts them into 3D.
        for node, flag in (("refine_node", "instance_masks"), ("render_node", "instance_layer")):
            if p.has(node):
                params[node].append(f"{flag}:=true")
    for spec in opts.params:  # after the options' own, so that they win
        node, _, param = spec.partition(":")
        params.setdefault(node, []).append(param)
    for node in nodes:
        args = ["--ros-args", "--params-file", str(opts.config), "-p", f"run_dir:={run}"]
        args += [a for param in params.get(node, []) for a in ("-p", param)]
        if node == "bag_player_node":
            args += ["-p", f"bag:={bag}"] + (["-p", f"test_bag:={test_bag}"] if test_bag else [])
            args += ["-p", f"wait_for_nodes:=[{','.join(waited)}]"]
            if opts.pose_relay:  # the bag's body poses, for the relay
                args += ["-r", "/camera/pose:=/body/pose"]
        elif node == "pose_relay_node":
            args += ["-p", "input_topic:=/body/pose", "-p", "input_type:=pose_stamped"]
        elif node == RECORDER:
            args += ["-p", f"output:={opts.record}"]
            if opts.record_compression:
                args += ["-p", f"compression:={opts.record_compression}"]
        elif node == "foxglove_bridge_node":
            args += ["-p", f"port:={opts.foxglove}"]
        p.args[node] = args
    return p


def node_parameter(opts: GraphOptions, node: str, name: str, default: Any) -> Any:
    """A node's parameter as the run will set it: --strategies for the trainer's strategies, else the last -p for
    it, else the parameter file's, else `default` (a node on another host gets the same from the same options)."""
    if (node, name) == ("trainer_node", "strategies") and opts.strategies is not None:
        return opts.strategies
    for spec in reversed(opts.params):
        at, _, rest = spec.partition(":")
        key, _, value = rest.partition(":=")
        if (at, key) == (node, name):
            return yaml.safe_load(value)
    try:
        data = yaml.safe_load(Path(opts.config).read_text()) or {}
    except (OSError, yaml.YAMLError):
        return default  # run_directory() has said what is wrong with the file
    section = data.get(node, {}).get("ros__parameters", {}) if isinstance(data, dict) else {}
    return section.get(name, default) if isinstance(section, dict) else default


def sim_source_bags(directory: Path, seeds: Sequence[int], frames: int, period: float) -> list[Path]:
    """One source-domain bag DIRECTORY/seedN per seed (`uda-ros sim`, kept when current)."""
    bags = []
    for seed in seeds:
        out = directory / f"seed{seed}"
        # A process of its own: the simulator's renderer (open3d) stays out of the launcher that runs for hours.
        done = subprocess.run([sys.executable, "-m", "uda_ros.cli.main", "sim", "--domain", "source", "--seed",
                               str(seed), "--frames", str(frames), "--frame-period", str(period), "--out", str(out),
                               "--keep-current"], capture_output=True, text=True)
        if done.returncode != 0:
            why = (done.stderr.strip().splitlines() or ["no message"])[-1]
            raise InputError(f"could not write the source-domain frames {out} ({why})")
        bags.append(out)
    return bags


class Launcher:
    """The node processes of one run, its console and its end."""

    def __init__(self, opts: GraphOptions, policy: LauncherParams, p: Plan,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.opts, self.policy, self.plan, self.clock = opts, policy, p, clock
        self.procs: dict[str, subprocess.Popen] = {}
        self.t0 = clock()
        self.last_round: str | None = None

    def say(self, text: str, error: bool = False) -> None:
        print(f"{PREFIX} {text}", file=sys.stderr if error else sys.stdout, flush=True)

    def start(self) -> None:
        fds = (self.plan.lock.fd,) if self.plan.lock.fd is not None else ()
        for node in self.plan.nodes:
            with open(self.plan.run / "logs" / f"{node}.log", "ab") as log:
                # start_new_session: a Ctrl-C at the terminal reaches the launcher alone, which stops the nodes
                # in order (the recorder last).
                self.procs[node] = subprocess.Popen([sys.executable, "-m", f"uda_ros.nodes.{node}",
                                                     *self.plan.args[node]], stdout=log, stderr=subprocess.STDOUT,
                                                    env=self.plan.env, pass_fds=fds, start_new_session=True)
            if node == "foxglove_bridge_node":
                self.say(f"Foxglove: open ws://127.0.0.1:{self.opts.foxglove} with the layout "
                         f"{DEFAULT_CONFIG.with_name('foxglove_layout.json')}")

    def elapsed(self) -> int:
        return int(self.clock() - self.t0)

    def progress(self) -> dict[str, dict[str, Any]]:
        return progress.read_progress(self.plan.run)

    def status(self) -> None:
        """The nodes' counters as one line; a finished round's line once."""
        state = self.progress()
        self.say(f"{self.elapsed()} s: {progress.status_line(state)}")
        self.round_once(state)

    def round_once(self, state: dict[str, dict[str, Any]]) -> bool:
        line = progress.round_line(state)
        if line is None or line == self.last_round:
            return False
        self.say(line)
        self.last_round = line
        return True

    def dead(self) -> list[str]:
        return [n for n, proc in self.procs.items() if proc.poll() is not None]

    def wait_for_end(self) -> int:
        """0 once the run is over, 1 when it failed, a node died or the timeout passed."""
        run, trainer = self.plan.run, self.plan.has("trainer_node")
        timeout = self.opts.timeout or self.policy.timeout_s
        t_end, t_status = self.clock() + timeout, self.clock() + self.policy.status_period_s
        while True:
            if not self.opts.quiet and self.clock() >= t_status:
                self.status()
                t_status = self.clock() + self.policy.status_period_s
            if trainer:
                if (run / "report.json").is_file() and (run / "report.md").is_file():
                    return 0
                if (run / "failed.json").is_file():
                    self.say(f"the final round failed: {(run / 'failed.json').read_text().strip()}", error=True)
                    return 1
            elif self.plan.has("render_node"):  # the trainer runs on another host: its state as the render node heard it
                final = progress.final_state(self.progress())
                if final == "done":
                    self.say("the trainer finished the final round"
                             + ("; the segmentation node runs its model" if self.plan.has("segmentation_node") else ""))
                    return 0
                if final == "failed":
                    self.say("the final round failed on the trainer's host", error=True)
                    return 1
            if dead := self.dead():
                self.say(f"node(s) died: {' '.join(dead)} (see {run / 'logs'}/)", error=True)
                return 1
            if self.clock() >= t_end:
                self.say(f"no {'report' if trainer else 'end of the final round'} after {timeout:g} s", error=True)
                return 1
            time.sleep(1.0 if trainer else 2.0)

    def wait_deployed(self) -> None:
        """The last model's bytes go out after the report: the trainer stays until the segmentation node, on this host
        or another, runs it (its latched chunks go with it), or for deploy_wait_s."""
        t_deployed = self.clock() + self.policy.deploy_wait_s
        trainer = self.procs["trainer_node"]
        while not progress.deployed(self.progress()) and self.clock() < t_deployed and trainer.poll() is None:
            time.sleep(1.0)
        if not progress.deployed(self.progress()):
            self.say(f"warning: no segmentation node reported the last model within {self.policy.deploy_wait_s:g} s",
                     error=True)

    def closing_round_line(self) -> None:
        """The final round's line: the trainer reports "done" a moment after it wrote the report."""
        for _ in range(10):
            if self.round_once(self.progress()):
                return
            time.sleep(0.5)

    def stop_nodes(self, nodes: list[str]) -> int:
        """SIGINT to `nodes`, then up to stop_timeout_s, then SIGKILL; 1 when one exited non-zero or was killed."""
        status = 0
        for node in nodes:
            if self.procs[node].poll() is None:
                self.procs[node].send_signal(signal.SIGINT)
        deadline = self.clock() + self.policy.stop_timeout_s
        for node in nodes:
            proc = self.procs[node]
            try:
                proc.wait(max(0.0, deadline - self.clock()))
            except subprocess.TimeoutExpired:
                self.say(f"{node} did not stop after SIGINT: killed", error=True)
                proc.kill()
                proc.wait()
                status = 1
                continue
            if proc.returncode != 0:
                self.say(f"{node} exited with an error (see {self.plan.run / 'logs' / (node + '.log')})", error=True)
                status = 1
        return status

    def stop_all(self) -> int:
        """The recorder last: what the others sent before they stopped is still taken off the wire and written."""
        others = [n for n in self.procs if n != RECORDER]
        status = self.stop_nodes(others)
        if RECORDER in self.procs:
            status |= self.stop_nodes([RECORDER])
        return status

    def run(self) -> int:
        env, opts = self.plan.env, self.opts
        peers = f", peers {env['ROS_STATIC_PEERS']}" if env.get("ROS_STATIC_PEERS") else ""
        self.say(f"{self.plan.bag or 'no bag'} -> {self.plan.run} (ROS_DOMAIN_ID="
                 f"{env['ROS_DOMAIN_ID']}, {env['ROS_AUTOMATIC_DISCOVERY_RANGE']}{peers}); logs in "
                 f"{self.plan.run / 'logs'}")
        if opts.nodes != "all":
            self.say(f"nodes on this host: {' '.join(self.plan.nodes)}")
        try:
            self.start()
            result = self.wait_for_end()
            report = self.plan.run / "report.json"
            if self.plan.has("trainer_node") and report.is_file():
                self.wait_deployed()
            if not opts.quiet and report.is_file():
                self.closing_round_line()
        except KeyboardInterrupt:
            self.say("interrupted", error=True)
            self.stop_all()
            return 1
        if not opts.quiet:
            self.status()
        result |= self.stop_all()
        if report.is_file():
            self.say(f"report: {report}")
            data = json.loads(report.read_text())
            print(json.dumps({k: data[k] for k in ("pseudo_labels", "adapted") if k in data}, indent=2), flush=True)
        if opts.record is not None and not Path(opts.record).is_dir():
            self.say(f"recording {opts.record} was not written", error=True)
            result = 1
        return result


def launch(opts: GraphOptions, environ: Mapping[str, str] | None = None) -> int:
    """Run the graph as `opts` say; the exit status (InputError before any node starts). SIGINT, and SIGTERM as
    `uda-ros` turns it into one, stop the nodes in order and end with 1."""
    policy = LauncherParams.from_file(opts.config) if opts.config.is_file() else LauncherParams()
    p = plan(opts, policy, os.environ if environ is None else environ, sim_source_bags)
    if p.lock.warning:
        print(f"uda-ros graph: warning: {p.lock.warning}", file=sys.stderr)
    for name in ("report.json", "report.md", "failed.json"):
        (p.run / name).unlink(missing_ok=True)
    shutil.rmtree(p.run / progress.STATUS_DIR, ignore_errors=True)
    try:
        return Launcher(opts, policy, p).run()
    finally:
        if p.lock.fd is not None:
            os.close(p.lock.fd)
