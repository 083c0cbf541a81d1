"""Prints a checkpoint's mIoU on held-out source and target sim rooms (the model card's table).

    .venv/bin/python bench/eval_domain_gap.py [--model CKPT] [--frames 30]
"""

from __future__ import annotations

import argparse

from uda_ros.models.checkpoint import default_checkpoint_path, load_checkpoint
from uda_ros.models.predictor import Predictor
from uda_ros.sim.seeds import SOURCE_EVAL_SEEDS, TARGET_GAP_SEEDS
from uda_ros.train.datasets import sim_frames
from uda_ros.train.pretrain import evaluate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=str(default_checkpoint_path()))
    ap.add_argument("--frames", type=int, default=30, help="frames per room, 1 s apart")
    args = ap.parse_args()
    model, _ = load_checkpoint(args.model)
    predictor = Predictor(model)
    print(f"model {args.model} (network input {predictor.input_size})")
    for domain, seeds in (("source", SOURCE_EVAL_SEEDS), ("target", TARGET_GAP_SEEDS)):
        cm = evaluate(predictor, sim_frames(seeds, args.frames, domain=domain, period_s=1.0))
        print(f"{domain} rooms {seeds[0]}-{seeds[-1]}: mIoU {cm.miou():.2f} %")


if __name__ == "__main__":
    main()
