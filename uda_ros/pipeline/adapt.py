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
from collections.abc import Callable, Iterator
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
from uda_ros.pipeline.config import REFINED_SETS, AdaptConfig, label_sets_needed, needs_instances
from uda_ros.pipeline.round import EvalFrames, ReportContext, RoundData, RoundOutcome, round_provenance, run_round
from uda_ros.pipeline.stages import InformedMasks, build_segmenter, instance_masker, make_refiners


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

    model_path = _check(run)
    torch.manual_seed(run.config.seed)
    clock, started = Stopwatch(), time.perf_counter()
    bags = _open_bags(run)
    tsdf = _empty_map(run, bags)
    source_model, model_meta = _load_source(run, model_path)
    y_stars, integrated = _map_pass(run, bags, tsdf, _labeller(run, source_model), clock)
    data, layer = _label_pass(run, bags, tsdf, y_stars, clock)
    test = EvalFrames(((f.rgb, f.semantic_gt) for f in _take(bags.test_reader, bags.test, "evaluate")), len(bags.test))
    context = ReportContext(
        frames={"adapt": len(bags.adapt), "integrated": integrated},
        config={**_config_dict(run, model_path, model_meta, source_model),
                **({"instance_layer": layer.cfg.to_dict()} if layer is not None else {})},
        stage_timing=clock.seconds, started=started, settings=_settings(run), inputs=_inputs(run, model_path),
        map_config=tsdf.cfg)
    outcome = run_round(data, test, source_model, run.config, context=context)
    _write(run, outcome, model_path)
    return outcome.report


@dataclass(frozen=True)
class _Bags:
    """The run's open bags and the frames of each that are adapted on and tested."""

    reader: BagReader
    test_reader: BagReader
    adapt: range
    test: range


def _check(run: AdaptRun) -> Path:
    """The source model's checkpoint, once the run's settings and where it writes are checked."""
    from uda_ros.io import outputs
    from uda_ros.models.checkpoint import default_checkpoint_path

    run.validate()
    model_path = Path(run.model) if run.model else default_checkpoint_path()
    outputs.check_out(run.out, outputs.RUN, inputs=(run.bag, run.test_bag, model_path, run.config.sam_checkpoint),
                      force=run.force)
    return model_path


def _open_bags(run: AdaptRun) -> _Bags:
    """The bags, split into adapt and test frames; a --labels-topic that cannot label every adapt frame is
    refused here, before any work (a frame without Y* could be neither mapped nor trained on)."""
    gt_topic = run.topics.semantic_gt
    extra = [run.labels_topic] if run.labels_topic and run.labels_topic != gt_topic else []
    reader = BagReader(run.bag, run.topics, label_topics=extra)
    if run.labels_topic == gt_topic and not reader.has_semantic_gt:
        raise InputError(f"{run.bag}: --labels-topic {run.labels_topic} is not in the bag")
    if run.test_bag is not None:
        test_reader = BagReader(run.test_bag, run.topics)
        bags = _Bags(reader, test_reader, range(len(reader)), range(len(test_reader)))
    else:
        n_adapt = adapt_count(len(reader), run.config.adapt_fraction)
        bags = _Bags(reader, reader, range(n_adapt), range(n_adapt, len(reader)))
    if len(bags.adapt) == 0:
        raise InputError(f"{run.bag}: no frames to adapt on")
    if run.labels_topic is not None and (n := reader.message_count(run.labels_topic)) < len(bags.adapt):
        raise InputError(f"{run.bag}: --labels-topic {run.labels_topic} has {n} messages for {len(bags.adapt)} adapt "
                         "frames; it must label every frame")
    return bags


def _memory_error(run: AdaptRun, exc: Exception) -> InputError:
    """The one-line error of a map or instance layer outgrowing its memory budget at the run's voxel size."""
    return InputError(f"{run.bag}: --voxel-size {run.config.voxel_size:g}: {exc}")


def _empty_map(run: AdaptRun, bags: _Bags):
    """The semantic TSDF to fuse the adapt frames into; a voxel size at which one frame cannot fit in the
    map's memory budget is refused here, before the work."""
    from uda_ros.mapping.semantic_tsdf import MapMemoryError, SemanticTSDF

    tsdf = SemanticTSDF(map_config(run.config))
    frames = itertools.islice(iter(bags.reader), bags.adapt.start, bags.adapt.stop)
    first = next((f for f in frames if f.pose is not None), None)
    try:
        if first is not None:
            tsdf.check_frame_fits(first)
    except MapMemoryError as exc:
        raise _memory_error(run, exc) from None
    return tsdf


def _load_source(run: AdaptRun, model_path: Path):
    """(source model, its checkpoint's meta); a model that cannot be saved in run.save_format is refused
    before any work."""
    from uda_ros.models.checkpoint import check_reference_format, load_checkpoint
    from uda_ros.models.registry import input_norm_of, num_outputs

    source_model, model_meta = load_checkpoint(model_path, device=run.config.device, input_norm=run.input_norm)
    if run.save_models and run.save_format == "reference":
        check_reference_format(source_model.model_name, num_outputs(source_model), input_norm_of(source_model),
                               source=str(model_path))
    return source_model, model_meta


def _labeller(run: AdaptRun, source_model) -> Callable[[Frame], np.ndarray]:
    """Y* of a frame: the source model's prediction, or the frame's message on run.labels_topic."""
    from uda_ros.models.predictor import Predictor

    predictor = Predictor(source_model, device=run.config.device)
    gt_topic = run.topics.semantic_gt

    def y_star(frame: Frame) -> np.ndarray:
        if run.labels_topic is None:
            return predictor.predict(frame.rgb)
        labels = frame.semantic_gt if run.labels_topic == gt_topic else frame.labels.get(run.labels_topic)
        if labels is None:  # as many messages as frames, but not one for this frame's stamp
            raise InputError(f"{run.bag}: frame at {frame.stamp_ns} ns has no {run.labels_topic} message "
                             "(--labels-topic must label every frame)")
        return labels

    return y_star


def _map_pass(run: AdaptRun, bags: _Bags, tsdf, y_star: Callable[[Frame], np.ndarray],
              clock: Stopwatch) -> tuple[list[np.ndarray], int]:
    """Pass 1: (Y* of every adapt frame, how many were integrated), each fused into the map. Y* is kept
    (uint8, small) for pass 2.

    The map's memory (storage, growth, integration) is bounded by its budget: a map that outgrows it
    stops the run with one line (MapMemoryError), its memory never beyond the budget.
    """
    from uda_ros.mapping.semantic_tsdf import MapMemoryError

    y_stars: list[np.ndarray] = []
    integrated = 0
    try:
        for frame in _take(bags.reader, bags.adapt, "segment+integrate"):
            t0 = time.perf_counter()
            y_stars.append(y_star(frame))
            clock.add("segment", t0)
            t0 = time.perf_counter()
            integrated += bool(tsdf.integrate_frame(frame, y_stars[-1]))
            clock.add("integrate", t0)
    except MapMemoryError as exc:
        raise _memory_error(run, exc) from None
    return y_stars, integrated


def _label_pass(run: AdaptRun, bags: _Bags, tsdf, y_stars: list[np.ndarray], clock: Stopwatch):
    """Pass 2: (the round's data, the instance layer or None): Y^MC rendered from the finished map at each
    pose, refined into Y^IR, and with ir_3d, each frame's informed masks lifted into the instance layer
    and painted with their instances' classes (Y^IR3D) once every frame is lifted.

    A frame without a valid pose has no view of the map, so no Y^MC: it is neither trained on nor
    scored (for no set).
    """
    from uda_ros.mapping.instance_layer import InstanceConfig, InstanceLayer, InstanceMemoryError
    from uda_ros.mapping.label_renderer import LabelRenderer
    from uda_ros.mapping.semantic_tsdf import valid_pose

    cfg, reader = run.config, bags.reader
    refined = label_sets_needed(cfg.strategies)
    instances = needs_instances(cfg.strategies)
    # One segmenter and one set of informed masks per frame, for IR_I and the instance layer both.
    informed = (InformedMasks(build_segmenter(cfg.segmenter, sam_checkpoint=cfg.sam_checkpoint, device=cfg.device),
                              cfg.refine) if refined or instances else None)
    refiners = make_refiners(refined, cfg.segmenter, refine=cfg.refine, informed=informed)
    layer = InstanceLayer(InstanceConfig(voxel_size=cfg.voxel_size)) if instances else None
    masker = instance_masker(informed) if instances else None
    lifted: list[tuple[np.ndarray, np.ndarray]] = []  # (mask image, instance of each mask) per posed frame
    oracles = (make_refiners(list(REFINED_SETS), "oracle", refine=cfg.refine)
               if reader.has_instance_gt and reader.has_semantic_gt and cfg.segmenter != "oracle" else {})
    renderer = LabelRenderer(tsdf, cfg.render)
    data = RoundData(images=[], label_sets={"pt": [], "mc": [], **{n: [] for n in refiners}}, gts=[],
                     oracle_sets={n: [] for n in oracles})
    for i, frame in enumerate(_take(reader, bags.adapt, "render+refine")):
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
                raise _memory_error(run, exc) from None
            clock.add("instances", t0)
        for name, refine in oracles.items():
            data.oracle_sets[name].append(refine(frame, y_mc))
        data.images.append(frame.rgb)
        data.gts.append(frame.semantic_gt)
        data.instances.append(frame.instance_gt)
    if layer is not None:
        _paint_instances(layer, lifted, tsdf, data, clock)
    return data, layer


def _paint_instances(layer, lifted: list[tuple[np.ndarray, np.ndarray]], tsdf, data: RoundData,
                     clock: Stopwatch) -> None:
    """Y^IR3D of every posed frame into data: its lifted masks painted with their instances' classes."""
    t0 = time.perf_counter()
    classes = layer.instance_classes(tsdf)
    data.label_sets["ir_3d"] = []
    for (masks, ids), y_mc in zip(lifted, data.label_sets["mc"], strict=True):
        y_3d, painted = layer.paint(masks, ids, classes, y_mc)
        data.label_sets["ir_3d"].append(y_3d)
        data.instance_hits.append(painted)
    clock.add("instances", t0)


def _write(run: AdaptRun, outcome: RoundOutcome, model_path: Path) -> None:
    """The run directory, written beside `out` and then replacing it whole: no file of an older run stays."""
    from uda_ros.io import outputs
    from uda_ros.io.atomic import atomic_path

    with atomic_path(run.out, owned=outputs.owned_by(outputs.RUN, run.force)) as run_dir:
        run_dir.mkdir()
        outputs.write_marker(run_dir, outputs.RUN_MARKER, kind="run", command="adapt")
        outcome.write(run_dir, run.config.figure_rows)
        if run.save_models:
            _save_models(run, outcome.models, model_path, run_dir)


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
