"""`uda-ros adapt`: the whole method offline on one bag (docs/CONTRACT.md sections 3-4).

Pass 1 streams the adapt frames: the network (or a label topic) gives Y*, which is fused with
depth and pose into the semantic TSDF. Pass 2 streams them again: Y^MC is rendered from the
finished map at each pose and refined into Y^IR; with ir_3d, each frame's informed masks are lifted
into the 3D instance layer through the rendered depth, and once every frame is lifted each frame's
masks are painted with their instances' classes (Y^IR3D). Then one copy of the source model is fine-tuned
per strategy and every model is evaluated on the test frames (pipeline/round.py, as the node graph's
trainer does).
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from uda_ros.errors import InputError
from uda_ros.frames import Frame
from uda_ros.io.bag_reader import BagReader
from uda_ros.io.split import adapt_count
from uda_ros.io.topics import BagTopics
from uda_ros.pipeline.config import REFINED_SETS, AdaptConfig, label_sets_needed
from uda_ros.pipeline.round import RoundData, round_provenance, run_round
from uda_ros.pipeline.stages import build_segmenter, instance_masker, make_refiners


@dataclass
class AdaptRun:
    """One `uda-ros adapt` run: what it reads and writes, and the method's settings (config)."""

    bag: Path
    out: Path
    config: AdaptConfig = field(default_factory=AdaptConfig)
    test_bag: Path | None = None
    labels_topic: str | None = None
    model: Path | None = None  # checkpoint; None = the committed default
    input_norm: str | None = None  # for a checkpoint that does not say; None = stored / format default
    save_models: bool = False  # write OUT/models/<strategy>.pt for every fine-tuned strategy
    save_format: str = "uda_ros"  # "uda_ros" or "reference" (loads in the paper's code)
    topics: BagTopics = field(default_factory=BagTopics)
    force: bool = False  # replace whatever is at `out` (default: only a run directory of this project)

    def validate(self) -> None:
        from uda_ros.models.registry import INPUT_NORMS, SAVE_FORMATS

        if self.save_format not in SAVE_FORMATS:
            raise InputError(f"--save-format: unknown {self.save_format!r} (choose from {', '.join(SAVE_FORMATS)})")
        if self.input_norm is not None and self.input_norm not in INPUT_NORMS:
            raise InputError(f"--input-norm: unknown {self.input_norm!r} (choose from {', '.join(INPUT_NORMS)})")


class Stopwatch:
    """Accumulated wall time per stage, for report.json timing_s."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}

    def add(self, stage: str, t0: float) -> None:
        self.seconds[stage] = self.seconds.get(stage, 0.0) + time.perf_counter() - t0


def _take(reader: BagReader, frames: range, desc: str) -> Iterator[Frame]:
    """Frames of `reader` whose index is in `frames` (a contiguous range), streamed with a progress bar."""
    it = itertools.islice(iter(reader), frames.start, frames.stop)
    return tqdm(it, total=len(frames), desc=desc, unit="frame")


def run_adapt(run: AdaptRun) -> dict[str, Any]:
    """Runs every requested strategy and writes report.json, report.md and figures into run.out."""
    import torch

    from uda_ros.mapping.instance_layer import InstanceConfig, InstanceLayer, InstanceMemoryError
    from uda_ros.mapping.label_renderer import LabelRenderer
    from uda_ros.mapping.semantic_tsdf import MapMemoryError, SemanticTSDF, valid_pose
    from uda_ros.models.checkpoint import check_reference_format, default_checkpoint_path, load_checkpoint
    from uda_ros.models.predictor import Predictor
    from uda_ros.models.registry import input_norm_of, num_outputs

    from uda_ros.io import outputs
    from uda_ros.io.atomic import atomic_path

    run.validate()
    cfg = run.config
    model_path = Path(run.model) if run.model else default_checkpoint_path()
    outputs.check_out(run.out, outputs.RUN, inputs=(run.bag, run.test_bag, model_path, cfg.sam_checkpoint),
                      force=run.force)
    torch.manual_seed(cfg.seed)
    clock = Stopwatch()
    t_total = time.perf_counter()
    gt_topic = run.topics.semantic_gt
    extra = [run.labels_topic] if run.labels_topic and run.labels_topic != gt_topic else []
    reader = BagReader(run.bag, run.topics, label_topics=extra)
    if run.labels_topic == gt_topic and not reader.has_semantic_gt:
        raise InputError(f"{run.bag}: --labels-topic {run.labels_topic} is not in the bag")
    if run.test_bag is not None:
        test_reader = BagReader(run.test_bag, run.topics)
        adapt_idx, test_idx = range(len(reader)), range(len(test_reader))
    else:
        test_reader = reader
        n_adapt = adapt_count(len(reader), cfg.adapt_fraction)
        adapt_idx, test_idx = range(n_adapt), range(n_adapt, len(reader))
    if len(adapt_idx) == 0:
        raise InputError(f"{run.bag}: no frames to adapt on")
    if run.labels_topic is not None and (n := reader.message_count(run.labels_topic)) < len(adapt_idx):
        # Checked here, before any work: a frame without Y* could be neither mapped nor trained on.
        raise InputError(f"{run.bag}: --labels-topic {run.labels_topic} has {n} messages for {len(adapt_idx)} adapt "
                         "frames; it must label every frame")
    # A voxel size at which one frame cannot fit in the map's memory budget is refused before the work.
    tsdf = SemanticTSDF(map_config(cfg))
    first = next((f for f in itertools.islice(iter(reader), adapt_idx.start, adapt_idx.stop) if f.pose is not None), None)
    try:
        if first is not None:
            tsdf.check_frame_fits(first)
    except MapMemoryError as exc:
        raise InputError(f"{run.bag}: --voxel-size {cfg.voxel_size:g}: {exc}") from None

    source_model, model_meta = load_checkpoint(model_path, device=cfg.device, input_norm=run.input_norm)
    if run.save_models and run.save_format == "reference":  # refused before any work
        check_reference_format(source_model.model_name, num_outputs(source_model), input_norm_of(source_model),
                               source=str(model_path))
    predictor = Predictor(source_model, device=cfg.device)

    def y_star(frame: Frame) -> np.ndarray:
        if run.labels_topic is None:
            return predictor.predict(frame.rgb)
        labels = frame.semantic_gt if run.labels_topic == gt_topic else frame.labels.get(run.labels_topic)
        if labels is None:  # as many messages as frames, but not one for this frame's stamp
            raise InputError(f"{run.bag}: frame at {frame.stamp_ns} ns has no {run.labels_topic} message "
                             "(--labels-topic must label every frame)")
        return labels

    # Pass 1: Y* for every adapt frame, fused into the map. Y* is kept (uint8, small) for pass 2.
    # The map's memory (storage, growth, integration) is bounded by its budget; a voxel size at which
    # one frame cannot fit is refused here, before the work, and a map that outgrows the budget later
    # stops the run with one line (MapMemoryError), its memory never beyond the budget.
    try:
        y_stars: list[np.ndarray] = []
        integrated = 0
        for frame in _take(reader, adapt_idx, "segment+integrate"):
            t0 = time.perf_counter()
            y_stars.append(y_star(frame))
            clock.add("segment", t0)
            t0 = time.perf_counter()
            integrated += bool(tsdf.integrate_frame(frame, y_stars[-1]))
            clock.add("integrate", t0)
    except MapMemoryError as exc:
        raise InputError(f"{run.bag}: --voxel-size {cfg.voxel_size:g}: {exc}") from None

    # Pass 2: Y^MC rendered from the finished map at each pose, refined into Y^IR. A frame without a
    # valid pose has no view of the map, so no Y^MC: it is neither trained on nor scored (for no set).
    refined = label_sets_needed(cfg.strategies)
    instances = "ir_3d" in cfg.strategies
    seg = (build_segmenter(cfg.segmenter, sam_checkpoint=cfg.sam_checkpoint, device=cfg.device)
           if refined or instances else None)
    refiners = make_refiners(refined, cfg.segmenter, refine=cfg.refine, seg=seg)
    layer = InstanceLayer(InstanceConfig(voxel_size=cfg.voxel_size)) if instances else None
    masker = instance_masker(seg, cfg.refine) if instances else None
    lifted: list[tuple[np.ndarray, np.ndarray]] = []  # (mask image, instance of each mask) per posed frame
    oracles = (make_refiners(list(REFINED_SETS), "oracle", refine=cfg.refine)
               if reader.has_instance_gt and reader.has_semantic_gt and cfg.segmenter != "oracle" else {})
    renderer = LabelRenderer(tsdf, cfg.render)
    data = RoundData(images=[], label_sets={"pt": [], "mc": [], **{n: [] for n in refiners}}, gts=[],
                     oracle_sets={n: [] for n in oracles})
    for i, frame in enumerate(_take(reader, adapt_idx, "render+refine")):
        if not valid_pose(frame.pose):
            continue
        t0 = time.perf_counter()
        rendered = renderer.render(frame.intrinsics, frame.pose)
        y_mc = rendered.labels
        data.label_sets["pt"].append(y_stars[i])
        data.label_sets["mc"].append(y_mc)
        data.hits.append(rendered.hit)
        data.confidence.append(rendered.confidence)
        clock.add("render", t0)
        t0 = time.perf_counter()
        for name, refine in refiners.items():
            data.label_sets[name].append(refine(frame, y_mc))
        clock.add("refine", t0)
        if layer is not None:
            t0 = time.perf_counter()
            masks = masker(frame, y_mc)
            try:
                lifted.append((masks, layer.lift(masks, rendered.depth, frame.intrinsics, frame.pose)))
            except InstanceMemoryError as exc:
                raise InputError(f"{run.bag}: --voxel-size {cfg.voxel_size:g}: {exc}") from None
            clock.add("instances", t0)
        for name, refine in oracles.items():
            data.oracle_sets[name].append(refine(frame, y_mc))
        data.images.append(frame.rgb)
        data.gts.append(frame.semantic_gt)
        data.instances.append(frame.instance_gt)

    if layer is not None:
        t0 = time.perf_counter()
        classes = layer.instance_classes(tsdf)
        data.label_sets["ir_3d"] = []
        for (masks, ids), y_mc in zip(lifted, data.label_sets["mc"], strict=True):
            y_3d, painted = layer.paint(masks, ids, classes, y_mc)
            data.label_sets["ir_3d"].append(y_3d)
            data.instance_hits.append(painted)
        clock.add("instances", t0)

    outcome = run_round(data, ((f.rgb, f.semantic_gt) for f in _take(test_reader, test_idx, "evaluate")),
                        len(test_idx), source_model, cfg, frames={"adapt": len(adapt_idx), "integrated": integrated},
                        config={**_config_dict(run, model_path, model_meta, source_model),
                                **({"instance_layer": layer.cfg.to_dict()} if layer is not None else {})},
                        stage_timing=clock.seconds, started=t_total, settings=_settings(run),
                        inputs=_inputs(run, model_path), map_config=tsdf.cfg)
    # The run directory is written beside `out` and then replaces it whole: no file of an older run stays.
    with atomic_path(run.out, owned=outputs.owned_by(outputs.RUN, run.force)) as run_dir:
        run_dir.mkdir()
        outputs.write_marker(run_dir, outputs.RUN_MARKER, kind="run", command="adapt")
        outcome.write(run_dir, cfg.figure_rows)
        if run.save_models:
            _save_models(run, outcome.models, model_path, run_dir)
    return outcome.report


def map_config(cfg: AdaptConfig):
    """The map `uda-ros adapt` builds: MapConfig's defaults at the run's voxel size."""
    from uda_ros.mapping.config import MapConfig

    return MapConfig(voxel_size=cfg.voxel_size)


def _settings(run: AdaptRun) -> dict[str, Any]:
    """The run's own settings for the provenance: its fields but the method's (config), the inputs (recorded
    with their fingerprints), where it writes and --force."""
    skip = ("config", "bag", "test_bag", "model", "out", "force")
    return {"command": "adapt", **{k: v for k, v in asdict(run).items() if k not in skip}}


def _inputs(run: AdaptRun, model_path: Path) -> dict[str, Path | None]:
    return {"bag": run.bag, "test_bag": run.test_bag, "model": model_path, "sam_checkpoint": run.config.sam_checkpoint}


def expected_provenance(run: AdaptRun) -> dict[str, Any]:
    """The provenance that run_adapt(run) would record now (its commit, argv and host those of this process)."""
    from uda_ros.models.registry import default_checkpoint_path

    model_path = Path(run.model) if run.model else default_checkpoint_path()
    return round_provenance(run.config, run.config.strategies, settings=_settings(run), inputs=_inputs(run, model_path),
                            map_config=map_config(run.config))


def is_current(run: AdaptRun) -> bool:
    """run.out holds a finished run of this same experiment: its report's provenance matches what run_adapt(run)
    would record in code fingerprint, configuration and inputs (eval/provenance.same_run). A report without
    provenance, or one that cannot be read, is not current."""
    import json

    from uda_ros.eval.provenance import same_run

    try:
        report = json.loads((Path(run.out) / "report.json").read_text())
    except (OSError, ValueError):
        return False
    return isinstance(report, dict) and same_run(report.get("provenance"), expected_provenance(run))


def _save_models(run: AdaptRun, models: dict, model_path: Path, run_dir: Path) -> None:
    """RUN_DIR/models/<strategy>.pt for every fine-tuned strategy, in run.save_format (RUN_DIR: the run
    directory being written, which replaces run.out whole)."""
    from uda_ros.models.checkpoint import save_model

    cfg = run.config
    for strategy, model in models.items():
        if strategy == "pt":
            continue
        meta = {"strategy": strategy, "source_model": str(model_path), "bag": str(run.bag), "epochs": cfg.epochs,
                "loss": cfg.loss, "seed": cfg.seed}
        save_model(model, run_dir / "models" / f"{strategy}.pt", model_name=model.model_name, meta=meta,
                   save_format=run.save_format)


def _config_dict(run: AdaptRun, model_path: Path, model_meta: dict, model) -> dict[str, Any]:
    """report.json config: the run's inputs and the method's settings, flat (docs/CONTRACT.md section 4)."""
    fields = {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(run).items() if k not in ("force", "config")}
    d = {**fields, **run.config.to_dict()}
    d["model"] = str(model_path) if run.labels_topic is None else None
    d["model_name"] = model_meta.get("model_name") or getattr(model, "model_name", None)
    from uda_ros.models.registry import input_norm_of, num_outputs

    # The source model's class layout and input normalisation, as loaded.
    d["input_norm"], d["num_classes"] = input_norm_of(model), num_outputs(model)
    d["checkpoint_format"] = getattr(model, "checkpoint_format", None)
    return d
