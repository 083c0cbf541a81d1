#!/usr/bin/env python3
"""The building evaluation's table (scripts/building_eval.sh): RUNS/<run>/report.json -> OUT/README.md.

    .venv/bin/python scripts/building_table.py runs/building/200 --out docs/results/building/200 [--command TEXT]
    .venv/bin/python scripts/building_table.py RUNS_400 RUNS_401 RUNS_402 --out OUT [--allow-mixed]

With several RUNS (one a building), OUT/README.md is their summary instead: per run, each strategy's mIoU
on the second walk as mean ± standard error over the buildings, bold only where the lead over the
runner-up exceeds the standard error of their paired difference; runs of one name with different
configurations are refused (one line, exit 2) unless --allow-mixed.

One row per run after its last round (every room seen by then, so "seen" is the whole second walk):
mIoU per strategy on the test walk and on the source-domain frames, the continual runs' IR_GI against
the offline one-shot run's, and each graph run's rounds (the table of report.md and rounds.png).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

import numpy as np

from uda_ros.errors import InputError
from uda_ros.eval.report import rounds_table, write_text
from uda_ros.eval.table import RunRow, check_mixed, leader, mean_se, provenance_summary

RUNS = {"previous": "continual (round before's models + replay memory)", "replay0": "continual, no replay memory",
        "every_round": "continual, every round's model deployed (self-training loop)",
        # deploy true/false before deploy final became the default (docs/results/building): previous was every_round
        "no_deploy": "continual, the robot keeps the source model",
        "cumulative": "cumulative (source model, every keyframe so far)", "offline": "offline, once at the end"}
GRAPH_RUNS = [name for name in RUNS if name != "offline"]


def fmt(value: float | None) -> str:
    return "" if value is None else f"{value:.1f}"


def shown(path: str | None) -> str:
    """A bag path from bags/ on (the runs are made in checkouts at other places)."""
    parts = Path(path).parts if path else ()
    return str(Path(*parts[parts.index("bags"):])) if "bags" in parts else (path or "")


def load(runs: Path) -> dict[str, dict]:
    return {name: json.loads((runs / name / "report.json").read_text())
            for name in RUNS if (runs / name / "report.json").is_file()}


def summary(buildings: dict[Path, dict[str, dict]], allow_mixed: bool) -> list[str]:
    """The runs every building has, mean ± standard error over the buildings (module doc)."""
    names = [n for n in RUNS if all(n in reports for reports in buildings.values())]
    strategies = list(dict.fromkeys(s for reports in buildings.values() for n in names for s in reports[n]["adapted"]))
    lines = [f"# Continual adaptation over {len(buildings)} buildings", "",
             "mIoU % on the second walk after the last round: mean ± standard error over the buildings "
             f"({', '.join(p.name for p in buildings)}); bold only where the lead over the runner-up exceeds the "
             "standard error of their paired difference.", "",
             "| run | " + " | ".join(s.upper() for s in strategies) + " |", "|---|" + "---:|" * len(strategies)]
    notes = []
    for name in names:
        rows = [RunRow(path.name, reports[name], path / name) for path, reports in buildings.items()]
        if mixed := check_mixed(rows, allow_mixed):
            notes += [f"{RUNS[name]}: {mixed.strip()}"]
        units = np.array([[r.report["adapted"].get(s, np.nan) for s in strategies] for r in rows])
        mean, se = mean_se(units)
        best = leader(units)
        cells = [f"{m:.1f}" + (f" ± {e:.1f}" if np.isfinite(e) else "") if np.isfinite(m) else "–"
                 for m, e in zip(mean, se, strict=True)]
        lines.append(f"| {RUNS[name]} | " + " | ".join(f"**{c}**" if i == best else c for i, c in enumerate(cells))
                     + " |")
    every = [RunRow(f"{path.name}/{n}", r, path / n) for path, reports in buildings.items() for n, r in reports.items()]
    return [*lines, "", provenance_summary(every).strip(), "", *notes,
            *(f"- [{p.name}]({p.name}/README.md)" for p in buildings)]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", type=Path, nargs="+")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--command", default="")
    ap.add_argument("--allow-mixed", action="store_true")
    args = ap.parse_args(argv)
    buildings = {runs: load(runs) for runs in args.runs}
    if empty := [str(p) for p, reports in buildings.items() if not reports]:
        print(f"building_table: no report.json under {', '.join(empty)}", file=sys.stderr)
        return 2
    if len(buildings) > 1:
        try:
            lines = summary(buildings, args.allow_mixed)
        except InputError as exc:
            print(f"building_table: error: {exc}", file=sys.stderr)
            return 2
        args.out.mkdir(parents=True, exist_ok=True)
        write_text(args.out / "README.md", "\n".join(lines) + "\n")
        print(args.out / "README.md")
        return 0
    args.runs = args.runs[0]
    reports = buildings[args.runs]
    strategies = list(dict.fromkeys(s for r in reports.values() for s in r.get("adapted", {})))
    first = next(iter(reports.values()))
    cfg = first.get("config", {})
    args.out.mkdir(parents=True, exist_ok=True)
    bag = Path(str(cfg.get("bag", "")))
    # The runs differ in their settings by design (one row each), so their configurations are listed, not refused.
    held = provenance_summary([RunRow(name, r, args.runs / name) for name, r in reports.items()])
    lines = [f"# Continual adaptation over a building: {bag.parent.name}", "",
             f"Walk `{shown(cfg.get('bag'))}`, tested on `{shown(cfg.get('test_bag')) or 'its second walk'}`.", "",
             held.strip(), ""]
    if args.command:
        lines += ["Made with:", "", f"    {args.command}", ""]
    head = [s.upper() for s in strategies] + [f"source {s.upper()}" for s in strategies]
    lines += ["## After the last round (mIoU %: the second walk, every room seen; and source-domain frames)", "",
              "| run | rounds | epochs a round | source frames rehearsed | " + " | ".join(head) + " | train s |",
              "|---|---:|---:|---:|" + "---:|" * (len(head) + 1)]
    for name, report in reports.items():
        last = (report.get("rounds") or [{}])[-1]
        source = last.get("miou", {}).get("source", {})
        train = sum(r["train_s"] for r in report["rounds"]) if report.get("rounds") else report["timing_s"]["train"]
        cells = [fmt(report["adapted"].get(s)) for s in strategies] + [fmt(source.get(s)) for s in strategies]
        config = report.get("config", {})
        lines.append(f"| {RUNS[name]} | {len(report.get('rounds') or [1])} | {config.get('epochs', '')} | "
                     f"{config.get('source_replay', 0)} | " + " | ".join(cells)
                     + f" | {train:.0f} |")
    lines += [""]
    if "offline" in reports and "ir_gi" in strategies:
        off = reports["offline"]["adapted"]["ir_gi"]
        for name in GRAPH_RUNS:
            if name in reports:
                lines.append(f"- {RUNS[name]}: IR_GI {reports[name]['adapted']['ir_gi'] - off:+.2f} against offline "
                             f"({reports[name]['adapted']['ir_gi']:.2f} vs {off:.2f}).")
    for name in GRAPH_RUNS:
        rounds = (reports.get(name) or {}).get("rounds")
        if rounds:
            source = rounds[-1]["miou"].get("source", {})
            drops = ", ".join(f"{s.upper()} {source[s] - source['pt']:+.2f}" for s in strategies if s != "pt" and s in source)
            if "pt" in source:
                lines.append(f"- {RUNS[name]}: source-domain mIoU after the last round against PT ({source['pt']:.2f}): "
                             f"{drops}.")
    lines += [""]
    for name in GRAPH_RUNS:
        report = reports.get(name)
        if not report or not report.get("rounds"):
            continue
        lines += [f"## {RUNS[name]}", ""] + rounds_table(report["rounds"])[2:] + [""]
        png = args.runs / name / "rounds.png"
        if png.is_file():
            shutil.copyfile(png, args.out / f"{name}_rounds.png")
            lines += [f"![{name}]({name}_rounds.png)", ""]
    write_text(args.out / "README.md", "\n".join(lines))
    print(args.out / "README.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
