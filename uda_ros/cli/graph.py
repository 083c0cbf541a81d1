"""`uda-ros graph`: run the node graph on a bag until the adaptation round(s) are done (uda_ros/graph/launcher.py).

    uda-ros graph BAG [--test-bag BAG2] [--strategies LIST] [--rounds-every N [--replay M] [--continual previous|cumulative]]
                      [--source-replay K] [--record OUTBAG [--record-compression zstd]] [--config FILE]
                      [--name NAME] [--out RUNDIR] [--timeout SECONDS] [--resume] [--quiet] [--foxglove [PORT]]
                      [--pose-relay] [--nodes all|trainer|robot|NODE,...] [--domain ID] [--discovery RANGE]
                      [--peers ADDRESSES] [-p NODE:PARAM:=VALUE ...]

Leaves RUNDIR/report.json + report.md as `uda-ros adapt` does; every node its own process, its log in RUNDIR/logs.
Every 10 s a status line from the nodes' own counters (RUNDIR/status), and a line per finished round; --quiet:
none. DDS traffic stays on this host in a private domain unless ROS_DOMAIN_ID / ROS_AUTOMATIC_DISCOVERY_RANGE
are set. Exit status: 0 when the run ended and every node ran and stopped cleanly; 1 when a node died, the
timeout passed or a node had to be killed; 2 for bad usage. scripts/run_graph.sh runs this.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from uda_ros.cli.argtypes import non_negative_int, positive, positive_int, strategy_list
from uda_ros.errors import InputError
from uda_ros.graph.launcher import DEFAULT_CONFIG, GraphOptions, LauncherParams, launch
from uda_ros.graph.rounds import CONTINUAL_MODES
from uda_ros.io.bag_writer import COMPRESSIONS

HELP = "run the ROS 2 node graph on a bag (every node its own process) and write RUNDIR/report.json"
FOXGLOVE_PORT = 8765  # the bridge node's default port (config/uda_ros.yaml foxglove_bridge_node)


class _Foxglove(argparse.Action):
    """--foxglove [PORT]: PORT only when the next word is a number, so that `--foxglove BAG` still names the bag."""

    def __call__(self, parser, namespace, value, option_string=None) -> None:
        if value is None or value.isdigit():
            namespace.foxglove = FOXGLOVE_PORT if value is None else int(value)
            return
        namespace.foxglove = FOXGLOVE_PORT
        namespace.foxglove_bag = value


def add_arguments(p: argparse.ArgumentParser) -> None:
    d = LauncherParams()
    p.add_argument("bag", type=Path, nargs="?", help="contract bag to play (needed where bag_player_node runs)")
    p.add_argument("--test-bag", type=Path, metavar="BAG2",
                   help="cross-sequence protocol: all of BAG adapts, BAG2 is the test set, as `uda-ros adapt`")
    p.add_argument("--rounds-every", type=positive_int, metavar="N",
                   help="a round every N keyframes while mapping (and the final one), continual: each fine-tunes the "
                   "round before's models on its new keyframes plus a replay memory; every round's models are scored "
                   "on BAG2 and on the forgetting set (held-out source rooms; config/uda_ros.yaml graph_launcher)")
    p.add_argument("--strategies", type=strategy_list, metavar="LIST",
                   help="strategies the trainer fine-tunes and reports, comma list (default: trainer_node's "
                   "strategies); with ir_3d or ir_g3d the refine and render nodes also make Y^IR3D")
    p.add_argument("--replay", type=non_negative_int, metavar="M",
                   help="with --rounds-every: earlier keyframes replayed per round, balanced over the rooms "
                   "(default: render_node's replay; 0: none)")
    p.add_argument("--continual", choices=CONTINUAL_MODES,
                   help="with --rounds-every: previous (each round from the round before's models) or cumulative "
                   "(each from the source model on every keyframe)")
    p.add_argument("--source-replay", type=non_negative_int, default=0, metavar="K",
                   help="every round also fine-tunes on K labelled source-domain frames, picked evenly from the "
                   "rehearsal rooms (config/uda_ros.yaml graph_launcher; written into RUNDIR/source_replay)")
    p.add_argument("--record", type=Path, metavar="OUTBAG", help="record the graph's topics into this new bag")
    p.add_argument("--record-compression", choices=COMPRESSIONS,
                   help="the recording's MCAP chunks compressed (zstd: Foxglove, rosbags and the mcap reader open it)")
    p.add_argument("--config", type=Path, default=DEFAULT_CONFIG, metavar="FILE",
                   help="parameter file of the nodes and of the launcher (default config/uda_ros.yaml)")
    p.add_argument("--name", help="run name: RUNDIR defaults to runs/NAME (default: the bag's name)")
    p.add_argument("--out", type=Path, metavar="RUNDIR",
                   help="run directory; it must not hold a run unless --resume is given")
    p.add_argument("--timeout", type=positive, metavar="SECONDS",
                   help=f"give up (exit 1) after this long (default {d.timeout_s:g})")
    p.add_argument("--resume", action="store_true", help="go on with the run in RUNDIR (restarted nodes resume)")
    p.add_argument("--quiet", action="store_true", help="no status lines")
    p.add_argument("--foxglove", action=_Foxglove, nargs="?", metavar="PORT",
                   help=f"also serve the graph to Foxglove on ws://127.0.0.1:PORT (default {FOXGLOVE_PORT}; layout "
                   "config/foxglove_layout.json)")
    p.add_argument("--pose-relay", action="store_true",
                   help="the bag's poses are of the robot's body: played on /body/pose, pose_relay_node makes "
                   "/camera/pose (its extrinsic: the pose_relay_node section of the parameter file, or -p)")
    p.add_argument("--nodes", default="all", metavar="all|trainer|robot|NODE,...",
                   help="only these nodes, for a graph over two hosts with no shared filesystem (docs/ROBOT.md): "
                   "trainer on the GPU workstation, robot (every other node, the player with BAG included) on the "
                   "robot, each with its own RUNDIR; mapping_node and render_node always run on one host")
    p.add_argument("--domain", metavar="ID", help="ROS_DOMAIN_ID of the nodes (0..232); the same on every host")
    p.add_argument("--discovery", metavar="RANGE",
                   help="ROS_AUTOMATIC_DISCOVERY_RANGE: LOCALHOST, SUBNET or SYSTEM_DEFAULT (--nodes other than all: "
                   "SUBNET unless told otherwise)")
    p.add_argument("--peers", metavar="ADDR;ADDR", help="ROS_STATIC_PEERS of the nodes")
    p.add_argument("-p", dest="params", action="append", default=[], metavar="NODE:PARAM:=VALUE",
                   help="one node's parameter, e.g. -p trainer_node:epochs:=1 (after the options' own, so it wins)")
    p.set_defaults(foxglove=None, foxglove_bag=None)


def options(args: argparse.Namespace) -> GraphOptions:
    bag = args.bag
    if args.foxglove_bag is not None:
        if bag is not None:
            raise InputError(f"one BAG only (got {bag} and {args.foxglove_bag})")
        bag = Path(args.foxglove_bag)
    return GraphOptions(bag=bag, test_bag=args.test_bag, rounds_every=args.rounds_every, replay=args.replay,
                        continual=args.continual, source_replay=args.source_replay, record=args.record,
                        record_compression=args.record_compression, config=args.config, name=args.name,
                        out=args.out, timeout=args.timeout, resume=args.resume, quiet=args.quiet,
                        foxglove=args.foxglove, pose_relay=args.pose_relay, nodes=args.nodes, domain=args.domain,
                        discovery=args.discovery, peers=args.peers, params=tuple(args.params),
                        strategies=args.strategies)


def run(args: argparse.Namespace) -> int:
    return launch(options(args))
