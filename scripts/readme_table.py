"""Rewrites one of README.md's adapted-model tables (between <!-- NAME:start --> and <!-- NAME:end -->) from
the run reports under a directory, so the README never carries a figure typed by hand.

    .venv/bin/python scripts/readme_table.py docs/results/evaluation/same_5cm                 # <!-- rooms:... -->
    .venv/bin/python scripts/readme_table.py docs/results/evaluation/cross_5cm --marker cross --paper ""

Every target_seed*/report.json below the directory is one run (a room and a training seed). Cells are mean ±
standard error (over a room's training seeds; over rooms and seeds in the average), bold only where the lead
over the runner-up exceeds the standard error of their paired difference (uda_ros/eval/table.py). Runs of
different configurations are refused (one line, exit 2) unless --allow-mixed.
--paper: the paper's IR_GI margin over MC for this protocol, quoted beside ours ("" for none).
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

import numpy as np

from uda_ros.errors import InputError
from uda_ros.eval.table import by_scene, check_mixed, leader, load_runs, mean_se, provenance_summary, section_matrix

ROOT = Path(__file__).resolve().parents[1]
STRATEGIES = ["pt", "mc", "ir_g", "ir_i", "ir_gi"]
ROOMS_IN_EVALUATION = 10


def _line(name: str, units: np.ndarray, digits: int) -> str:
    mean, se = mean_se(units)
    best = leader(units)
    cells = [f"{m:.{digits}f}" + (f" ± {s:.{digits}f}" if np.isfinite(s) else "")
             for m, s in zip(mean, se, strict=True)]
    return f"| {name} | " + " | ".join(f"**{c}**" if i == best else c for i, c in enumerate(cells)) + " |"


def block(table_dir: Path, paper: str = "+6.7 %", allow_mixed: bool = False) -> str:
    runs = load_runs(sorted(table_dir.glob("**/target_seed*/report.json")))
    if not runs:
        raise InputError(f"{table_dir}: no target_seed*/report.json below it")
    mixed = check_mixed(runs, allow_mixed)
    scenes = by_scene(runs)
    _, values = section_matrix(runs, "adapted", STRATEGIES)
    n, seeds = len(scenes), sorted({sd for r in runs for sd in r.seeds if sd is not None})
    share = "all ten rooms" if n == ROOMS_IN_EVALUATION else f"{n} of {ROOMS_IN_EVALUATION} rooms"
    lines = ["| room | PT | MC | IR_G | IR_I | IR_GI |", "|---|---:|---:|---:|---:|---:|"]
    lines += [_line(f"room {name.removeprefix('target_seed')}", section_matrix(rs, "adapted", STRATEGIES)[1], 1)
              for name, rs in scenes.items()]
    lines.append(_line(f"**average, {share}**", values, 2))
    mean = values.mean(axis=0)
    pt, mc = mean[0], mean[1]
    rel = {s: 100 * (mean[i] / mc - 1) for i, s in enumerate(STRATEGIES)}
    above = {s: int((values[:, i] > values[:, 1]).sum()) for i, s in enumerate(STRATEGIES)}
    quoted = f" (the paper: {paper})" if paper else ""
    k = len(runs)
    seed_text = (f"training seed{'s' * (len(seeds) != 1)} {', '.join(map(str, seeds))}" if seeds
                 else "no recorded training seed")
    lines += ["", f"Over {share} and {seed_text}, IR_GI is {rel['ir_gi']:+.1f} % against MC{quoted} and "
              f"{100 * (mean[4] / pt - 1):+.1f} % against PT, above MC in {above['ir_gi']} of {k} runs; "
              f"IR_I {rel['ir_i']:+.1f} % ({above['ir_i']} of {k}), "
              f"IR_G {rel['ir_g']:+.1f} % ({above['ir_g']} of {k}). "
              f"MC is {100 * (mc / pt - 1):+.1f} % against PT. Cells: mean ± standard error; bold only where the lead "
              "over the runner-up exceeds the standard error of their paired difference.", "",
              provenance_summary(runs).strip()]
    if mixed:
        lines += ["", mixed.strip()]
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("table_dir", type=Path)
    ap.add_argument("--marker", default="rooms")
    ap.add_argument("--paper", default="+6.7 %")
    ap.add_argument("--allow-mixed", action="store_true", help="average runs of different configurations, listing "
                    "the settings that differ")
    args = ap.parse_args(argv)
    readme = ROOT / "README.md"
    text = readme.read_text()
    pattern = rf"(<!-- {re.escape(args.marker)}:start -->\n).*?(\n<!-- {re.escape(args.marker)}:end -->)"
    if not re.search(pattern, text, flags=re.S):
        print(f"readme_table: README.md has no <!-- {args.marker}:start --> ... <!-- {args.marker}:end --> block",
              file=sys.stderr)
        return 2
    try:
        table = block(args.table_dir, args.paper, args.allow_mixed)
    except InputError as exc:
        print(f"readme_table: error: {exc}", file=sys.stderr)
        return 2
    readme.write_text(re.sub(pattern, lambda m: m.group(1) + table + m.group(2), text, count=1, flags=re.S))
    print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
