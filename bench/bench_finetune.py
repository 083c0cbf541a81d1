"""Fine-tuning throughput: the strategies of one run trained one after the other in this process
against side by side in worker processes (uda_ros.pipeline.parallel_finetune), in the same run.

Uses the default model and `--images` frames of a simulated target scan with their ground truth
standing in for the pseudo-labels (throughput does not depend on the labels). Prints images/s and
wall time of each way for `--epochs` epochs of `--strategies`, and what that means for a 300-frame
`uda-ros adapt` (240 adapt images, 4 strategies x 10 epochs = 9,600 images; IR_GI: 480 x 5).

    .venv/bin/python bench/bench_finetune.py [--images 96] [--epochs 1] [--strategies mc,ir_g] [--workers 0]
"""

from __future__ import annotations

import argparse
import os
import time

from uda_ros.models.checkpoint import default_checkpoint_path, load_checkpoint
from uda_ros.constants import STRATEGIES
from uda_ros.pipeline.parallel_finetune import Hooks, auto_workers, finetune_strategies, images_trained
from uda_ros.pipeline.config import AdaptConfig
from uda_ros.pipeline.stages import FinetuneData
from uda_ros.sim.config import SimConfig
from uda_ros.sim.generate import iter_frames

#: Images a 300-frame `uda-ros adapt` (240 adapt frames, every strategy, 10 epochs) trains on.
ADAPT_IMAGES_300 = sum(images_trained(240, s, AdaptConfig()) for s in STRATEGIES if s != "pt")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--images", type=int, default=96)
    ap.add_argument("--epochs", type=int, default=1)
    ap.add_argument("--strategies", default="mc,ir_g")
    ap.add_argument("--workers", type=int, default=0, help="processes for the side-by-side run (0 = auto)")
    args = ap.parse_args()
    strategies = tuple(args.strategies.split(","))

    frames = list(iter_frames(SimConfig(domain="target", seed=100, frames=args.images)))
    images = [f.rgb for f in frames]
    gts = [f.semantic_gt for f in frames]
    sets = {"mc": gts, "ir_g": gts, "ir_i": gts}
    model, _ = load_checkpoint(default_checkpoint_path())
    cfg = AdaptConfig(epochs=args.epochs)
    workers = args.workers or auto_workers(len(strategies), "cpu")
    n_images = sum(images_trained(len(images), s, cfg) for s in strategies)
    print(f"{os.cpu_count()} CPU cores, load average {os.getloadavg()[0]:.1f}; {args.images} images, "
          f"{args.epochs} epoch(s), strategies {', '.join(strategies)}")
    results = {}
    for label, n in (("one after the other, 1 process", 1), (f"side by side, {workers} processes", workers)):
        t0 = time.perf_counter()
        finetune_strategies(model, FinetuneData(images, sets), strategies, cfg, workers=n,
                            hooks=Hooks(log=lambda s: None))
        seconds = time.perf_counter() - t0
        results[label] = n_images / seconds
        print(f"  {label}: {seconds:6.1f} s, {n_images / seconds:5.1f} images/s "
              f"(a 300-frame adapt's training: {ADAPT_IMAGES_300 / (n_images / seconds) / 60:4.1f} min)")
    first, second = results.values()
    print(f"  side by side / one after the other: {second / first:.2f}x (process start-up included)")


if __name__ == "__main__":
    main()
