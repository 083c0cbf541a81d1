"""Source-domain pre-training: simulated source rooms (and/or labelled bags) -> a source checkpoint.

The network starts from ImageNet backbone weights and learns NYU40 on the source domain; mIoU on
held-out source rooms (its own domain) and on target rooms (the domain gap adaptation must close)
is measured at the end and stored in the checkpoint's meta.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from uda_ros.eval.metrics import ConfusionMatrix
from uda_ros.frames import Frame
from uda_ros.io.outputs import CHECKPOINT, check_out
from uda_ros.models.checkpoint import check_reference_format, save_checkpoint, save_model
from uda_ros.models.predictor import Predictor
from uda_ros.models.registry import build_model
from uda_ros.train.config import PretrainConfig
from uda_ros.train.datasets import LabeledImages, bag_frames, labeled_arrays, resize_pair, sim_frames
from uda_ros.train.trainer import TrainCheckpoint, TrainResult, train
from uda_ros.train.transforms import train_transform


@dataclass
class PretrainResult:
    checkpoint: Path
    train: TrainResult
    miou: dict[str, float]  # {"source": .., "target": ..} on the held-out rooms, %
    images: int


def evaluate(predictor: Predictor, frames: Iterable[Frame], *, size: tuple[int, int] | None = None) -> ConfusionMatrix:
    """Confusion matrix of the predictor's labels against the frames' semantic ground truth."""
    cm = ConfusionMatrix()
    for frame in frames:
        if frame.semantic_gt is None:
            continue
        rgb, gt = resize_pair(frame.rgb, frame.semantic_gt, size)
        cm.update(predictor.predict(rgb), gt)
    return cm


def training_set(cfg: PretrainConfig, *, progress: bool = True) -> LabeledImages:
    """All labelled training images in memory, resampled to cfg.size, with the training transform."""
    from tqdm import tqdm

    images: list[np.ndarray] = []
    labels: list[np.ndarray] = []
    sources: list[tuple[str, Iterable[Frame], int]] = []
    if cfg.sim_seeds:
        n = len(cfg.sim_seeds) * cfg.sequences * cfg.frames_per_scene
        frames = sim_frames(cfg.sim_seeds, cfg.frames_per_scene, domain="source", sequences=cfg.sequences,
                            period_s=cfg.sim_period_s)
        sources.append(("simulated source rooms", frames, n))
    for bag in cfg.bags:
        sources.append((str(bag), bag_frames(bag, every=cfg.bag_every), None))
    for name, frames, total in sources:
        bar = tqdm(frames, total=total, desc=f"loading {Path(name).name}", unit="frame", disable=not progress)
        imgs, lbls = labeled_arrays(bar, size=cfg.size, source=name)
        images += imgs
        labels += lbls
    return LabeledImages(images, labels, train_transform(crop=cfg.crop, scale=cfg.scale, input_norm=cfg.input_norm))


def pretrain(
    cfg: PretrainConfig, out: str | Path, *, progress: bool = True, log: Callable[[str], None] = print,
    force: bool = False,
) -> PretrainResult:
    """Train cfg.model on the source data, evaluate it, write the checkpoint `out` (atomically).

    Progress is checkpointed to `out`.resume after every epoch; a rerun with the same `out` resumes
    from there, and the file is removed once `out` is written. `out` (and `out`.resume) is refused
    before any work when it is not a checkpoint this project wrote (unless force) or lies in a bag.
    """
    out = Path(out)
    if cfg.save_format == "reference":  # refused before any work
        check_reference_format(cfg.model, cfg.num_classes, cfg.input_norm, source="the network to train")
    resume = out.with_name(out.name + ".resume")
    for path in (out, resume):
        check_out(path, CHECKPOINT, inputs=cfg.bags, force=force)
    t0 = time.perf_counter()
    dataset = training_set(cfg, progress=progress)
    log(f"training images: {len(dataset)} at {cfg.size[0]}x{cfg.size[1]} ({time.perf_counter() - t0:.0f} s to load)")
    model = build_model(cfg.model, pretrained_backbone=True, num_classes=cfg.num_classes, input_norm=cfg.input_norm)
    model.input_size = tuple(cfg.size)  # saved with the checkpoint: inference and fine-tuning resample to it
    data = {
        "sim_seeds": list(cfg.sim_seeds),
        "frames_per_scene": cfg.frames_per_scene,
        "sequences": cfg.sequences,
        "sim_period_s": cfg.sim_period_s,
        "bags": [str(b) for b in cfg.bags],
        "images": len(dataset),
    }
    result = train(model, dataset, cfg.train, device=cfg.device, progress=progress,
                   checkpoint=TrainCheckpoint(resume, model_name=cfg.model, meta={"data": data}), log=log)
    log(f"training: {result.seconds:.0f} s, {result.images_per_s:.2f} images/s")

    predictor = Predictor(model, cfg.device)  # at model.input_size; scored at the frames' full resolution
    miou = {}
    for domain, seeds in (("source", cfg.eval_source_seeds), ("target", cfg.eval_target_seeds)):
        if not seeds:
            continue
        frames = sim_frames(seeds, cfg.eval_frames_per_scene, domain=domain, period_s=cfg.eval_period_s)
        cm = evaluate(predictor, frames)
        miou[domain] = round(cm.miou(), 2)
        log(f"mIoU {domain} ({len(seeds)} sim rooms x {cfg.eval_frames_per_scene} frames): {miou[domain]:.2f} %")

    config = asdict(cfg)
    config["bags"] = [str(b) for b in cfg.bags]
    meta = {
        "data": data,
        "config": config,
        "losses": result.losses,
        "images_per_s": round(result.images_per_s, 3),
        "miou": miou,
        "torch": str(torch.__version__),
    }
    if cfg.save_format == "reference":
        save_model(model, out, model_name=cfg.model, meta=meta, save_format="reference", force=force)
    else:
        save_checkpoint(model, out, model_name=cfg.model, meta=meta, half=cfg.half, force=force)
    resume.unlink(missing_ok=True)
    log(f"checkpoint: {out}")
    return PretrainResult(checkpoint=out, train=result, miou=miou, images=len(dataset))

