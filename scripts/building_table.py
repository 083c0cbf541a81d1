#!/usr/bin/env python3
"""The building evaluation's table (scripts/building_eval.sh): RUNS/<run>/report.json -> OUT/README.md.

    .venv/bin/python scripts/building_table.py runs/building/200 --out docs/results/building/200 [--command TEXT]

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

from uda_ros.eval.report import rounds_table, write_text
from uda_ros.eval.table import RunRow, provenance_summary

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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--command", default="")
    args = ap.parse_args(argv)
    reports = {name: json.loads((args.runs / name / "report.json").read_text())
               for name in RUNS if (args.runs / name / "report.json").is_file()}
    if not reports:
        print(f"building_table: no report.json under {args.runs}", file=sys.stderr)
        return 2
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
