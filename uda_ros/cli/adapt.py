"""uda-ros adapt: Y* -> semantic map -> Y^MC -> Y^IR -> fine-tuning, evaluated per strategy."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from uda_ros.cli.argtypes import strategy_list
from uda_ros.constants import LOSSES, OPTIONAL_STRATEGIES, STRATEGIES
from uda_ros.errors import InputError
from uda_ros.mapping.config import MC_FILL_MODES
from uda_ros.models.registry import INPUT_NORMS, SAVE_FORMATS
from uda_ros.pipeline.adapt import AdaptRun, is_current, run_adapt
from uda_ros.pipeline.config import DEVICES, PSEUDO_WEIGHTS, SEGMENTERS, AdaptConfig

D = AdaptConfig()  # the defaults of every method flag

HELP = "adapt the model to a bag (PT, MC, IR_G, IR_I, IR_GI) and write RUNDIR/report.json"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("bag", type=Path, help="contract bag (rosbag2 directory or .mcap) to adapt on")
    p.add_argument("--test-bag", type=Path, help="second sequence to test on (default: last 20%% of BAG)")
    p.add_argument("--voxel-size", type=float, default=D.voxel_size,
                   help=f"TSDF voxel size in metres (default {D.voxel_size:g})")
    p.add_argument("--strategies", type=strategy_list, default=D.strategies,
                   help="comma list from " + ",".join(STRATEGIES + OPTIONAL_STRATEGIES) + f" (default {','.join(D.strategies)}; ir_3d trains on the 3D instance layer's labels, ir_g3d on grid + those)")
    p.add_argument("--segmenter", choices=SEGMENTERS, default=D.segmenter,
                   help=f"promptable instance segmenter for refinement (default {D.segmenter}: no weights)")
    p.add_argument("--sam-checkpoint", type=Path, help="Ultralytics SAM/SAM2/MobileSAM checkpoint for --segmenter sam")
    p.add_argument("--labels-topic", help="take Y* from this mono8 topic of the bag instead of the network")
    p.add_argument("--model", type=Path, help="source checkpoint (default: the committed default model); the paper's "
                   "DeepLabV3-ResNet101 Lightning checkpoint is recognised (docs/ADAPTATION.md)")
    p.add_argument("--input-norm", choices=INPUT_NORMS,
                   help="input normalisation of a --model that does not store it: imagenet (mean/std) or unit "
                        "(RGB in [0, 1]; the paper's checkpoint). Default: stored, else unit for the paper's "
                        "checkpoint format, else imagenet")
    p.add_argument("--loss", choices=LOSSES, default=D.loss,
                   help="fine-tuning loss: ce (cross-entropy of the logits) or softmax_ce (cross-entropy of the "
                        f"softmax probabilities, as the paper's code); default {D.loss}")
    p.add_argument("--save-models", action="store_true",
                   help="write every fine-tuned model to RUNDIR/models/<strategy>.pt")
    p.add_argument("--save-format", choices=SAVE_FORMATS,
                   help="format of the saved models (implies --save-models): uda_ros (default) or reference "
                        "(the paper's Lightning layout; needs a 40-class deeplabv3_resnet101 on unit input)")
    p.add_argument("--epochs", type=int, default=D.epochs,
                   help=f"fine-tuning epochs (IR_GI runs half, default {D.epochs})")
    batchnorm = "frozen" if D.freeze_batchnorm else "train"
    p.add_argument("--batchnorm", choices=("frozen", "train"), default=batchnorm,
                   help="BatchNorm statistics while fine-tuning: frozen (batch 4 of one room's frames is one view's "
                        f"statistics) or train (updated per batch); default {batchnorm}")
    p.add_argument("--mc-fill", choices=MC_FILL_MODES, default=D.mc_fill,
                   help="Y^MC pixels without a map hit: nearest (the class of the nearest pixel with a hit, as the "
                        f"paper's reference renderer) or none (left 0, no information); default {D.mc_fill}")
    p.add_argument("--pseudo-weight", choices=PSEUDO_WEIGHTS, default=D.pseudo_weight,
                   help="fine-tuning on doubtful pseudo-label pixels: none (every pixel counts, the paper) or "
                        "confidence (pixels whose map confidence is below --pseudo-threshold are ignored); "
                        f"default {D.pseudo_weight}")
    p.add_argument("--pseudo-threshold", type=float, default=D.pseudo_threshold, metavar="T",
                   help="with --pseudo-weight confidence: the confidence (0..1) a pixel needs "
                        f"(default {D.pseudo_threshold:g})")
    p.add_argument("--device", choices=DEVICES, default=D.device)
    p.add_argument("--train-workers", type=int, default=D.train_workers, metavar="N",
                   help="processes fine-tuning strategies side by side (default 0: one per strategy up to one "
                   "per CPU core; 1 on cuda)")
    p.add_argument("--seed", type=int, default=D.seed)
    p.add_argument("--out", type=Path, required=True,
                   help="run directory (report.json, report.md, figures); an existing one is replaced whole when "
                   "it is a run directory of this project, and refused otherwise")
    p.add_argument("--force", action="store_true",
                   help="replace what is at --out even when this project did not write it")
    p.add_argument("--keep-current", action="store_true",
                   help="keep a run at --out whose report records the same code, configuration and inputs (its "
                        "commit and command line may differ) instead of running again")


def run(args: argparse.Namespace) -> int:
    if args.segmenter == "sam" and args.sam_checkpoint is None:
        raise InputError("--segmenter sam needs --sam-checkpoint FILE (no weights are downloaded)")
    if args.device == "cuda":
        import torch

        if not torch.cuda.is_available():
            raise InputError("--device cuda: no CUDA device is available")
    config = AdaptConfig(
        voxel_size=args.voxel_size, strategies=args.strategies,
        segmenter=args.segmenter, sam_checkpoint=args.sam_checkpoint, epochs=args.epochs, device=args.device,
        seed=args.seed, freeze_batchnorm=args.batchnorm == "frozen", train_workers=args.train_workers,
        mc_fill=args.mc_fill, loss=args.loss, pseudo_weight=args.pseudo_weight,
        pseudo_threshold=args.pseudo_threshold)
    adapt_run = AdaptRun(
        bag=args.bag, out=args.out, config=config, test_bag=args.test_bag, labels_topic=args.labels_topic,
        model=args.model, input_norm=args.input_norm, save_models=args.save_models or args.save_format is not None,
        save_format=args.save_format or "uda_ros", force=args.force)
    if args.keep_current and is_current(adapt_run):
        print(f"kept {args.out}: its report records this code, configuration and inputs")
        return 0
    report = run_adapt(adapt_run)
    summary = {k: report[k] for k in ("pseudo_labels", "adapted") if k in report}
    print(json.dumps(summary, indent=2))
    print(f"report: {args.out / 'report.json'}")
    return 0
