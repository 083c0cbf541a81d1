#!/usr/bin/env python3
"""Scores the last round's models of continual graph runs on source-domain bags, per bag and per room:
how much of a forgetting figure is the choice of the frames it is measured on.

    .venv/bin/python bench/score_forgetting.py RUN [RUN ...] --source-bag BAG [--source-bag BAG ...]

RUN is a run directory of `scripts/run_graph.sh --rounds-every` (its trainer keeps the checkpoints of the
last two rounds); BAG a source-domain bag of `uda-ros sim` (RUN/source_test is the one the run was scored
on). Prints, for every run, the mIoU % of the source model (pt) and of each strategy's model of the last
finished round, and the drop against pt, on every room of the bags (a building bag has several) and on
all of them pooled, then the spread of the per-room drops (a forgetting figure measured on one room has
about that uncertainty).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from uda_ros.errors import InputError  # noqa: E402
from uda_ros.eval.metrics import ConfusionMatrix  # noqa: E402
from uda_ros.io.sim_rooms import room_of_frames  # noqa: E402
from uda_ros.models.checkpoint import load_checkpoint, load_source_model  # noqa: E402
from uda_ros.models.predictor import Predictor  # noqa: E402
from uda_ros.train.datasets import bag_frames  # noqa: E402


def last_round_models(run: Path) -> tuple[int, dict[str, Predictor]]:
    """(round index, strategy -> predictor) of the newest finished round of a graph run, pt first."""
    done = sorted((run / "trainer").glob("round_*/done.json"))
    if not done:
        raise InputError(f"{run}: no finished round (trainer/round_*/done.json)")
    record = json.loads(done[-1].read_text())
    report = json.loads((run / "report.json").read_text()) if (run / "report.json").exists() else {}
    _, source, _ = load_source_model(report.get("config", {}).get("model", ""))
    models = {"pt": Predictor(source)}
    for strategy, path in record["checkpoints"].items():
        if strategy != "pt":
            models[strategy] = Predictor(load_checkpoint(path)[0])
    return record["round"], models


def score(models: dict[str, Predictor], bag: Path) -> tuple[dict[int, dict[str, ConfusionMatrix]], dict[int, int]]:
    """(room -> strategy -> confusion, room -> frames) over the bag's frames with ground truth."""
    out: dict[int, dict[str, ConfusionMatrix]] = {}
    frames: dict[int, int] = {}
    for frame, room in zip(bag_frames(bag), room_of_frames(bag), strict=True):
        if frame.semantic_gt is None:
            continue
        per = out.setdefault(room, {name: ConfusionMatrix() for name in models})
        frames[room] = frames.get(room, 0) + 1
        for name, predictor in models.items():
            per[name].update(predictor.predict(frame.rgb), frame.semantic_gt)
    return out, frames


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--source-bag", action="append", type=Path, required=True)
    args = ap.parse_args()
    try:
        for run in args.runs:
            index, models = last_round_models(run)
            strategies = [s for s in models if s != "pt"]
            print(f"\n## {run} (round {index})\n")
            print("| bag | room | frames | pt | " + " | ".join(f"{s} | {s} - pt" for s in strategies) + " |")
            print("|---|---|---:|---:|" + "---:|---:|" * len(strategies))
            rows = []  # (bag, room, frames, strategy -> confusion)
            for bag in args.source_bag:
                per_room, frames = score(models, bag)
                rows += [(bag.name, str(room), frames[room], per_room[room]) for room in sorted(per_room)]
            total = {n: ConfusionMatrix() for n in models}
            for *_, cms in rows:
                for n, cm in cms.items():
                    total[n].merge(cm)
            drops: dict[str, list[float]] = {s: [] for s in strategies}
            for bag, room, n, cms in [*rows, ("all", "", sum(r[2] for r in rows), total)]:
                pt = cms["pt"].miou()
                cells = []
                for s in strategies:
                    v = cms[s].miou()
                    cells.append(f"{v:.1f} | {v - pt:+.1f}")
                    if bag != "all":
                        drops[s].append(v - pt)
                print(f"| {bag} | {room} | {n} | {pt:.1f} | " + " | ".join(cells) + " |")
            if len(rows) > 1:
                spread = ", ".join(f"{s} {np.std(d, ddof=1):.1f}" for s, d in drops.items())
                print(f"\nstd of the per-room drops over these {len(rows)} rooms: {spread}")
    except InputError as exc:
        print(f"score_forgetting: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
