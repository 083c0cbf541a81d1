"""One Markdown table comparing run groups that differ in one setting (e.g. the fine-tuning loss), room by
room, from their report.json files: adapted mIoU per strategy and group, the average, and each
group's margin over the first group run by run.

    .venv/bin/python scripts/ablation_table.py --group ce=runs/tables/cross_5cm \\
        --group softmax_ce=runs/tables/cross_5cm_softmax_ce --strategies pt,mc,ir_gi
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from uda_ros.errors import InputError
from uda_ros.eval import provenance
from uda_ros.eval.table import UNKNOWN, check_mixed, configuration, load_runs, provenance_summary


def load(group_dir: Path) -> tuple[dict[str, dict[str, float]], str, dict]:
    """{room: adapted mIoU per strategy} of the target_seed* runs under group_dir, their provenance summary and
    their configuration ({} when unknown); a group of runs of several configurations is refused (InputError)."""
    runs = load_runs(sorted(group_dir.glob("target_seed*/report.json")))
    check_mixed(runs)
    key = configuration(runs[0].report)
    return ({r.name.removeprefix("target_seed"): r.report["adapted"] for r in runs}, provenance_summary(runs),
            {} if key == UNKNOWN else json.loads(key))


def table(groups: dict[str, dict[str, dict[str, float]]], strategies: list[str]) -> str:
    names = list(groups)
    rooms = sorted(set.intersection(*(set(g) for g in groups.values())))
    # pt does not depend on how fine-tuning runs: one column, from the first group
    columns = [("pt", names[0])] if "pt" in strategies else []
    columns += [(s, g) for s in strategies if s != "pt" for g in names]
    values = np.array([[groups[g][r][s] for s, g in columns] for r in rooms])
    head = "| room | " + " | ".join(s.upper() if s == "pt" else f"{s.upper()} {g}" for s, g in columns) + " |"
    lines = [head, "|---|" + "---:|" * len(columns)]
    lines += [f"| {r} | " + " | ".join(f"{v:.2f}" for v in row) + " |" for r, row in zip(rooms, values, strict=True)]
    lines.append(f"| **average, {len(rooms)} rooms** | " + " | ".join(f"{v:.2f}" for v in values.mean(0)) + " |")
    lines.append("")
    for s in [s for s in strategies if s != "pt"]:
        base = values[:, columns.index((s, names[0]))]
        for g in names[1:]:
            d = values[:, columns.index((s, g))] - base
            sem = d.std(ddof=1) / np.sqrt(len(d)) if len(d) > 1 else float("nan")
            lines.append(f"- {s.upper()}: {g} minus {names[0]} {d.mean():+.2f} ± {sem:.2f} points "
                         f"(mean ± standard error over rooms), above in {int((d > 0).sum())} of {len(d)} rooms")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--group", action="append", required=True, metavar="NAME=DIR",
                   help="a run group: NAME=DIR with DIR/target_seed*/report.json (the first is the baseline)")
    p.add_argument("--strategies", default="pt,mc,ir_gi")
    args = p.parse_args(argv)
    groups, held, configs = {}, {}, {}
    for spec in args.group:
        name, _, folder = spec.partition("=")
        if not folder or not list(Path(folder).glob("target_seed*/report.json")):
            print(f"ablation_table: --group {spec}: no target_seed*/report.json under {folder!r}", file=sys.stderr)
            return 2
        try:
            groups[name], held[name], configs[name] = load(Path(folder))
        except InputError as exc:
            print(f"ablation_table: error: {exc}", file=sys.stderr)
            return 2
    print(table(groups, [s for s in args.strategies.split(",") if s]))
    print("")
    for name, summary in held.items():
        print(f"- {name}: {summary.strip()}")
    # What sets the groups apart, as their provenance records it (nothing for reports without provenance).
    for key, values in provenance.differences(configs).items():
        print(f"- the groups differ in {key}: " + "; ".join(f"{n} {v}" for n, v in values.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
