"""uda-ros table: aggregate adapt runs into the paper's Tables I-III layout."""

from __future__ import annotations

import argparse
from pathlib import Path

from uda_ros.errors import InputError
from uda_ros.eval.table import SECTIONS, check_table_out, load_runs, write_table

HELP = "aggregate RUNDIR/report.json of several runs into per-scene tables (Markdown + plots)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("runs", type=Path, nargs="+", help="run directories written by `uda-ros adapt`")
    p.add_argument("--out", type=Path,
                   help="also write table.md and grouped-bar plots into this directory (one that holds a table.md, "
                   "or a new or empty one; other files in it are left alone)")
    p.add_argument("--force", action="store_true",
                   help="write into --out even when it is not a table directory of this project")
    p.add_argument("--sections", default="pseudo_labels,adapted",
                   help="comma list of the tables to make: pseudo_labels (adapt frames), adapted (test frames)")
    p.add_argument("--allow-mixed", action="store_true",
                   help="average runs of different configurations (code, settings; the training seed aside) and "
                        "list the settings that differ; by default such runs are refused")


def run(args: argparse.Namespace) -> int:
    sections = tuple(s.strip() for s in args.sections.split(",") if s.strip())
    if not sections or (bad := [s for s in sections if s not in SECTIONS]):
        raise InputError(f"--sections: {','.join(bad) if sections else 'empty'}; choose from {', '.join(SECTIONS)}")
    if args.out is not None:
        check_table_out(args.out, args.runs, force=args.force)
    print(write_table(load_runs(args.runs), args.out, force=args.force, allow_mixed=args.allow_mixed,
                      sections=sections))
    return 0
