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
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from uda_ros.errors import InputError  # noqa: E402
from uda_ros.io.sim_rooms import room_of_frames  # noqa: E402
from uda_ros.models.checkpoint import load_checkpoint, load_source_model  # noqa: E402
from uda_ros.models.predictor import Predictor  # noqa: E402
from uda_ros.pipeline.stages import evaluate_models  # noqa: E402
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


def labelled(bags: list[Path], frames: Counter) -> Iterator[tuple[np.ndarray, np.ndarray, tuple[str, int]]]:
    """(rgb, ground truth, (bag name, room)) of the bags' frames with ground truth, counted into `frames`."""
    for bag in bags:
        for frame, room in zip(bag_frames(bag), room_of_frames(bag), strict=True):
            if frame.semantic_gt is not None:
                frames[bag.name, room] += 1
                yield frame.rgb, frame.semantic_gt, (bag.name, room)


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
            frames: Counter = Counter()
            scored = evaluate_models(models, labelled(args.source_bag, frames), figure_rows=0)
            rows = [(bag, str(room), frames[bag, room], miou) for (bag, room), miou in scored.groups.items()]
            drops = {s: [miou[s] - miou["pt"] for *_, miou in rows] for s in strategies}
            for bag, room, n, miou in [*rows, ("all", "", scored.frames, scored.miou)]:
                cells = [f"{miou[s]:.1f} | {miou[s] - miou['pt']:+.1f}" for s in strategies]
                print(f"| {bag} | {room} | {n} | {miou['pt']:.1f} | " + " | ".join(cells) + " |")
            if len(rows) > 1:
                spread = ", ".join(f"{s} {np.std(d, ddof=1):.1f}" for s, d in drops.items())
                print(f"\nstd of the per-room drops over these {len(rows)} rooms: {spread}")
    except InputError as exc:
        print(f"score_forgetting: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
