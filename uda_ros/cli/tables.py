"""uda-ros tables: every published table, from bags to table.md, resumable (uda_ros/eval/published.py)."""

from __future__ import annotations

import argparse
import shlex
import subprocess
import sys
from pathlib import Path

HELP = "make the published tables (rooms, pseudo-labels, buildings): every run that is not up to date, then the tables"

ROOT = Path(__file__).resolve().parents[2]


def add_arguments(p: argparse.ArgumentParser) -> None:
    from uda_ros.eval.published import TABLES

    p.add_argument("--all", action="store_true", help="every table: " + ", ".join(TABLES))
    p.add_argument("--tables", help="comma list of tables to make instead: " + ",".join(TABLES))
    p.add_argument("--out", type=Path, default=ROOT / "docs" / "results" / "evaluation",
                   help="where the tables go (default docs/results/evaluation); bags go to bags/, runs to "
                        "runs/published/ of this checkout")
    p.add_argument("--dry-run", action="store_true", help="print every command, run none")
    p.add_argument("--lock", type=Path,
                   help="hold this file locked while running; a second invocation with the same lock stops at once")


def _command(argv: tuple[str, ...]) -> list[str]:
    """What runs: `uda-ros` as this interpreter's module (this checkout's package), python as this interpreter."""
    head = {"uda-ros": [sys.executable, "-m", "uda_ros.cli.main"], "python": [sys.executable]}.get(argv[0])
    return [*head, *argv[1:]] if head else list(argv)


def run(args: argparse.Namespace) -> int:
    import fcntl
    import json
    import os
    import shutil

    from uda_ros.errors import InputError
    from uda_ros.eval.published import (GRAPH_COMMAND, TABLES, Paths, Plan, graph_current,
                                        kept_on_bags_made_again)
    from uda_ros.io import outputs

    if args.all == bool(args.tables):
        raise InputError("give --all or --tables " + ",".join(TABLES) + " (one of them)")
    tables = TABLES if args.all else tuple(t.strip() for t in args.tables.split(",") if t.strip())
    if bad := [t for t in tables if t not in TABLES]:
        raise InputError(f"--tables: unknown {','.join(bad)} (choose from {', '.join(TABLES)})")
    plan = Plan()
    steps = plan.steps(Paths(root=ROOT, out=args.out.resolve()), tables)
    if args.dry_run:
        kinds = {kind: sum(s.kind == kind for s in steps) for kind in dict.fromkeys(s.kind for s in steps)}
        for line in [*plan.summary(tables), f"{len(steps)} steps: " + ", ".join(f"{n} {k}" for k, n in kinds.items())]:
            print(f"## {line}")
        for i, step in enumerate(steps, 1):
            print(f"# {i}/{len(steps)} {step.label}" + (" (kept when up to date)" if step.kind == "graph" else ""))
            print(shlex.join(step.argv))
        return 0
    lock = None
    if args.lock is not None:
        lock = open(args.lock, "a")  # noqa: SIM115 - held until the process ends
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise InputError(f"--lock {args.lock}: held by another `uda-ros tables`; not started") from None
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, (str(ROOT), os.environ.get("PYTHONPATH"))))}
    # A failing step stops only what needs it (a table reading its run fails in turn): the other runs of a
    # days-long evaluation go on.
    failed: list[str] = []
    for i, step in enumerate(steps, 1):
        if step.kind == "graph":
            if graph_current(step):
                print(f"[tables] {i}/{len(steps)} {step.label}: kept {step.run}", flush=True)
                continue
            if outputs.is_run(step.run):  # run_graph.sh starts only in a new directory
                shutil.rmtree(step.run)
        elif kept_on_bags_made_again(step):
            print(f"[tables] {i}/{len(steps)} {step.label}: kept {step.run} (this code and command; its simulated "
                  "bags were made again)", flush=True)
            continue
        print(f"[tables] {i}/{len(steps)} {step.label}", flush=True)
        done = subprocess.run(_command(step.argv), env=env)
        if done.returncode != 0:
            print(f"uda-ros tables: error: step {i} ({step.label}) exited {done.returncode}: {shlex.join(step.argv)}",
                  file=sys.stderr, flush=True)
            failed.append(f"{i} ({step.label})")
            continue
        if step.kind == "graph":
            (step.run / GRAPH_COMMAND).write_text(json.dumps(list(step.argv)) + "\n")
    if failed:
        print(f"uda-ros tables: error: {len(failed)} of {len(steps)} steps failed: {', '.join(failed)}",
              file=sys.stderr)
        return 1
    print(f"[tables] done: {args.out}", flush=True)
    return 0
