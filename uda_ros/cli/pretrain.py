"""uda-ros pretrain: train the source model on simulated source rooms and/or labelled bags."""

from __future__ import annotations

import argparse
from pathlib import Path

from uda_ros.constants import LOSSES, NUM_CLASSES
from uda_ros.errors import InputError
from uda_ros.models.registry import INPUT_NORMS, MODEL_NAMES, REFERENCE_CLASSES, REFERENCE_MODEL, SAVE_FORMATS
from uda_ros.train.config import PretrainConfig, TrainConfig

HELP = "train the source model (simulated source rooms and/or bags with ground truth) and write a checkpoint"


def parse_seeds(text: str) -> tuple[int, ...]:
    """'0-23', '0,2,5-7' or 'none' -> seeds."""
    if text.strip().lower() in ("", "none"):
        return ()
    seeds: list[int] = []
    try:
        for part in text.split(","):
            lo, _, hi = part.strip().partition("-")
            seeds += range(int(lo), int(hi or lo) + 1)
    except ValueError:
        raise InputError(f"seeds {text!r}: expected e.g. 0-23 or 0,2,5-7 or none") from None
    if any(s < 0 for s in seeds) or len(set(seeds)) != len(seeds):
        raise InputError(f"seeds {text!r}: seeds must be >= 0 and distinct")
    return tuple(seeds)


def format_seeds(seeds) -> str:
    """(0, 1, 2, 3) -> '0-3' (the inverse of parse_seeds for a range)."""
    seeds = list(seeds)
    if len(seeds) > 1 and seeds == list(range(seeds[0], seeds[-1] + 1)):
        return f"{seeds[0]}-{seeds[-1]}"
    return ",".join(map(str, seeds)) or "none"


def parse_size(text: str) -> tuple[int, int]:
    """'320x240' -> (320, 240)."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise InputError(f"size {text!r}: expected WIDTHxHEIGHT, e.g. 320x240") from None
    if not (16 <= w <= 4096 and 16 <= h <= 4096):
        raise InputError(f"size {text!r}: width and height must be in 16..4096")
    return w, h


def add_arguments(p: argparse.ArgumentParser) -> None:
    d = PretrainConfig()  # the defaults of every flag
    train, source, target = (format_seeds(s) for s in (d.sim_seeds, d.eval_source_seeds, d.eval_target_seeds))
    p.add_argument("--sim-seeds", default=train, metavar="SEEDS",
                   help=f"source-domain sim rooms to train on, e.g. 0-3,7 or none (default {train})")
    p.add_argument("--frames-per-scene", type=int, default=d.frames_per_scene,
                   help=f"frames per sim room and sequence (default {d.frames_per_scene})")
    p.add_argument("--sequences", type=int, default=d.sequences, help=f"trajectories per sim room (default {d.sequences})")
    p.add_argument("--sim-period", type=float, default=d.sim_period_s, metavar="SECONDS",
                   help=f"time between training frames along a sim scan (default {d.sim_period_s:g}: about one loop "
                        "of the room per 100 frames)")
    p.add_argument("--bag", type=Path, action="append", default=[],
                   help="contract bag with /camera/semantic/ground_truth to train on (repeatable)")
    p.add_argument("--bag-every", type=int, default=d.bag_every,
                   help=f"use every n-th frame of the bags (default {d.bag_every})")
    p.add_argument("--model", choices=MODEL_NAMES, default=d.model, help=f"network (default {d.model})")
    p.add_argument("--input-norm", choices=INPUT_NORMS,
                   help="input normalisation: imagenet (mean/std; default) or unit (RGB in [0, 1]; the default "
                        "with --save-format reference)")
    p.add_argument("--loss", choices=LOSSES, default=d.train.loss,
                   help="ce (cross-entropy of the logits, default) or softmax_ce (of the softmax probabilities, "
                        "as the paper's code)")
    p.add_argument("--save-format", choices=SAVE_FORMATS, default=d.save_format,
                   help=f"uda_ros (default) or reference: the paper's Lightning layout, which loads in its code "
                        f"(needs --model {REFERENCE_MODEL}; trains its 40-class layout on unit input)")
    p.add_argument("--epochs", type=int, default=d.train.epochs, help=f"training epochs (default {d.train.epochs})")
    p.add_argument("--lr", type=float, default=d.train.lr,
                   help=f"Adam learning rate, poly-decayed (default {d.train.lr:g})")
    p.add_argument("--batch-size", type=int, default=d.train.batch_size, help=f"batch size (default {d.train.batch_size})")
    size = "x".join(map(str, d.size))
    p.add_argument("--size", default=size, metavar="WxH", help=f"image size every frame is resampled to (default {size})")
    p.add_argument("--crop", metavar="WxH", help="random training crop WIDTHxHEIGHT (default: whole images)")
    p.add_argument("--scale", type=float, nargs=2, metavar=("LOW", "HIGH"),
                   help="random rescale range before the crop, e.g. 0.75 1.25 (needs --crop)")
    p.add_argument("--eval-source-seeds", default=source, metavar="SEEDS",
                   help=f"held-out source sim rooms to measure mIoU on (default {source})")
    p.add_argument("--eval-target-seeds", default=target, metavar="SEEDS",
                   help=f"target sim rooms to measure mIoU on (default {target})")
    p.add_argument("--eval-frames", type=int, default=d.eval_frames_per_scene,
                   help=f"frames per evaluation room, 1 s apart (default {d.eval_frames_per_scene})")
    p.add_argument("--half", action="store_true", help="store float16 parameters (half the file size)")
    p.add_argument("--device", choices=("cpu", "cuda"), default=d.device)
    p.add_argument("--threads", type=int, default=2,
                   help="CPU threads for torch (default 2; OpenMP waits passively unless OMP_WAIT_POLICY is set, see uda_ros/__init__.py)")
    p.add_argument("--seed", type=int, default=d.train.seed, help=f"training seed (default {d.train.seed})")
    p.add_argument("--out", type=Path, required=True,
                   help="checkpoint to write (.pt); an existing file is replaced only when it is a checkpoint of "
                   "this project")
    p.add_argument("--force", action="store_true",
                   help="replace what is at --out even when this project did not write it")


def run(args: argparse.Namespace) -> int:
    import torch

    # Here, not at the top: they load torch, which `uda-ros --help` and the other commands do without.
    from uda_ros.models.checkpoint import check_reference_format
    from uda_ros.train.pretrain import pretrain

    for name in ("frames_per_scene", "sequences", "bag_every", "epochs", "batch_size", "eval_frames", "threads"):
        if getattr(args, name) < 1:
            raise InputError(f"--{name.replace('_', '-')} must be >= 1")
    if not args.sim_period > 0:
        raise InputError("--sim-period must be > 0")
    if args.scale and args.crop is None:
        raise InputError("--scale needs --crop (a batch needs one image size)")
    if args.scale and not 0 < args.scale[0] <= args.scale[1]:
        raise InputError("--scale LOW HIGH needs 0 < LOW <= HIGH")
    seeds = parse_seeds(args.sim_seeds)
    if not seeds and not args.bag:
        raise InputError("no training data: give --sim-seeds and/or --bag")
    for bag in args.bag:
        if not bag.exists():
            raise InputError(f"{bag}: no such bag (file or directory)")
    if args.device == "cuda" and not torch.cuda.is_available():
        raise InputError("--device cuda: no CUDA device is available")
    reference = args.save_format == "reference"
    num_classes = REFERENCE_CLASSES if reference else NUM_CLASSES
    input_norm = args.input_norm or ("unit" if reference else "imagenet")
    if reference:
        check_reference_format(args.model, num_classes, input_norm, source="the network asked for")
        if args.half:
            raise InputError("--half: the reference format stores float32 (the paper's code loads it as it is)")
    torch.set_num_threads(args.threads)
    cfg = PretrainConfig(
        sim_seeds=seeds,
        frames_per_scene=args.frames_per_scene,
        sequences=args.sequences,
        sim_period_s=args.sim_period,
        bags=tuple(args.bag),
        bag_every=args.bag_every,
        model=args.model,
        num_classes=num_classes,
        input_norm=input_norm,
        save_format=args.save_format,
        size=parse_size(args.size),
        crop=parse_size(args.crop) if args.crop else None,
        scale=tuple(args.scale) if args.scale else None,
        train=TrainConfig(lr=args.lr, batch_size=args.batch_size, epochs=args.epochs, seed=args.seed, schedule="poly",
                          loss=args.loss),
        eval_source_seeds=parse_seeds(args.eval_source_seeds),
        eval_target_seeds=parse_seeds(args.eval_target_seeds),
        eval_frames_per_scene=args.eval_frames,
        half=args.half,
        device=args.device,
    )
    result = pretrain(cfg, args.out, force=args.force)
    print(f"images: {result.images}; train {result.train.images_per_s:.2f} images/s; "
          + "; ".join(f"mIoU {k} {v:.2f} %" for k, v in result.miou.items()))
    return 0
