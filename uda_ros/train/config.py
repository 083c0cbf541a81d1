"""Configs of training runs (no torch here: the CLI takes its flag defaults from them)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from uda_ros.constants import LOSSES, NUM_CLASSES
from uda_ros.errors import InputError
from uda_ros.models.registry import DEFAULT_INPUT_NORM, DEFAULT_MODEL
from uda_ros.sim.seeds import SOURCE_EVAL_SEEDS, SOURCE_TRAIN_SEEDS, TARGET_GAP_SEEDS

SCHEDULES = ("constant", "poly")


@dataclass
class TrainConfig:
    """One training run. lr, batch size and epochs have no default here: fine-tuning takes the paper's
    from pipeline/config.py:AdaptConfig, pre-training its own (train/pretrain.py)."""

    lr: float
    batch_size: int
    epochs: int
    seed: int = 0
    num_workers: int = 0  # in-memory data: worker processes mostly add start-up cost on a small CPU
    weight_decay: float = 0.0
    schedule: str = "constant"  # "poly": lr * (1 - step / steps) ** 0.9, DeepLab's pre-training schedule
    channels_last: bool = True  # faster convolutions on x86 CPUs and tensor cores
    # Keep BatchNorm's running statistics (and batch-statistics normalisation) out of training
    # (fine-tuning on one room's frames: AdaptConfig.freeze_batchnorm).
    freeze_batchnorm: bool = False
    loss: str = "ce"  # one of LOSSES

    def __post_init__(self) -> None:
        if self.loss not in LOSSES:
            raise InputError(f"unknown loss {self.loss!r}; choose one of {', '.join(LOSSES)}")
        if self.schedule not in SCHEDULES:
            raise InputError(f"unknown lr schedule {self.schedule!r}; choose one of {', '.join(SCHEDULES)}")
        if self.lr <= 0 or self.batch_size < 1 or self.epochs < 0:
            raise InputError(f"training needs lr > 0, batch size >= 1 and epochs >= 0 (got {self})")



def _pretrain_train_config() -> TrainConfig:
    # From ImageNet weights a new head needs a far larger lr than the paper's fine-tuning (1e-5);
    # the poly decay is DeepLab's schedule.
    return TrainConfig(lr=5e-4, batch_size=4, epochs=10, schedule="poly")


@dataclass
class PretrainConfig:
    sim_seeds: tuple[int, ...] = SOURCE_TRAIN_SEEDS
    frames_per_scene: int = 100
    sequences: int = 1  # trajectories per room
    # Seconds between training frames along a sim scan (the scans run at 0.1 s): at 0.3 s, 100 frames
    # walk about one loop of the room instead of a third of it, for the same rendering and training cost.
    sim_period_s: float = 0.3
    bags: tuple[Path, ...] = ()  # contract bags with /camera/semantic/ground_truth
    bag_every: int = 1  # use every n-th frame of the bags
    model: str = DEFAULT_MODEL
    num_classes: int = NUM_CLASSES  # class layout: 41 (NYU40 ids 0..40) or 40 (the reference layout)
    input_norm: str = DEFAULT_INPUT_NORM  # "imagenet" or "unit" (RGB in [0, 1], the reference network's)
    save_format: str = "uda_ros"  # or "reference": the paper's Lightning layout (40 classes, unit input)
    size: tuple[int, int] = (320, 240)  # (width, height) every image is resampled to
    crop: tuple[int, int] | None = None  # random training crop (width, height); None = whole image
    scale: tuple[float, float] | None = None  # random rescale range before the crop (needs crop)
    train: TrainConfig = field(default_factory=_pretrain_train_config)
    eval_source_seeds: tuple[int, ...] = SOURCE_EVAL_SEEDS
    eval_target_seeds: tuple[int, ...] = TARGET_GAP_SEEDS  # development rooms: nothing is scored on the evaluation set
    eval_frames_per_scene: int = 30
    eval_period_s: float = 1.0  # 30 frames 1 s apart: about one loop of each evaluation room
    half: bool = False  # store float16 parameters (half the file size)
    device: str = "cpu"
