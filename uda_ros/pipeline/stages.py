"""Pipeline stages shared by the offline `uda-ros adapt` run and the ROS 2 nodes.

Both must give the same numbers on the same bag and seeds, so the glue between the core
modules (which refiner for which strategy, how a strategy's training set is built, how models
are evaluated) lives here once.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from uda_ros.constants import NUM_CLASSES
from uda_ros.eval.metrics import ConfusionMatrix
from uda_ros.frames import Frame
from uda_ros.pipeline.config import REFINED_SETS, TRAINING_LABELS, AdaptConfig, epochs_for
from uda_ros.refine.refine import RefineConfig

RefineFn = Callable[[Frame, np.ndarray], np.ndarray]


def build_segmenter(segmenter: str = "geometric", *, sam_checkpoint: Path | None = None, device: str = "cpu",
                    segmenter_options: Mapping[str, object] | None = None):
    """The promptable segmenter `segmenter`; segmenter_options go to its constructor (e.g. GeometricConfig fields)."""
    from uda_ros.refine.segmenters import make_segmenter

    kwargs = {"checkpoint": sam_checkpoint, "device": device} if segmenter == "sam" else {}
    kwargs.update(segmenter_options or {})
    return make_segmenter(segmenter, **kwargs)


class InformedMasks:
    """fn(frame, y_mc) -> (N, H, W) disjoint masks of the informed prompts, made once per frame for IR_I and the 3D
    instance layer both: asked again with the same frame and Y^MC objects, it returns the masks it made last."""

    def __init__(self, seg, refine: RefineConfig = RefineConfig()) -> None:
        self.seg, self.refine = seg, refine
        self._last: tuple[Frame, np.ndarray, np.ndarray] | None = None

    def __call__(self, frame: Frame, y_mc: np.ndarray) -> np.ndarray:
        from uda_ros.refine.refine import informed_masks

        if self._last is None or self._last[0] is not frame or self._last[1] is not y_mc:
            masks = informed_masks(frame.rgb, y_mc, self.seg, self.refine, depth=frame.depth,
                                   intrinsics=frame.intrinsics, instance_gt=frame.instance_gt)
            self._last = (frame, y_mc, masks)
        return self._last[2]


def make_refiners(sets: Iterable[str], segmenter: str = "geometric", *, sam_checkpoint: Path | None = None,
                  device: str = "cpu", refine: RefineConfig = RefineConfig(),
                  segmenter_options: Mapping[str, object] | None = None,
                  informed: InformedMasks | None = None) -> dict[str, RefineFn]:
    """{"ir_g": fn(frame, y_mc) -> Y^IR, "ir_i": ...} for the requested refined label sets.

    segmenter_options go to the segmenter's constructor (e.g. GeometricConfig fields); informed: the informed
    masks of a segmenter built already (build_segmenter), which the instance layer's masks share
    (instance_masker), so that IR_I and the layer prompt the segmenter once per frame.
    """
    sets = [s for s in sets if s in REFINED_SETS]
    if not sets:
        return {}
    from uda_ros.refine.refine import refine_grid, refine_informed

    if informed is None:
        informed = InformedMasks(build_segmenter(segmenter, sam_checkpoint=sam_checkpoint, device=device,
                                                 segmenter_options=segmenter_options), refine)
    seg = informed.seg

    def grid(frame: Frame, y_mc: np.ndarray) -> np.ndarray:
        return refine_grid(frame.rgb, y_mc, seg, refine, depth=frame.depth, intrinsics=frame.intrinsics,
                           instance_gt=frame.instance_gt)

    def informed_labels(frame: Frame, y_mc: np.ndarray) -> np.ndarray:
        return refine_informed(frame.rgb, y_mc, seg, refine, masks=informed(frame, y_mc))

    fns = {"grid": grid, "informed": informed_labels}
    return {n: fns[REFINED_SETS[n]] for n in sets}


def instance_masker(informed: InformedMasks) -> Callable[[Frame, np.ndarray], np.ndarray]:
    """fn(frame, y_mc) -> (H, W) uint16 image of the informed prompts' disjoint masks (k = mask k, 0 = none):
    the masks IR_I paints (the same InformedMasks), which the 3D instance layer lifts (mapping/instance_layer.py)."""
    from uda_ros.mapping.instance_layer import mask_image

    return lambda frame, y_mc: mask_image(informed(frame, y_mc))


def strategy_dataset(images: list[np.ndarray], labels: Mapping[str, list[np.ndarray]], strategy: str,
                     size: tuple[int, int] | None = None, input_norm: str = "imagenet",
                     rehearsal: Sequence[tuple[np.ndarray, np.ndarray]] = ()):
    """The training set of one strategy: each image once per label set it trains on, at `size`,
    normalised as `input_norm` (the model's), and each rehearsal (rgb, ground truth) pair as often.

    Interleaved so that IR_GI shows each image with both label sets within one epoch; rehearsal pairs
    repeat per label set so that they are the same share of every strategy's steps.
    """
    from uda_ros.train.datasets import LabeledImages, resize_pair
    from uda_ros.train.transforms import train_transform

    sets = TRAINING_LABELS[strategy]
    pairs = [resize_pair(images[i], labels[s][i], size) for i in range(len(images)) for s in sets]
    # Without a training size, source frames take the keyframes' size, so that they batch together.
    rehearse_size = size or (tuple(images[0].shape[1::-1]) if images else None)
    pairs += [resize_pair(rgb, gt, rehearse_size) for rgb, gt in rehearsal for _ in sets]
    return LabeledImages([x for x, _ in pairs], [y for _, y in pairs], train_transform(input_norm=input_norm))


def train_config(cfg: AdaptConfig, strategy: str):
    """The TrainConfig that fine-tunes `strategy` (also what report.json's provenance records)."""
    from uda_ros.train.config import TrainConfig

    return TrainConfig(lr=cfg.lr, batch_size=cfg.batch_size, epochs=epochs_for(strategy, cfg.epochs), seed=cfg.seed,
                       freeze_batchnorm=cfg.freeze_batchnorm, loss=cfg.loss)


def confident_labels(label_sets: Mapping[str, list[np.ndarray]], confidence: Sequence[np.ndarray | None],
                     threshold: float) -> dict[str, list[np.ndarray]]:
    """The pseudo-label sets with 0 (ignored by the loss) where the frame's map confidence is below
    threshold * 255; Y* ("pt") is the network's own and stays as it is. A frame without a confidence image
    of its size is an error: weighting some frames and not others would be a silent mix."""
    keep = []
    for i, conf in enumerate(confidence):
        shape = next(iter(label_sets.values()))[i].shape
        if conf is None or conf.shape != shape:
            raise ValueError(f"pseudo_weight confidence: keyframe {i} has no confidence image of size {shape}")
        keep.append(conf >= np.float32(threshold) * 255)
    return {name: labels if name == "pt" else [np.where(k, y, 0).astype(y.dtype)
                                               for y, k in zip(labels, keep, strict=True)]
            for name, labels in label_sets.items()}


@dataclass(frozen=True)
class FinetuneData:
    """What the strategies of a round fine-tune on: (RGB, pseudo-label) pairs and rehearsal pairs."""

    images: Sequence[np.ndarray]
    #: Label set name ("mc", "ir_g", "ir_i", ...) -> one label image per entry of images.
    label_sets: Mapping[str, Sequence[np.ndarray]]
    #: Labelled source-domain (rgb, ground truth) pairs trained on beside them (train/rehearsal.py).
    rehearsal: Sequence[tuple[np.ndarray, np.ndarray]] = ()


def finetune(model, data: FinetuneData, strategy: str, cfg: AdaptConfig, *, checkpoint_path: Path | None = None,
             progress: bool = True, log=print, on_batch=None):
    """Fine-tunes `model` in place for one strategy on `data`; returns it in eval mode.

    The model keeps its class layout and input normalisation (models/registry.py).
    """
    from uda_ros.models.registry import input_norm_of
    from uda_ros.train.trainer import TrainCheckpoint, train

    # Fine-tune at the resolution the network was trained at, with its input normalisation.
    dataset = strategy_dataset(list(data.images), data.label_sets, strategy, getattr(model, "input_size", None),
                               input_norm_of(model), data.rehearsal)
    train(model, dataset, train_config(cfg, strategy), device=cfg.device, progress=progress,
          checkpoint=None if checkpoint_path is None else TrainCheckpoint(checkpoint_path), log=log, on_batch=on_batch)
    return model.eval()


@dataclass
class Evaluation:
    """mIoU % per model on labelled test frames, per-class IoUs and a few rows for a figure."""

    miou: dict[str, float] = field(default_factory=dict)
    per_class: dict[str, dict[str, float]] = field(default_factory=dict)
    figure_rows: list[dict[str, np.ndarray]] = field(default_factory=list)
    frames: int = 0
    #: group -> model -> mIoU %, for frames that named a group (e.g. the rooms seen so far, or not yet).
    groups: dict[str, dict[str, float]] = field(default_factory=dict)


def evaluate_models(predictors: Mapping[str, object], frames: Iterable[tuple], *,
                    figure_rows: int = 4, figure_every: int = 1) -> Evaluation:
    """Runs every predictor on every (rgb, ground truth[, group]) that has ground truth and accumulates one
    confusion per model, and one per model and group for frames that name a group (not None)."""
    cms = {name: ConfusionMatrix() for name in predictors}
    grouped: dict[str, dict[str, ConfusionMatrix]] = {}
    result = Evaluation()
    for i, (rgb, gt, *group) in enumerate(frames):
        if gt is None:
            continue
        preds = {name: p.predict(rgb) for name, p in predictors.items()}
        key = group[0] if group else None
        if key is not None and key not in grouped:
            grouped[key] = {n: ConfusionMatrix() for n in predictors}
        for name, pred in preds.items():
            cms[name].update(pred, gt)
            if key is not None:
                grouped[key][name].update(pred, gt)
        if i % figure_every == 0 and len(result.figure_rows) < figure_rows:
            result.figure_rows.append({"rgb": rgb, **{n.upper(): p for n, p in preds.items()}, "GT": gt})
        result.frames += 1
    for name, cm in cms.items():
        if cm.counts.sum():
            result.miou[name] = round(cm.miou(), 2)
            result.per_class[name] = cm.per_class()
    result.groups = {g: {n: round(cm.miou(), 2) for n, cm in per.items() if cm.counts.sum()} for g, per in grouped.items()}
    return result


def pseudo_label_quality(label_sets: Mapping[str, list[np.ndarray]], gts: list[np.ndarray]
                         ) -> tuple[dict[str, float], dict[str, dict[str, float]]]:
    """mIoU % and per-class IoU of each pseudo-label set against ground truth."""
    miou, per_class = {}, {}
    for name, labels in label_sets.items():
        cm = ConfusionMatrix()
        for y, gt in zip(labels, gts, strict=True):
            cm.update(y, gt)
        miou[name] = round(cm.miou(), 2)
        per_class[name] = cm.per_class()
    return miou, per_class


def instance_purity(label_sets: Mapping[str, list[np.ndarray]], instances: list[np.ndarray], gts: list[np.ndarray]
                    ) -> dict[str, dict[str, float]]:
    """Per label set, how whole the ground-truth instances are (a diagnostic of what refinement can fix).

    Counted per (frame, instance) with ground-truth class 1..40 (instance id 0 = none; the true
    class is the instance's majority ground truth): "purity" is the area-weighted share of instance
    pixels holding the instance's majority label (0 counts as a label), "wrong" the share of
    instances whose majority label is not the true class, both in percent. Refinement paints one
    class per mask, so it can raise purity but cannot fix an instance that is wrong as a whole.
    """
    n = NUM_CLASSES
    totals = {name: np.zeros(3, np.int64) for name in label_sets}  # majority pixels, area, wrong instances
    count = 0
    for i, (inst, gt) in enumerate(zip(instances, gts, strict=True)):
        ids, inv = np.unique(inst.ravel(), return_inverse=True)
        true_counts = np.bincount(inv * n + np.clip(gt.ravel(), 0, n - 1), minlength=ids.size * n).reshape(-1, n)
        true_counts[:, 0] = 0
        keep = (ids > 0) & (true_counts.max(1) > 0)
        true_class = true_counts.argmax(1)[keep]
        count += int(keep.sum())
        for name, labels in label_sets.items():
            c = np.bincount(inv * n + labels[i].ravel(), minlength=ids.size * n).reshape(-1, n)[keep]
            totals[name] += (int(c.max(1).sum()), int(c.sum()), int((c.argmax(1) != true_class).sum()))
    return {name: {"purity": round(100.0 * t[0] / max(t[1], 1), 2), "wrong": round(100.0 * t[2] / max(count, 1), 2),
                   "instances": count} for name, t in totals.items()}


def hit_fraction(hits: list[np.ndarray], gts: list[np.ndarray | None]) -> float:
    """Share of scored pixels (ground truth 1..40, or every pixel without ground truth) with a real map hit."""
    hit = total = 0
    for h, gt in zip(hits, gts, strict=True):
        scored = h if gt is None else h[(gt >= 1) & (gt < NUM_CLASSES)]
        hit, total = hit + int(np.count_nonzero(scored)), total + scored.size
    return round(hit / total, 4) if total else 0.0


def write_run_report(out: Path, report: dict, *, images: list[np.ndarray], label_sets: Mapping[str, list[np.ndarray]],
                     gts: list[np.ndarray | None], evaluation: Evaluation, figure_rows: int = 4) -> Path:
    """report.json, report.md and the figures beside them (docs/CONTRACT.md section 4); returns report.json.

    The arrays behind the label grids go to figure_rows.npz, from which `uda-ros table` composes
    one grid across scenes.

    `report` holds the results (pseudo_labels, adapted, per_class, frames, config, timing_s) already.
    """
    from uda_ros.eval.figure_rows import save_figure_rows
    from uda_ros.eval.figures import label_grid, round_curves, strategy_bars
    from uda_ros.eval.report import render_markdown, write_text
    from uda_ros.io.atomic import write_json

    out.mkdir(parents=True, exist_ok=True)
    figures = []
    rows = {"pseudo_labels": _pseudo_label_rows(images, label_sets, gts, figure_rows) if images else [],
            "adapted": evaluation.figure_rows}
    if rows["pseudo_labels"]:
        figures.append(label_grid(rows["pseudo_labels"], out / "pseudo_labels.png",
                                  title="Adapt frames: rgb | Y* | Y^MC | Y^IR | GT").name)
    if rows["adapted"]:
        figures.append(label_grid(rows["adapted"], out / "adapted.png",
                                  title="Test frames: prediction of each adapted model").name)
    save_figure_rows(out / "figure_rows.npz", rows)
    groups = {name: report[key] for key, name in (("pseudo_labels", "pseudo-labels"), ("adapted", "adapted"))
              if report.get(key)}
    if groups:
        figures.append(strategy_bars(groups, out / "miou.png", title="mIoU per strategy").name)
    if report.get("rounds"):
        figures.append(round_curves(report["rounds"], out / "rounds.png", title="mIoU after each round").name)
    path = write_json(out / "report.json", report)
    write_text(out / "report.md", render_markdown(report, figures))
    return path


def _pseudo_label_rows(images, label_sets, gts, n_rows: int) -> list[dict[str, np.ndarray]]:
    titles = {"pt": "Y*", "mc": "Y^MC", "ir_g": "Y^IR grid", "ir_i": "Y^IR informed", "ir_3d": "Y^IR3D"}
    step = max(1, len(images) // n_rows)
    rows = []
    for i in range(0, len(images), step)[:n_rows]:
        row = {"rgb": images[i], **{titles.get(k, k): v[i] for k, v in label_sets.items()}}
        if gts[i] is not None:
            row["GT"] = gts[i]
        rows.append(row)
    return rows
