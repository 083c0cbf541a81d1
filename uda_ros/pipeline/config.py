"""The method's settings, in one class: what `uda-ros adapt` and the node graph's trainer share.

Each default has its home here or in the config of the module that uses it (MapConfig, RenderConfig,
RefineConfig), which these fields take theirs from; the CLI flags, the nodes' parameters and
config/uda_ros.yaml take theirs from these (test/test_config_defaults.py checks the YAML).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from uda_ros.constants import LOSSES, OPTIONAL_STRATEGIES, STRATEGIES
from uda_ros.errors import InputError, check_all
from uda_ros.mapping.config import MC_FILL_MODES, MapConfig, RenderConfig
from uda_ros.refine.refine import RefineConfig

#: Which pseudo-label sets each strategy trains on (pt trains on nothing).
TRAINING_LABELS: dict[str, tuple[str, ...]] = {"mc": ("mc",), "ir_g": ("ir_g",), "ir_i": ("ir_i",),
                                                "ir_gi": ("ir_g", "ir_i"), "ir_3d": ("ir_3d",), "ir_g3d": ("ir_g", "ir_3d")}
#: The 3D instance layer's label set (Y^IR3D), made when a strategy trains on it.
INSTANCE_SET = "ir_3d"
#: Refined label sets and the prompting strategy that makes each.
REFINED_SETS = {"ir_g": "grid", "ir_i": "informed"}
SEGMENTERS = ("geometric", "sam", "oracle")
#: How fine-tuning treats doubtful pseudo-label pixels: "none" trusts every pixel (the paper), "confidence"
#: ignores those whose map confidence (RenderResult.confidence) is below AdaptConfig.pseudo_threshold.
PSEUDO_WEIGHTS = ("none", "confidence")
DEVICES = ("cpu", "cuda")


def label_sets_needed(strategies) -> list[str]:
    """Refined label sets (ir_g, ir_i) that training or pseudo-label evaluation of `strategies` needs."""
    wanted = {s for strategy in strategies for s in TRAINING_LABELS.get(strategy, ())} | set(strategies)
    return [n for n in REFINED_SETS if n in wanted]


def needs_instances(strategies) -> bool:
    """Whether training `strategies` needs Y^IR3D, so the 3D instance layer."""
    return any(INSTANCE_SET in TRAINING_LABELS.get(s, ()) for s in strategies)


def epochs_for(strategy: str, epochs: int) -> int:
    """A strategy of two label sets (IR_GI, IR_G3D) sees every image twice per epoch, so it runs half the epochs."""
    return max(1, epochs // 2) if len(TRAINING_LABELS.get(strategy, ())) > 1 else epochs


@dataclass(frozen=True)
class AdaptConfig:
    """Pseudo-labels, fine-tuning and evaluation of one adaptation round (the paper's recipe by default).

    Invalid values raise InputError (one line) when the config is made.
    """

    #: Strategies fine-tuned (pt: the source model as is) and evaluated.
    strategies: tuple[str, ...] = STRATEGIES
    #: Node graph: the strategy whose model the segmentation node gets after each round (online rounds
    #: train only this one; the final round trains `strategies` too).
    strategy: str = "ir_gi"
    voxel_size: float = MapConfig.voxel_size
    mc_fill: str = RenderConfig.fill
    segmenter: str = "geometric"
    sam_checkpoint: Path | None = None
    grid_spacing: int = RefineConfig.grid_spacing
    min_area_frac: float = RefineConfig.min_area_frac
    min_majority: float = RefineConfig.min_majority
    min_labelled: float = RefineConfig.min_labelled
    # The paper's fine-tuning: Adam, lr 1e-5, batch 4, 10 epochs (IR_GI 5, epochs_for).
    epochs: int = 10
    lr: float = 1e-5
    batch_size: int = 4
    #: BatchNorm statistics frozen while fine-tuning: 4 consecutive frames of one room are one view's
    #: statistics, not the domain's (docs/ADAPTATION.md).
    freeze_batchnorm: bool = True
    loss: str = "ce"  # "ce", or "softmax_ce" (the paper's code; train/trainer.py)
    seed: int = 0
    device: str = "cpu"
    #: Processes fine-tuning strategies side by side; 0 = one per strategy up to one per CPU core.
    train_workers: int = 0
    #: Without a test sequence: the first adapt_fraction of the frames adapt, the rest test.
    adapt_fraction: float = 0.8
    figure_rows: int = 4
    #: PSEUDO_WEIGHTS; "none" until fine-tuning on development rooms says otherwise (docs/ADAPTATION.md).
    pseudo_weight: str = "none"
    #: With pseudo_weight "confidence": pixels whose confidence is below this share of 255 are ignored.
    pseudo_threshold: float = 0.5

    def __post_init__(self) -> None:
        object.__setattr__(self, "strategies", tuple(self.strategies))
        known = STRATEGIES + OPTIONAL_STRATEGIES
        unknown = [s for s in self.strategies if s not in known]
        if unknown or not self.strategies:
            raise InputError(f"strategies: unknown or empty '{','.join(unknown)}' (choose from {','.join(known)})")
        if self.strategy not in TRAINING_LABELS:
            raise InputError(f"strategy: {self.strategy!r} cannot be deployed (choose from {', '.join(TRAINING_LABELS)})")
        check_all({
            f"voxel size must be > 0, got {self.voxel_size}": self.voxel_size > 0,
            f"epochs must be >= 1, got {self.epochs}": self.epochs >= 1,
            f"lr must be > 0, got {self.lr}": self.lr > 0,
            f"batch size must be >= 1, got {self.batch_size}": self.batch_size >= 1,
            f"train workers must be >= 0, got {self.train_workers}": self.train_workers >= 0,
            f"adapt fraction must be in (0, 1], got {self.adapt_fraction}": 0 < self.adapt_fraction <= 1,
            f"mc fill must be one of {', '.join(MC_FILL_MODES)}, got {self.mc_fill!r}": self.mc_fill in MC_FILL_MODES,
            f"loss: unknown {self.loss!r} (choose from {', '.join(LOSSES)})": self.loss in LOSSES,
            f"segmenter: unknown {self.segmenter!r} (choose from {', '.join(SEGMENTERS)})":
                self.segmenter in SEGMENTERS,
            f"device must be cpu or cuda, got {self.device!r}": self.device in DEVICES,
            f"pseudo weight: unknown {self.pseudo_weight!r} (choose from {', '.join(PSEUDO_WEIGHTS)})":
                self.pseudo_weight in PSEUDO_WEIGHTS,
            f"pseudo threshold must be in [0, 1], got {self.pseudo_threshold}": 0 <= self.pseudo_threshold <= 1,
        })

    def to_dict(self) -> dict[str, Any]:
        """The settings as report.json's config records them (JSON types)."""
        return {k: (str(v) if isinstance(v, Path) else list(v) if isinstance(v, tuple) else v)
                for k, v in asdict(self).items()}

    @property
    def refine(self) -> RefineConfig:
        return RefineConfig(grid_spacing=self.grid_spacing, min_area_frac=self.min_area_frac,
                            min_majority=self.min_majority, min_labelled=self.min_labelled)

    @property
    def render(self) -> RenderConfig:
        return RenderConfig(fill=self.mc_fill)

    def round_strategies(self) -> tuple[str, ...]:
        """Strategies a graph round trains and reports: every one asked for and the deployed one (each round,
        so that continual rounds carry every strategy's model on and the per-round curves have them all)."""
        return tuple(dict.fromkeys((*self.strategies, self.strategy)))

    def label_sets(self) -> list[str]:
        """Pseudo-label sets a graph round needs per keyframe besides Y* ("pt"): mc, the refined ones and Y^IR3D."""
        strategies = self.round_strategies()
        return ["mc", *label_sets_needed(strategies), *([INSTANCE_SET] if needs_instances(strategies) else [])]
