"""trainer_node's parameters: its own, and the method's settings (AdaptParams, AdaptConfig's defaults)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from uda_ros.constants import (TOPIC_INSTANCE_GT, TOPIC_MODEL_UPDATE, TOPIC_MULTIVIEW,
                               TOPIC_PREDICTION, TOPIC_REFINED_GRID, TOPIC_REFINED_INFORMED, TOPIC_REFINED_INSTANCE3D,
                               TOPIC_SEMANTIC_GT)
from uda_ros.graph import TOPIC_MODEL_CHUNKS
from uda_ros.graph.params import RUN_DIR, FaultParams, NodeParams, StreamParams, param
from uda_ros.graph.params.color import ColorInputParams
from uda_ros.graph.trainer_round import publishes, round_sets
from uda_ros.pipeline.config import AdaptConfig

#: The trainer's parameters that are the method's settings (pipeline/config.py owns their defaults).
PARAMETERS = {
    "strategy": "strategy whose model the segmentation node gets (when `deploy` says): mc, ir_g, ir_i, ir_gi, ir_3d, "
                "ir_g3d",
    "strategies": "strategies trained (pt: the source model as is) and evaluated in every round (report.json)",
    "epochs": "fine-tuning epochs (ir_gi runs half)",
    "lr": "learning rate (Adam)",
    "batch_size": "batch size",
    "freeze_batchnorm": "keep BatchNorm statistics frozen while fine-tuning (batch 4 of one room is one view's)",
    "loss": "fine-tuning loss: ce or softmax_ce (the paper's code)",
    "seed": "training seed",
    "device": "torch device: cpu or cuda",
    "train_workers": "processes fine-tuning strategies side by side (0: one per strategy up to one per CPU core)",
    "figure_rows": "rows per figure of the report",
    "pseudo_weight": "none (every pseudo-label pixel counts) or confidence (pixels whose map confidence on "
                     "/uda/labels/multiview/confidence is below pseudo_threshold are ignored; docs/ADAPTATION.md)",
    "pseudo_threshold": "with pseudo_weight confidence: the confidence (0..1) a pixel needs",
}

_TYPES = {f.name: f.type for f in dataclasses.fields(AdaptConfig)}
_DEFAULTS = AdaptConfig()


@dataclass(frozen=True)
class AdaptParams(dataclasses.make_dataclass(
        "AdaptFields", [(name, _TYPES[name], param(getattr(_DEFAULTS, name), text)) for name, text in PARAMETERS.items()],
        bases=(NodeParams,), frozen=True)):
    """AdaptConfig's fields named in PARAMETERS as parameters, each default AdaptConfig's."""

    def check(self) -> None:
        round_sets(self.adapt)  # AdaptConfig checks the values; a strategy the graph cannot train fails here

    @property
    def adapt(self) -> AdaptConfig:
        return AdaptConfig(**{name: getattr(self, name) for name in PARAMETERS})


@dataclass(frozen=True)
class TrainerParams(StreamParams, FaultParams, ColorInputParams, AdaptParams):
    """Collects the training pairs, fine-tunes per round, hands the deployed model over, writes the report."""

    run_dir: str = param(RUN_DIR, "run directory: report.json, report.md; state in RUN_DIR/trainer")
    model: str = param("", "source checkpoint every strategy is fine-tuned from (empty: the committed default)")
    prediction_topic: str = param(TOPIC_PREDICTION, "Y* of the current model")
    semantic_gt_topic: str = param(TOPIC_SEMANTIC_GT, "mono8 ground truth (evaluation only)")
    instance_gt_topic: str = param(TOPIC_INSTANCE_GT, "16UC1 instance ids (evaluation only: report.json "
                                                      "instance_purity)")
    multiview_topic: str = param(TOPIC_MULTIVIEW, "Y^MC")
    grid_topic: str = param(TOPIC_REFINED_GRID, "Y^IR grid")
    informed_topic: str = param(TOPIC_REFINED_INFORMED, "Y^IR informed")
    instance3d_topic: str = param(TOPIC_REFINED_INSTANCE3D, "Y^IR3D (strategies ir_3d, ir_g3d)")
    model_update_topic: str = param(TOPIC_MODEL_UPDATE, "where new checkpoint paths are published")
    model_chunks_topic: str = param(TOPIC_MODEL_CHUNKS, "where new checkpoints' bytes go, in chunks (for "
                                                        "segmentation nodes on other hosts)")
    model_chunk_kb: int = param(1024, "bytes per chunk on model_chunks_topic, in KiB")
    sync_capacity: int = param(30, "messages buffered per topic while waiting for the rest of a frame")
    label_timeout_s: float = param(60.0, "a round trains once no label arrived for this long")
    frame_grace_s: float = param(5.0, "after this long a round stops waiting for keyframes whose colour/Y* were "
                                      "never stored")
    test_bag: str = param("", "score every round on this bag read from disk, with its rooms (an experiment's second "
                              "walk, run_graph.sh --rounds-every: BAG2; empty: the test frames received so far)")
    source_test_bags: tuple[str, ...] = param((), "source-domain bags every round's models are also scored on, their "
                                                  "frames pooled (forgetting: run_graph.sh makes them; empty: none)")
    source_replay: int = param(0, "labelled source-domain frames every round also fine-tunes on, against forgetting "
                                  "(0: none; picked evenly from source_replay_bags; run_graph.sh --source-replay)")
    source_replay_bags: tuple[str, ...] = param((), "bags of labelled source-domain frames (e.g. rooms the source "
                                                    "model was trained on) to rehearse with")
    deploy: str = param("final", "when the deployed strategy's model goes to the segmentation node: final (after the "
                                 "final round: the map takes Y* of the source model all along), every_round (later Y* "
                                 "come from adapted models: a self-training loop) or never")
    torch_threads: int = param(0, "torch intra-op threads (0: torch's default)")

    def check(self) -> None:
        publishes(self.deploy, final=True)  # raises for an unknown deploy
        if self.model_chunk_kb <= 0:
            raise ValueError(f"model_chunk_kb must be positive, got {self.model_chunk_kb}")
        if self.source_replay < 0:
            raise ValueError(f"source_replay must be >= 0, got {self.source_replay}")
