"""uda-ros table: aggregate adapt runs into the paper's Tables I-III layout."""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "aggregate RUNDIR/report.json of several runs into per-scene tables (Markdown + plots)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("runs", type=Path, nargs="+", help="run directories written by `uda-ros adapt`")
    p.add_argument("--out", type=Path, help="also write table.md and grouped-bar plots here")


def run(args: argparse.Namespace) -> int:
    from uda_ros.eval.table import load_runs, write_table

    print(write_table(load_runs(args.runs), args.out))
    return 0
