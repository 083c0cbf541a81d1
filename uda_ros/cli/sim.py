"""`uda-ros sim`: write a simulated ScanNet-like scan as a sensor bag (docs/CONTRACT.md section 3).

    uda-ros sim --domain {source,target} --seed N [--rooms K] [--frames N] [--sequences N] --out BAGDIR
                [--frame-period S] [--pose-noise METRES DEGREES] [--pose-dropout F] [--scannet-layout] [--size WxH]
                [--keep-current]

With --sequences N > 1 the bags are BAGDIR/seq0 .. BAGDIR/seq{N-1} (other walks through the same
room); otherwise BAGDIR is the bag. With --rooms K > 1 one walk goes through a building of K rooms
(its sim.json says which frames are in which room). docs/SIM.md describes the scenes, buildings and
the two domains.
"""

from __future__ import annotations

import argparse

from uda_ros.cli.argtypes import fraction, non_negative, non_negative_int, parse_size, positive, positive_int
from uda_ros.sim.config import SimConfig

HELP = "write a simulated RGB-D scan of a procedural room (source or target style) as a sensor bag"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--domain", required=True, choices=("source", "target"),
                        help="visual style: source (pre-training) or target (adaptation)")
    parser.add_argument("--seed", required=True, type=non_negative_int, metavar="N",
                        help="room seed; room type = seed %% 5 (bedroom, living room, kitchen, bathroom, office)")
    parser.add_argument("--rooms", type=positive_int, default=1, metavar="K",
                        help="rooms of a building walked through one after another, joined by doorways; room 0 is "
                        "the room of --seed (default 1: that room alone)")
    parser.add_argument("--frames", type=positive_int, default=300, metavar="N",
                        help="frames per sequence, --frame-period apart; about N / K in each room (default 300)")
    parser.add_argument("--frame-period", type=positive, default=0.1, metavar="S",
                        help="seconds between frames along the walk (default 0.1, about every 3rd frame of a 30 Hz "
                        "scan); longer covers more of a room with the same frames")
    parser.add_argument("--sequences", type=positive_int, default=1, metavar="N",
                        help="walks through the same room or building; > 1 writes BAGDIR/seq0 .. seq{N-1} (default 1)")
    parser.add_argument("--out", required=True, metavar="BAGDIR",
                        help="rosbag2 directory to write; an existing one is replaced only when this project wrote it")
    parser.add_argument("--force", action="store_true",
                        help="replace what is at --out even when this project did not write it")
    parser.add_argument("--pose-noise", type=non_negative, nargs=2, default=(0.0, 0.0), metavar=("METRES", "DEGREES"),
                        help="std of per-frame Gaussian noise on the published poses (default 0 0)")
    parser.add_argument("--pose-dropout", type=fraction, default=0.0, metavar="F",
                        help="fraction of frames published without a pose (default 0)")
    parser.add_argument("--scannet-layout", action="store_true",
                        help="also write the frames in ScanNet's exported layout (color/ depth/ pose/ intrinsic/ "
                        "label-filt/) inside each bag directory")
    parser.add_argument("--size", type=parse_size, default=(320, 240), metavar="WxH",
                        help="image size (default 320x240; intrinsics scale with it)")
    parser.add_argument("--keep-current", action="store_true",
                        help="keep a bag that this simulator version already wrote with the same settings "
                        "(its sim.json); write it otherwise")


def run(args: argparse.Namespace) -> int:
    from uda_ros.sim.generate import write_sim_bag  # here: the renderer loads open3d, which --help does without

    cfg = SimConfig(
        domain=args.domain, seed=args.seed, frames=args.frames, rooms=args.rooms, width=args.size[0],
        height=args.size[1], pose_noise_m=args.pose_noise[0], pose_noise_deg=args.pose_noise[1],
        pose_dropout=args.pose_dropout, frame_period_s=args.frame_period,
    )
    paths = write_sim_bag(cfg, args.out, sequences=args.sequences, scannet_layout=args.scannet_layout, progress=True,
                          keep_current=args.keep_current, force=args.force)
    building = f", {cfg.rooms} rooms" if cfg.rooms > 1 else ""
    for path in paths:
        print(f"{path}: {cfg.frames} frames, {cfg.width}x{cfg.height}, {cfg.domain} seed {cfg.seed}{building}")
    return 0
