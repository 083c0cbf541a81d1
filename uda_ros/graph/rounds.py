"""Adaptation rounds of the node graph: which frames are keyframes, when a round runs, what it trains.

Modes (RoundConfig.mode):
* "end_of_sequence" (the paper's protocol): one round after the mapping run, when the player
  reaches the end of its bag or someone calls the /uda/adapt service. It renders Y^MC for every
  keyframe from the finished map.
* "every_n_keyframes" (online): a round each time `every_n` new keyframes have been selected;
  round k renders all keyframes selected so far from the map built so far, while mapping goes on
  with the newest model. A final round still runs at the end of the sequence.

Keyframes are adapt frames taken every `stride` frames and, when a motion threshold is set, only
after the camera moved at least min_translation_m or turned at least min_rotation_deg since the
last keyframe (then frames without a valid pose never are: their motion is unknown). The defaults
(stride 1, no thresholds) take every adapt frame, as `uda-ros adapt` does; a frame without a pose
has no view of the map and gets an all-unlabeled Y^MC, as there.

The sequence description (SequenceInfo) is what the bag player announces: which stamps are test
frames (the last 20% of the bag, as in `uda-ros adapt`), and whether ground truth comes along.
"""

from __future__ import annotations

import copy
import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from uda_ros.constants import LOSSES, NUM_CLASSES, STRATEGIES
from uda_ros.frames import CameraIntrinsics, Frame
from uda_ros.graph.frame_store import FrameStore
from uda_ros.graph.progress import TrainingProgress
from uda_ros.pipeline.stages import (
    TRAINING_LABELS,
    FinetuneConfig,
    epochs_for,
    evaluate_models,
    finetune,
    hit_fraction,
    label_sets_needed,
    pseudo_label_quality,
    write_run_report,
)

def json_object(text: str, fields: Mapping[str, type | tuple[type, ...]], *,
                required: Sequence[str] = ()) -> dict[str, Any]:
    """`text` parsed as a JSON object whose keys in `fields` (when present and not null) have those types.

    ValueError, one line, for anything else: the graph's JSON state topics are checked where they arrive.
    bool is not accepted for int (JSON true is no round index).
    """
    try:
        data = json.loads(text)
    except ValueError:
        raise ValueError(f"not JSON: {text[:60]!r}") from None
    if not isinstance(data, dict):
        raise ValueError(f"expected a JSON object, got {text[:60]!r}")
    for key in required:
        if key not in data:
            raise ValueError(f"no {key!r} in {text[:60]!r}")
    for key, kind in fields.items():
        kinds = kind if isinstance(kind, tuple) else (kind,)
        value = data.get(key)
        if value is None:
            continue
        if not isinstance(value, kinds) or (isinstance(value, bool) and bool not in kinds):
            names = " or ".join(k.__name__ for k in kinds)
            raise ValueError(f"{key} is {json.dumps(value)[:40]}, expected {names}")
    return data


#: States of a round on /uda/round/status (the trainer's), in order.
ROUND_STATES = ("idle", "collecting", "training", "done", "failed")


def parse_round_status(text: str) -> dict[str, Any]:
    """The trainer's /uda/round/status message, checked; ValueError for anything else (e.g. "[1, 2]")."""
    data = json_object(text, {"round": int, "state": str, "keyframes": int, "checkpoint": str, "report": str,
                              "error": str}, required=("round", "state"))
    if data["round"] < 0 or data["state"] not in ROUND_STATES:
        raise ValueError(f"round {data['round']} state {data['state']!r}: expected round >= 0 and a state of "
                         f"{', '.join(ROUND_STATES)}")
    return data


RoundMode = Literal["end_of_sequence", "every_n_keyframes"]
#: Label-store name of the render node's per-keyframe hit mask (1 = the Y^MC pixel came from a real map hit).
MC_HIT = "mc_hit"
ROUND_MODES: tuple[str, ...] = ("end_of_sequence", "every_n_keyframes")


@dataclass(frozen=True)
class SequenceInfo:
    """What the graph knows about the sequence being played; a live robot has the default (all adapt)."""

    source: str = "live"
    frames: int | None = None
    adapt_frames: int | None = None
    #: Frames stamped at or after this are test frames: segmented and evaluated, never mapped or trained on.
    test_start_ns: int | None = None
    has_semantic_gt: bool = False
    has_instance_gt: bool = False

    def is_test(self, stamp_ns: int) -> bool:
        return self.test_start_ns is not None and stamp_ns >= self.test_start_ns

    def to_json(self) -> str:
        return json.dumps(asdict(self))

    @classmethod
    def from_json(cls, text: str) -> "SequenceInfo":
        """Raises ValueError for text that is not a sequence description (types checked: e.g. "[1, 2]" is none)."""
        try:
            data = json_object(text, {"source": str, "frames": int, "adapt_frames": int, "test_start_ns": int,
                                      "has_semantic_gt": bool, "has_instance_gt": bool})
        except ValueError as exc:
            raise ValueError(f"not a sequence description: {exc}") from None
        return cls(**{k: data[k] for k in cls.__dataclass_fields__ if k in data})


# --- keyframes ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class KeyframeConfig:
    stride: int = 1  # every stride-th posed adapt frame is a candidate
    min_translation_m: float = 0.0  # 0 = no translation threshold
    min_rotation_deg: float = 0.0  # 0 = no rotation threshold

    def __post_init__(self) -> None:
        if self.stride < 1 or self.min_translation_m < 0 or self.min_rotation_deg < 0:
            raise ValueError(f"KeyframeConfig needs stride >= 1 and thresholds >= 0, got {self}")


def rotation_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle of the relative rotation between two poses, in degrees."""
    r = np.asarray(a)[:3, :3].T @ np.asarray(b)[:3, :3]
    return math.degrees(math.acos(float(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0))))


class KeyframeSelector:
    """Decides per posed adapt frame whether it is a keyframe; its state survives a restart via to_dict()."""

    def __init__(self, cfg: KeyframeConfig = KeyframeConfig(), state: Mapping[str, Any] | None = None) -> None:
        self.cfg = cfg
        state = state or {}
        self._since = int(state.get("since", cfg.stride - 1))  # candidates start with the first frame
        last = state.get("last_pose")
        self._last_pose = None if last is None else np.asarray(last, dtype=np.float64)

    def offer(self, pose: np.ndarray | None) -> bool:
        """pose None: a frame without a valid pose. It is a keyframe only by stride (its motion is unknown),
        as `uda-ros adapt` trains on every adapt frame; its Y^MC is all unlabeled."""
        self._since += 1
        if self._since < self.cfg.stride:
            return False
        thresholds = self.cfg.min_translation_m > 0 or self.cfg.min_rotation_deg > 0
        if pose is None:
            if thresholds:
                return False
            self._since = 0
            return True
        if self._last_pose is not None and thresholds:
            moved = self.cfg.min_translation_m > 0 and (
                np.linalg.norm(pose[:3, 3] - self._last_pose[:3, 3]) >= self.cfg.min_translation_m)
            turned = self.cfg.min_rotation_deg > 0 and rotation_deg(self._last_pose, pose) >= self.cfg.min_rotation_deg
            if not (moved or turned):
                return False
        self._since = 0
        self._last_pose = np.asarray(pose, dtype=np.float64).copy()
        return True

    def to_dict(self) -> dict[str, Any]:
        return {"since": self._since, "last_pose": None if self._last_pose is None else self._last_pose.tolist()}


# --- round scheduling -----------------------------------------------------------------------------


@dataclass(frozen=True)
class RoundConfig:
    mode: RoundMode = "end_of_sequence"
    every_n: int = 50  # every_n_keyframes: new keyframes per round

    def __post_init__(self) -> None:
        if self.mode not in ROUND_MODES:
            raise ValueError(f"round mode must be one of {', '.join(ROUND_MODES)}, got {self.mode!r}")
        if self.every_n < 1:
            raise ValueError(f"every_n must be >= 1, got {self.every_n}")


@dataclass(frozen=True)
class Round:
    """One adaptation round: the keyframes whose Y^MC it renders (all selected so far) and whether it is final."""

    index: int
    keyframes: tuple[int, ...]
    final: bool
    #: The map the round's Y^MC is rendered from (filled in by the render node).
    map_snapshot: str = ""
    map_frames_integrated: int = 0
    voxel_size: float | None = None
    #: Keyframes without a valid pose (filled in by the render node): no Y^MC, so neither trained on nor scored.
    unposed: tuple[int, ...] = ()

    def to_json(self) -> str:
        return json.dumps({**asdict(self), "keyframes": list(self.keyframes), "unposed": list(self.unposed)})

    @classmethod
    def from_json(cls, text: str) -> "Round":
        """Raises ValueError for text that is not a round announcement (types and keyframe order checked)."""
        try:
            data = json_object(text, {"index": int, "keyframes": list, "final": bool, "map_snapshot": str,
                                      "map_frames_integrated": int, "voxel_size": (int, float), "unposed": list},
                               required=("index", "keyframes", "final"))
            keyframes, unposed = data["keyframes"], data.get("unposed") or []
            if not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in (*keyframes, *unposed)):
                raise ValueError("keyframes and unposed must be stamps (integers >= 0)")
            if any(b <= a for a, b in zip(keyframes, keyframes[1:], strict=False)):
                raise ValueError("keyframe stamps must increase")
            if data["index"] < 0 or (data.get("voxel_size") is not None and not data["voxel_size"] > 0):
                raise ValueError("index must be >= 0 and voxel_size > 0")
        except ValueError as exc:
            raise ValueError(f"not a round announcement: {exc}") from None
        return cls(data["index"], tuple(keyframes), data["final"], data.get("map_snapshot") or "",
                   data.get("map_frames_integrated") or 0, data.get("voxel_size"), tuple(unposed))


class RoundScheduler:
    """Keyframes so far and the rounds started; to_dict()/from state for restarts."""

    def __init__(self, cfg: RoundConfig = RoundConfig(), state: Mapping[str, Any] | None = None) -> None:
        self.cfg = cfg
        state = state or {}
        self.keyframes: list[int] = [int(s) for s in state.get("keyframes", [])]
        self.rounds_started = int(state.get("rounds_started", 0))
        self._at_last_round = int(state.get("at_last_round", 0))

    def add_keyframe(self, stamp_ns: int) -> None:
        if self.keyframes and stamp_ns <= self.keyframes[-1]:
            raise ValueError(f"keyframe {stamp_ns} ns is not newer than the last one {self.keyframes[-1]} ns")
        self.keyframes.append(int(stamp_ns))

    def due(self) -> bool:
        """An online round is due: every_n new keyframes since the last round started."""
        return (self.cfg.mode == "every_n_keyframes"
                and len(self.keyframes) - self._at_last_round >= self.cfg.every_n)

    def start_round(self, *, final: bool) -> Round:
        """The next round over every keyframe so far (raises ValueError when there is none)."""
        if not self.keyframes:
            raise ValueError("no keyframes yet: nothing to adapt on")
        r = Round(self.rounds_started, tuple(self.keyframes), final)
        self.rounds_started += 1
        self._at_last_round = len(self.keyframes)
        return r

    def to_dict(self) -> dict[str, Any]:
        return {"keyframes": self.keyframes, "rounds_started": self.rounds_started, "at_last_round": self._at_last_round}


# --- what the trainer does in a round -------------------------------------------------------------


@dataclass(frozen=True)
class TrainerConfig:
    #: The strategy whose model the segmentation node gets after each round.
    strategy: str = "ir_gi"
    #: Trained (pt: the source model as is) and evaluated in the final round, for the report.
    strategies: tuple[str, ...] = STRATEGIES
    epochs: int = 10
    lr: float = 1e-5
    batch_size: int = 4
    seed: int = 0
    device: str = "cpu"
    figure_rows: int = 4
    loss: str = "ce"  # fine-tuning loss: "ce" or "softmax_ce" (the paper's code), see train/trainer.py

    def __post_init__(self) -> None:
        unknown = [s for s in (self.strategy, *self.strategies) if s not in STRATEGIES]
        if unknown or self.strategy == "pt":
            raise ValueError(f"unknown strategies {unknown} (deployed strategy must be one of mc, ir_g, ir_i, ir_gi)")
        if self.loss not in LOSSES:
            raise ValueError(f"unknown loss {self.loss!r} (choose one of {', '.join(LOSSES)})")

    def trained(self, final: bool) -> tuple[str, ...]:
        """Strategies a round fine-tunes: all of them in the final round, else only the deployed one."""
        wanted = (*self.strategies, self.strategy) if final else (self.strategy,)
        return tuple(s for s in dict.fromkeys(wanted) if s != "pt")

    def label_sets(self, final: bool) -> list[str]:
        """Pseudo-label sets a round needs per keyframe besides Y* ("pt"): mc and the refined ones."""
        strategies = (*self.strategies, self.strategy) if final else (self.strategy,)
        return ["mc", *label_sets_needed(strategies)]


@dataclass
class RoundResult:
    checkpoints: dict[str, Path] = field(default_factory=dict)  # strategy -> fine-tuned checkpoint
    report: dict[str, Any] = field(default_factory=dict)
    report_path: Path | None = None


def complete_keyframes(rnd: Round, frames: FrameStore, labels: FrameStore, sets: Sequence[str]) -> list[int]:
    """The round's keyframes that hold colour, Y* and every label set in `sets`."""
    have_frames = set(frames.stamps("rgb", "pt"))
    have_labels = set(labels.stamps(*sets))
    return [s for s in rnd.keyframes if s in have_frames and s in have_labels]


def _array_problem(name: str, array: np.ndarray, hw: tuple[int, int] | None) -> str | None:
    """Why a stored array cannot be used (None when it can): colour (H, W, 3) uint8, labels (H, W) uint8 ids 0..40."""
    if name == "rgb":
        ok = array.dtype == np.uint8 and array.ndim == 3 and array.shape[2] == 3 and 0 not in array.shape
        return None if ok else f"rgb is {array.dtype} {array.shape}, expected uint8 (H, W, 3)"
    if array.dtype != np.uint8 or array.shape != hw:
        return f"{name} is {array.dtype} {array.shape}, its colour image {hw}"
    if array.size and int(array.max()) > NUM_CLASSES - 1:
        return f"{name} holds label id {int(array.max())} (NYU40 ids are 0..{NUM_CLASSES - 1})"
    return None


def load_keyframes(stamps: Sequence[int], frames: FrameStore, labels: FrameStore, sets: Sequence[str]):
    """(stamps, images, label sets, ground truths, problems) of the keyframes whose stored arrays all fit.

    Every array is checked against its keyframe's colour image (size, dtype, label ids): one wrong-size
    Y* or Y^MC (a bad message stored earlier) leaves its keyframe out of this and every later round
    instead of failing them. problems names each keyframe left out and why.
    """
    kept, images, gts, problems = [], [], [], []
    label_sets: dict[str, list[np.ndarray]] = {n: [] for n in ["pt", *sets]}
    for s in stamps:
        try:
            rgb = frames.get(s, "rgb")
            arrays = {"pt": frames.get(s, "pt"), **{n: labels.get(s, n) for n in sets}}
            gt = frames.get(s, "gt") if frames.has(s, "gt") else None
        except (KeyError, ValueError, OSError) as exc:
            problems.append(f"keyframe {s} ns: {exc}")
            continue
        problem = _array_problem("rgb", rgb, None) or next(
            (p for n, a in (*arrays.items(), *((("gt", gt),) if gt is not None else ()))
             if (p := _array_problem(n, a, rgb.shape[:2]))), None)
        if problem:
            problems.append(f"keyframe {s} ns: {problem}")
            continue
        kept.append(s)
        images.append(rgb)
        gts.append(gt)
        for n, a in arrays.items():
            label_sets[n].append(a)
    return kept, images, label_sets, gts, problems


def _test_pair(test: FrameStore, stamp: int, log: Callable[[str], None]) -> tuple[np.ndarray | None, np.ndarray | None]:
    try:
        rgb, gt = test.get(stamp, "rgb"), test.get(stamp, "gt")
    except (KeyError, ValueError, OSError) as exc:
        log(f"test frame {stamp} ns left out: {exc}")
        return None, None
    problem = _array_problem("rgb", rgb, None) or _array_problem("gt", gt, rgb.shape[:2])
    if problem:
        log(f"test frame {stamp} ns left out: {problem}")
        return None, None
    return rgb, gt


def run_round(rnd: Round, frames: FrameStore, labels: FrameStore, test: FrameStore, source_model, cfg: TrainerConfig,
              out: Path, *, report_dir: Path | None = None, config: Mapping[str, Any] | None = None,
              stage_timing: Mapping[str, float] | None = None, log: Callable[[str], None] = print,
              on_training: Callable[[TrainingProgress], None] | None = None) -> RoundResult:
    """Fine-tunes the round's strategies on its complete keyframes, evaluates on the test frames, writes a report.

    frames holds rgb, pt (Y*) and optionally gt per keyframe; labels the round's label sets; test
    rgb + gt per test frame. The same stages as `uda-ros adapt` (stages.finetune per strategy from
    a copy of the source model, stages.evaluate_models, the eval/report writers), so on the same
    frames both give the same numbers. Checkpoints go to OUT/<strategy>.pt; one that exists is
    loaded instead of retrained, and an interrupted fine-tuning resumes from OUT/<strategy>.train.pt.
    report.json, report.md and figures go to report_dir (default OUT).
    """
    from uda_ros.models.checkpoint import load_checkpoint, save_checkpoint
    from uda_ros.models.predictor import Predictor

    t_round = time.perf_counter()
    sets = cfg.label_sets(rnd.final)
    unposed = set(rnd.unposed)
    stamps, images, label_sets, gts, skipped = load_keyframes(
        [s for s in complete_keyframes(rnd, frames, labels, sets) if s not in unposed], frames, labels, sets)
    if skipped:
        log(f"round {rnd.index}: {len(skipped)} keyframes skipped, their stored arrays do not fit "
            f"(first: {skipped[0]})")
    log(f"round {rnd.index}: {len(stamps)} of {len(rnd.keyframes)} keyframes complete and posed "
        f"({', '.join(['pt', *sets])}; {len(unposed)} without pose)")

    report: dict[str, Any] = {}
    per_class: dict[str, dict] = {"pseudo_labels": {}, "adapted": {}}
    scored = bool(stamps) and all(g is not None for g in gts)
    if scored:
        report["pseudo_labels"], per_class["pseudo_labels"] = pseudo_label_quality(label_sets, gts)

    trained = cfg.trained(rnd.final)
    progress = TrainingProgress(list(trained), {s: epochs_for(s, cfg.epochs) for s in trained},
                                {s: len(stamps) * len(TRAINING_LABELS[s]) for s in trained})
    if on_training is not None:
        on_training(progress)
    out.mkdir(parents=True, exist_ok=True)
    model_name = getattr(source_model, "model_name", None)
    ftcfg = FinetuneConfig(epochs=cfg.epochs, lr=cfg.lr, batch_size=cfg.batch_size, seed=cfg.seed, device=cfg.device,
                           loss=cfg.loss)
    result = RoundResult()
    models = {"pt": source_model}
    timing: dict[str, float] = {}
    t0 = time.perf_counter()
    for strategy in trained:
        progress.start(strategy)
        final_ckpt = out / f"{strategy}.pt"
        if final_ckpt.is_file():
            log(f"round {rnd.index}: {strategy} already trained, loading {final_ckpt}")
            models[strategy], _ = load_checkpoint(final_ckpt, model_name, device=cfg.device)
        else:
            model = finetune(copy.deepcopy(source_model), images, label_sets, strategy, ftcfg,
                             checkpoint_path=out / f"{strategy}.train.pt", progress=False,
                             log=lambda text, s=strategy: log(f"round {rnd.index}, {s}: {text}"),
                             on_batch=lambda n, s=strategy: progress.add(s, n))
            save_checkpoint(model, final_ckpt, model_name=model_name,
                            meta={"strategy": strategy, "round": rnd.index, "keyframes": len(stamps)})
            (out / f"{strategy}.train.pt").unlink(missing_ok=True)
            models[strategy] = model
        result.checkpoints[strategy] = final_ckpt
    timing["train"] = time.perf_counter() - t0

    test_stamps = test.stamps("rgb", "gt")
    t0 = time.perf_counter()
    # evaluate_models reads only rgb and semantic_gt of a frame: depth and intrinsics are placeholders.
    # A test frame whose stored arrays do not fit is left out, as a keyframe is.
    test_frames = (Frame(s, rgb, np.zeros(rgb.shape[:2], np.float32),
                         CameraIntrinsics(rgb.shape[1], rgb.shape[0], 1.0, 1.0, 0.0, 0.0), semantic_gt=gt)
                   for s in test_stamps for rgb, gt in (_test_pair(test, s, log),) if rgb is not None)
    evaluation = evaluate_models({s: Predictor(m, device=cfg.device) for s, m in models.items()}, test_frames,
                                 figure_rows=cfg.figure_rows, figure_every=max(1, len(test_stamps) // cfg.figure_rows))
    timing["evaluate"] = time.perf_counter() - t0
    strategies = list(dict.fromkeys((*cfg.strategies, cfg.strategy))) if rnd.final else ["pt", cfg.strategy]
    if evaluation.miou:
        report["adapted"] = {s: evaluation.miou[s] for s in strategies if s in evaluation.miou}
        per_class["adapted"] = evaluation.per_class
    timing["total"] = time.perf_counter() - t_round

    report_dir = report_dir or out
    report["per_class"] = per_class
    report["frames"] = {"adapt": len(rnd.keyframes), "test": evaluation.frames, "integrated": rnd.map_frames_integrated,
                        "scored": len(stamps) if scored else 0}
    hits = []
    for s, gt, rgb in zip(stamps, gts, images, strict=True):
        hit = labels.get(s, MC_HIT) if labels.has(s, MC_HIT) else None
        if hit is not None and hit.shape != rgb.shape[:2]:
            log(f"round {rnd.index}: keyframe {s} ns: hit mask is {hit.shape}, its colour image {rgb.shape[:2]}; "
                "left out of coverage")
        elif hit is not None:
            hits.append((hit.astype(bool), gt))
    if hits:  # the render node's hit masks: which Y^MC pixels came from a real map hit
        report["coverage"] = {"mc_hit": hit_fraction([h for h, _ in hits], [gt for _, gt in hits])}
    report["config"] = {**(config or {}), **asdict(cfg), "strategies": strategies, "round": rnd.index,
                        "final": rnd.final, "voxel_size": rnd.voxel_size, "map_snapshot": rnd.map_snapshot}
    report["timing_s"] = {k: round(v, 2) for k, v in {**(stage_timing or {}), **timing}.items()}
    result.report = report
    result.report_path = write_run_report(report_dir, report, images=images, label_sets=label_sets, gts=gts,
                                          evaluation=evaluation, figure_rows=cfg.figure_rows)
    return result
