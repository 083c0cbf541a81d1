"""`uda-ros scannet2bag`: convert a ScanNet scene into a sensor bag (docs/CONTRACT.md section 3).

    uda-ros scannet2bag --sens X.sens --labels X_2d-label-filt.zip --label-map scannetv2-labels.combined.tsv
                        --out BAGDIR [--size 320x240] [--every N] [--keep-current]
    uda-ros scannet2bag --scannet-dir EXPORTED_SCENE_DIR [--label-map TSV] --out BAGDIR [--size 320x240]
                        [--every N] [--keep-current]
"""

from __future__ import annotations

import argparse

from uda_ros.cli.argtypes import parse_size, positive_int
from uda_ros.errors import InputError
from uda_ros.io.scannet_convert import ConvertOptions, convert_exported, convert_sens

HELP = "convert a ScanNet scene (.sens + 2D labels, or an exported scene folder) into a sensor bag"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--sens", metavar="X.sens", help="ScanNet .sens recording (version 4)")
    source.add_argument(
        "--scannet-dir",
        metavar="DIR",
        help="scene exported by ScanNet's reader.py: color/, depth/, pose/, intrinsic/, label-filt/",
    )
    parser.add_argument("--labels", metavar="ZIP", help="<scene>_2d-label-filt.zip with raw ScanNet ids (with --sens)")
    parser.add_argument(
        "--label-map", metavar="TSV",
        help="scannetv2-labels.combined.tsv mapping raw ids to NYU40; with --scannet-dir, label-filt/ then "
        "holds raw ids (without it, label-filt/ is read as NYU40 ids)",
    )
    parser.add_argument(
        "--out", required=True, metavar="BAGDIR",
        help="rosbag2 directory to write; an existing one is replaced only when this project wrote it",
    )
    parser.add_argument("--force", action="store_true",
                        help="replace what is at --out even when this project did not write it")
    parser.add_argument(
        "--size", type=parse_size, default=(320, 240), metavar="WxH", help="output image size (default 320x240)"
    )
    parser.add_argument(
        "--every", type=positive_int, default=1, metavar="N",
        help="keep every N-th frame (ScanNet records at 30 Hz; default 1: all), recorded in the bag's metadata",
    )
    parser.add_argument(
        "--keep-current", action="store_true",
        help="keep a bag already converted from the same, unchanged source files with the same --size and "
        "--every (its scannet2bag.json); convert otherwise",
    )


def run(args: argparse.Namespace) -> int:
    options = ConvertOptions(size=args.size, every=args.every, keep_current=args.keep_current, force=args.force)
    if args.sens is not None:
        stats = convert_sens(args.sens, args.out, labels_zip=args.labels, label_map=args.label_map, options=options)
    else:
        if args.labels is not None:
            raise InputError("--labels is for --sens; an exported scene keeps its labels in label-filt/")
        stats = convert_exported(args.scannet_dir, args.out, label_map=args.label_map, options=options)
    kept = ", kept: converted before from the same sources" if stats.kept else ""
    print(f"{args.out}: {stats.frames} frames ({stats.frames_with_pose} with a pose), {args.size[0]}x{args.size[1]}, "
          f"every {args.every}{kept}")
    return 0
