"""The one training loop: source pre-training and the paper's target fine-tuning.

Fine-tuning follows the paper (pipeline/config.py:AdaptConfig): Adam, lr 1e-5, batch 4, 10 epochs,
cross-entropy with label 0 ignored (5 epochs for IR_GI, whose data set holds every image twice:
uda_ros.pipeline.config.epochs_for). The
loss is TrainConfig.loss: "ce" (cross-entropy of the logits) or "softmax_ce" (the paper's code:
cross-entropy applied to the softmax probabilities). Targets follow the model's class layout
(registry.training_targets: label - 1 with -1 ignored for a 40-channel model). Runs are
reproducible: every epoch reseeds torch, numpy, random and the DataLoader's shuffling from
(seed, epoch), so a run resumed from its checkpoint continues exactly as the uninterrupted run would.
"""

from __future__ import annotations

import dataclasses
import os
import random
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from torch.utils.data import DataLoader, Dataset
from tqdm import tqdm

from uda_ros.constants import IGNORE_ID, LOSSES
from uda_ros.errors import InputError
from uda_ros.models.checkpoint import load_state_into, read_checkpoint, save_checkpoint
from uda_ros.models.registry import ignore_index, num_outputs, training_targets
from uda_ros.train.config import TrainConfig

# LOSSES: "ce" is F.cross_entropy(logits, target); "softmax_ce" is F.cross_entropy(softmax(logits), target),
# the loss of the paper's code (Finetune/models/semantic_segmentator.py): bounded, since the "logits"
# it sees are probabilities in [0, 1]. Both average over the labelled pixels (the paper's code takes
# reduction="none" and then the mean over all pixels, unlabeled ones counting 0).


def loss_function(name: str, ignore: int) -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor]:
    """loss(logits (B, C, H, W), targets (B, H, W)) for a name in LOSSES; targets equal to `ignore` count
    for nothing."""
    if name == "ce":
        return lambda logits, target: F.cross_entropy(logits, target, ignore_index=ignore)
    if name == "softmax_ce":
        return lambda logits, target: F.cross_entropy(torch.softmax(logits, dim=1), target, ignore_index=ignore)
    raise InputError(f"unknown loss {name!r}; choose one of {', '.join(LOSSES)}")


@dataclass
class TrainResult:
    losses: list[float]  # mean loss per epoch, including epochs done before a resume
    seconds: float  # wall time of this call
    images_per_s: float = float("nan")  # training throughput of this call
    start_epoch: int = 0  # > 0 when resumed from a checkpoint
    skipped_batches: int = 0  # batches without a labelled pixel (no gradient step)
    config: dict = field(default_factory=dict)


def _seed_all(seed: int, epoch: int) -> int:
    value = int(np.random.SeedSequence([seed, epoch]).generate_state(1)[0])
    torch.manual_seed(value)
    np.random.seed(value)
    random.seed(value)
    return value


def _seed_worker(_: int) -> None:
    value = torch.initial_seed() % 2**32  # DataLoader derives a distinct torch seed per worker
    np.random.seed(value)
    random.seed(value)


def _set_train_mode(model: nn.Module, freeze_batchnorm: bool) -> None:
    model.train()
    if freeze_batchnorm:
        for module in model.modules():
            if isinstance(module, nn.modules.batchnorm._BatchNorm):
                module.eval()  # normalise with the stored statistics; scale and shift still learn


def _resume(model, optimizer, path: Path, model_name: str, cfg: TrainConfig, log) -> tuple[int, list[float]]:
    """Restore model + optimiser from a checkpoint with training state; (next epoch, losses so far)."""
    if not path.exists():
        return 0, []
    payload = read_checkpoint(path)
    state = payload.get("train_state") if isinstance(payload, dict) else None
    if state is None:
        log(f"{path}: holds no training state; training from the start and overwriting it")
        return 0, []
    load_state_into(model, payload, model_name=model_name, source=str(path))
    optimizer.load_state_dict(state["optimizer"])
    for group in optimizer.param_groups:  # the saved groups carry the old settings; this run's apply
        group["lr"], group["weight_decay"] = cfg.lr, cfg.weight_decay
    saved = dict(state.get("config", {}))
    now = dataclasses.asdict(cfg)
    changed = [k for k in now if k not in ("epochs", "num_workers") and k in saved and saved[k] != now[k]]
    if changed:
        log(f"{path}: resuming with changed settings: " + ", ".join(f"{k} {saved[k]} -> {now[k]}" for k in changed))
    log(f"{path}: resuming after epoch {state['epoch']}")
    return int(state["epoch"]), [float(x) for x in state.get("losses", [])]


@dataclass(frozen=True)
class TrainCheckpoint:
    """Where train() writes the model, optimiser and epoch after every epoch (and resumes from)."""

    path: str | os.PathLike
    #: Default: `model.model_name` (set by build_model).
    model_name: str | None = None
    #: Recorded in the checkpoint beside the training state.
    meta: Mapping[str, Any] = field(default_factory=dict)


def train(
    model: nn.Module,
    dataset: Dataset,
    cfg: TrainConfig,
    *,
    device: str | torch.device = "cpu",
    progress: bool = True,
    checkpoint: TrainCheckpoint | None = None,
    log: Callable[[str], None] = print,
    on_batch: Callable[[int], None] | None = None,
) -> TrainResult:
    """Train `model` in place on `dataset` items (normalised image (3, H, W), int64 labels (H, W)).

    With checkpoint, the model, optimiser and epoch are written to checkpoint.path atomically after
    every epoch, and a run finding a checkpoint with training state there resumes from it.
    on_batch(images) is called after every optimiser step (progress of a caller that shows its own).
    The model is left in eval mode.
    """
    if len(dataset) < 2:
        raise InputError(f"training needs at least 2 labelled images, got {len(dataset)}")
    device = torch.device(device)
    model_name = (checkpoint.model_name if checkpoint is not None else None) or getattr(model, "model_name", None)
    if checkpoint is not None and model_name is None:
        raise ValueError("checkpointing needs the model name (pass TrainCheckpoint.model_name)")
    model.to(device)
    if cfg.channels_last:
        model.to(memory_format=torch.channels_last)
    optimizer = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    channels = num_outputs(model)
    criterion = loss_function(cfg.loss, ignore_index(channels))
    path = Path(checkpoint.path) if checkpoint is not None else None
    start_epoch, losses = _resume(model, optimizer, path, model_name, cfg, log) if path else (0, [])

    generator = torch.Generator()
    # BatchNorm needs more than one sample per batch, hence drop_last (and the 2-image minimum above).
    loader = DataLoader(
        dataset,
        batch_size=min(cfg.batch_size, len(dataset)),
        shuffle=True,
        drop_last=True,
        num_workers=cfg.num_workers,
        generator=generator,
        worker_init_fn=_seed_worker,
        pin_memory=device.type == "cuda",
    )
    steps = len(loader) * cfg.epochs
    t0 = time.perf_counter()
    images, skipped, train_s = 0, 0, 0.0
    for epoch in range(start_epoch, cfg.epochs):
        generator.manual_seed(_seed_all(cfg.seed, epoch))
        _set_train_mode(model, cfg.freeze_batchnorm)
        total, count = 0.0, 0
        bar = tqdm(loader, desc=f"epoch {epoch + 1}/{cfg.epochs}", unit="batch", disable=not progress, leave=False)
        t_epoch = time.perf_counter()
        for i, (x, y) in enumerate(bar):
            if not bool((y != IGNORE_ID).any()):
                skipped += 1  # the mean over zero pixels would be NaN
                continue
            if cfg.schedule == "poly":
                for group in optimizer.param_groups:
                    group["lr"] = cfg.lr * (1.0 - (epoch * len(loader) + i) / steps) ** 0.9
            x = x.to(device, non_blocking=True)
            if cfg.channels_last:
                x = x.contiguous(memory_format=torch.channels_last)
            y = training_targets(y.to(device, non_blocking=True), channels)
            loss = criterion(model(x), y)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            total += float(loss.detach())
            count += 1
            images += len(x)
            bar.set_postfix(loss=f"{total / count:.4f}")
            if on_batch is not None:
                on_batch(len(x))
        train_s += time.perf_counter() - t_epoch
        losses.append(total / count if count else float("nan"))
        log(f"epoch {epoch + 1}/{cfg.epochs}: loss {losses[-1]:.4f} ({time.perf_counter() - t_epoch:.0f} s)")
        if path is not None:
            info = {"epoch": epoch + 1, "losses": losses, "config": dataclasses.asdict(cfg)}
            save_checkpoint(
                model,
                path,
                model_name=model_name,
                meta={**checkpoint.meta, "train": info},
                train_state={**info, "optimizer": optimizer.state_dict()},
            )
    model.eval()
    return TrainResult(
        losses=losses,
        seconds=time.perf_counter() - t0,
        images_per_s=images / train_s if train_s > 0 else float("nan"),
        start_epoch=start_epoch,
        skipped_batches=skipped,
        config=dataclasses.asdict(cfg),
    )
