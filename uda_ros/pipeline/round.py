"""One adaptation round, as both `uda-ros adapt` and the node graph's trainer run it.

From the posed adapt frames (images, label sets Y* / Y^MC / Y^IR, ground truth), the test frames and
the source model: the pseudo-labels are scored, a copy of the source model is fine-tuned per strategy
(side by side, pipeline/parallel_finetune.py), every model is evaluated on the test frames, and the
report is assembled (docs/CONTRACT.md section 4). The callers only gather the frames: the CLI from a
bag, the trainer from what arrived over DDS.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from uda_ros.eval import provenance
from uda_ros.mapping.config import MapConfig
from uda_ros.pipeline.config import AdaptConfig
from uda_ros.pipeline.parallel_finetune import Hooks, finetune_strategies
from uda_ros.pipeline.stages import (
    Evaluation,
    FinetuneData,
    confident_labels,
    evaluate_models,
    hit_fraction,
    instance_purity,
    pseudo_label_quality,
    train_config,
    write_run_report,
)


@dataclass
class RoundData:
    """The posed adapt frames of a round, index-aligned lists (a frame without a pose has no Y^MC and is
    neither trained on nor scored, so it is not here)."""

    images: list[np.ndarray]
    #: "pt" (Y*), "mc" (Y^MC), "ir_g", "ir_i" (Y^IR), "ir_3d" (Y^IR3D): one label image per entry of images.
    label_sets: dict[str, list[np.ndarray]]
    gts: list[np.ndarray | None]
    #: Instance ground truth per frame (for instance purity), or empty.
    instances: list[np.ndarray | None] = field(default_factory=list)
    #: Y^MC hit mask per frame (True = a real map hit, not the fill), None where unknown.
    hits: list[np.ndarray | None] = field(default_factory=list)
    #: Pixels of each frame that a 3D instance painted in Y^IR3D (with ir_3d only).
    instance_hits: list[np.ndarray] = field(default_factory=list)
    #: Map confidence per frame (uint8, RenderResult.confidence), for AdaptConfig.pseudo_weight "confidence".
    confidence: list[np.ndarray | None] = field(default_factory=list)
    #: Y^IR made with ground-truth instance masks (an upper bound, labelled as an oracle), or empty.
    oracle_sets: dict[str, list[np.ndarray]] = field(default_factory=dict)
    #: Labelled source-domain (rgb, ground truth) pairs every strategy also trains on (train/rehearsal.py).
    rehearsal: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)

    @property
    def scored(self) -> bool:
        """Every frame has ground truth, so the pseudo-labels can be scored."""
        return bool(self.gts) and all(g is not None for g in self.gts)


@dataclass
class RoundOutcome:
    report: dict[str, Any]
    #: strategy -> model (pt: the source model), in eval mode.
    models: dict[str, Any]
    evaluation: Evaluation
    data: RoundData
    #: strategy -> its fine-tuned checkpoint (with checkpoint_dir only).
    checkpoints: dict[str, Path] = field(default_factory=dict)

    def write(self, out: Path, figure_rows: int) -> Path:
        """report.json, report.md and the figures into out; returns report.json."""
        return write_run_report(out, self.report, images=self.data.images, label_sets=self.data.label_sets,
                                gts=self.data.gts, evaluation=self.evaluation, figure_rows=figure_rows)


def round_provenance(cfg: AdaptConfig, strategies: Sequence[str], *, settings: Mapping[str, Any],
                     inputs: Mapping[str, Any], map_config: MapConfig | None = None) -> dict[str, Any]:
    """report.json "provenance" of a round (eval/provenance.py): every resolved setting, by the config it
    belongs to: the method's (AdaptConfig), the map's, Y^MC rendering's, refinement's, the fine-tuning of
    each strategy, and the caller's own (settings: e.g. the graph's deploy mode); inputs: name -> path."""
    config = {"adapt": cfg, "map": map_config or MapConfig(voxel_size=cfg.voxel_size), "render": cfg.render,
              "refine": cfg.refine, "train": {s: train_config(cfg, s) for s in strategies if s != "pt"},
              "run": settings}
    return provenance.collect(config, inputs)


@dataclass(frozen=True)
class EvalFrames:
    """The frames every model of a round is evaluated on: (rgb, ground truth[, group]) tuples, read as
    they are evaluated; frames that name a group are also scored per group (outcome.evaluation.groups)."""

    frames: Iterable[tuple]
    #: How many there are (for the figure's spacing).
    count: int


@dataclass(frozen=True)
class ReportContext:
    """What a round's report records besides its results."""

    #: The caller's counts: "adapt", "integrated", and "lost" (frames the node graph gave up on).
    frames: Mapping[str, int]
    #: What the report's config records besides the strategies.
    config: Mapping[str, Any]
    #: The caller's stages before the round (segment, integrate, render, refine), in seconds.
    stage_timing: Mapping[str, float] = field(default_factory=dict)
    #: perf_counter at the start of the caller's stages, for timing_s.total (None: the round's start).
    started: float | None = None
    #: What the provenance records besides the AdaptConfig (round_provenance).
    settings: Mapping[str, Any] = field(default_factory=dict)
    inputs: Mapping[str, Any] = field(default_factory=dict)
    map_config: MapConfig | None = None


@dataclass(frozen=True)
class RoundCheckpoints:
    """Where a round keeps its fine-tuned models and what they start from.

    With dir, each fine-tuned model is saved to DIR/<strategy>.pt (with meta), one that exists is loaded
    instead of retrained, and an interrupted fine-tuning resumes from DIR/<strategy>.train.pt.
    start_models: {strategy: model} fine-tuned instead of the source model (continual rounds); "pt" stays
    the source model.
    """

    dir: Path | None = None
    meta: Mapping[str, Any] = field(default_factory=dict)
    start_models: Mapping[str, Any] = field(default_factory=dict)


def run_round(data: RoundData, test: EvalFrames, source_model, cfg: AdaptConfig, *,
              strategies: Sequence[str] | None = None, context: ReportContext,
              checkpoints: RoundCheckpoints = RoundCheckpoints(), hooks: Hooks = Hooks()) -> RoundOutcome:
    """Scores, fine-tunes (strategies, default cfg.strategies) and evaluates one round; returns its outcome."""
    from uda_ros.models.predictor import Predictor

    started = time.perf_counter() if context.started is None else context.started
    strategies = list(cfg.strategies if strategies is None else strategies)
    report: dict[str, Any] = {}
    per_class: dict[str, dict] = {"pseudo_labels": {}, "adapted": {}}
    if data.scored:
        report["pseudo_labels"], per_class["pseudo_labels"] = pseudo_label_quality(data.label_sets, data.gts)
        if data.oracle_sets:
            report["pseudo_labels_oracle"], _ = pseudo_label_quality(data.oracle_sets, data.gts)
        if data.instances and all(x is not None for x in data.instances):
            report["instance_purity"] = instance_purity(data.label_sets, data.instances, data.gts)

    t0 = time.perf_counter()
    models, saved = _fine_tune(data, source_model, cfg, [s for s in strategies if s != "pt"], checkpoints, hooks)
    timing = {"train": time.perf_counter() - t0}

    t0 = time.perf_counter()
    predictors = {s: Predictor(models[s], device=cfg.device) for s in ["pt", *[s for s in strategies if s != "pt"]]}
    evaluation = evaluate_models(predictors, test.frames, figure_rows=cfg.figure_rows,
                                 figure_every=max(1, test.count // cfg.figure_rows))
    timing["evaluate"] = time.perf_counter() - t0
    if evaluation.miou:
        report["adapted"] = {s: evaluation.miou[s] for s in strategies if s in evaluation.miou}
        per_class["adapted"] = evaluation.per_class
    report["per_class"] = per_class
    frames = context.frames
    report["frames"] = {"adapt": frames["adapt"], "test": evaluation.frames, "integrated": frames["integrated"],
                        "scored": len(data.gts) if data.scored else 0, "lost": frames.get("lost", 0)}
    known = [(h, g) for h, g in zip(data.hits, data.gts, strict=True) if h is not None] if data.hits else []
    if known:
        report["coverage"] = {"mc_hit": hit_fraction([h for h, _ in known], [g for _, g in known])}
    if data.instance_hits:
        report.setdefault("coverage", {})["ir_3d"] = hit_fraction(data.instance_hits, data.gts)
    report["config"] = {**context.config, "strategies": strategies}
    report["provenance"] = round_provenance(cfg, strategies, settings=context.settings, inputs=context.inputs,
                                            map_config=context.map_config)
    timing["total"] = time.perf_counter() - started
    report["timing_s"] = {k: round(v, 2) for k, v in {**context.stage_timing, **timing}.items()}
    return RoundOutcome(report, models, evaluation, data, saved)


def _fine_tune(data: RoundData, source_model, cfg: AdaptConfig, todo: list[str], checkpoints: RoundCheckpoints,
               hooks: Hooks) -> tuple[dict[str, Any], dict[str, Path]]:
    """({strategy: model}, pt the source model, {strategy: its checkpoint}) of the strategies in todo: loaded
    where checkpoints.dir holds one, fine-tuned (and saved there) otherwise."""
    from uda_ros.models.checkpoint import load_checkpoint, save_checkpoint

    models: dict[str, Any] = {"pt": source_model}
    saved: dict[str, Path] = {}
    model_name = getattr(source_model, "model_name", None)
    if checkpoints.dir is not None:
        checkpoints.dir.mkdir(parents=True, exist_ok=True)
        saved = {s: checkpoints.dir / f"{s}.pt" for s in todo}
        for s in [s for s in todo if saved[s].is_file()]:
            hooks.log(f"{s} already trained, loading {saved[s]}")
            models[s], _ = load_checkpoint(saved[s], model_name, device=cfg.device)
            todo.remove(s)
    train_sets = data.label_sets
    if cfg.pseudo_weight == "confidence" and todo:
        if len(data.confidence) != len(data.images):
            raise ValueError(f"pseudo_weight confidence: {len(data.confidence)} confidence images for "
                             f"{len(data.images)} keyframes")
        train_sets = confident_labels(data.label_sets, data.confidence, cfg.pseudo_threshold)
    trained = finetune_strategies(source_model, FinetuneData(data.images, train_sets, data.rehearsal), todo, cfg,
                                  workers=cfg.train_workers, hooks=hooks, checkpoint_dir=checkpoints.dir,
                                  start_models=checkpoints.start_models)
    models.update(trained)
    if checkpoints.dir is not None:
        for s, model in trained.items():
            save_checkpoint(model, saved[s], model_name=model_name, meta={"strategy": s, **checkpoints.meta})
            (checkpoints.dir / f"{s}.train.pt").unlink(missing_ok=True)
    return models, saved
