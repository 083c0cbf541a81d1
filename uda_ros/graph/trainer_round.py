"""What the node graph's trainer does in a round, without ROS: its on-disk record, gathering the
round's keyframes from the stores, and running it with the same round runner as `uda-ros adapt`.

On disk, under the trainer's state directory (so that a restart loses nothing already received):
  round_NNN/round.json   the announcement; labels/ the round's Y^MC, Y^IR, hit masks and confidence;
  round_NNN/<strategy>.pt  its checkpoints (.train.pt while one trains), and <strategy>.onnx beside the
      deployed strategy's (models/onnx_export.py): once a round is done, the checkpoints of the rounds
      before the one before it are deleted, their ONNX exports with them (a continual round starts from
      the newest), so the disk a long walk takes stays bounded;
  round_NNN/done.json or failed.json  when it is over; done.json holds the round's entry of
      report.json "rounds" (mIoU on the rooms seen, not yet entered, and the source domain).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from uda_ros.constants import NUM_CLASSES
from uda_ros.errors import InputError
from uda_ros.graph.frame_store import FrameStore
from uda_ros.graph.progress import node_settings, stage_seconds
from uda_ros.graph.rounds import INSTANCE_HIT, MC_CONFIDENCE, MC_HIT, Round, SequenceInfo
from uda_ros.io.atomic import write_json
from uda_ros.mapping.config import MapConfig
from uda_ros.models.onnx_export import export_beside, onnx_path
from uda_ros.pipeline.config import INSTANCE_SET, AdaptConfig
from uda_ros.pipeline.parallel_finetune import Hooks
from uda_ros.pipeline.round import EvalFrames, ReportContext, RoundCheckpoints, RoundData, RoundOutcome, run_round


#: When the trainer publishes a round's model of the deployed strategy to the segmentation node (its
#: `deploy` parameter). every_round: later Y*, and so the map's votes and every later pseudo-label, come
#: from an adapted model, a self-training loop; final: after the final round only, so the map is fed by the
#: source model all along and the robot runs the adapted model once the walk is mapped; never.
DEPLOY_MODES = ("every_round", "final", "never")


def publishes(deploy: str, final: bool) -> bool:
    """Whether a round (the final one or not) hands its model to the segmentation node under `deploy`."""
    if deploy not in DEPLOY_MODES:
        raise InputError(f"deploy must be one of {', '.join(DEPLOY_MODES)}, got {deploy!r}")
    return deploy == "every_round" or (deploy == "final" and final)


class RoundRecord:
    """The trainer's rounds on disk: one directory per round, finished when done.json or failed.json is there."""

    def __init__(self, state_dir: Path) -> None:
        self.state_dir = Path(state_dir)

    def dir(self, index: int) -> Path:
        return self.state_dir / f"round_{index:03d}"

    def labels(self, index: int) -> FrameStore:
        return FrameStore(self.dir(index) / "labels")

    def state(self, index: int) -> str | None:
        """"done", "failed", or None while the round is not over (or unknown)."""
        return next((s for s in ("done", "failed") if (self.dir(index) / f"{s}.json").exists()), None)

    def announce(self, rnd: Round) -> None:
        write_json(self.dir(rnd.index) / "round.json", json.loads(rnd.to_json()))

    def announced(self, index: int) -> Round:
        return Round.from_json((self.dir(index) / "round.json").read_text())

    def unfinished(self) -> Round | None:
        """The newest announced round that is not over (to carry on with after a restart)."""
        rounds = [p for p in sorted(self.state_dir.glob("round_*/round.json")) if self.state(_index(p.parent)) is None]
        return Round.from_json(rounds[-1].read_text()) if rounds else None

    def last_done(self) -> dict[str, Any] | None:
        """done.json of the newest finished round: {"round", "deployed", "checkpoints", "report"}."""
        done = sorted(self.state_dir.glob("round_*/done.json"))
        return json.loads(done[-1].read_text()) if done else None

    def mark_done(self, index: int, deployed: Path, checkpoints: Mapping[str, Path], report: Path,
                  entry: Mapping[str, Any] | None = None) -> None:
        write_json(self.dir(index) / "done.json", {"round": index, "deployed": str(deployed),
                                                   "checkpoints": {s: str(p) for s, p in checkpoints.items()},
                                                   "report": str(report), "entry": entry})

    def entries(self) -> list[dict[str, Any]]:
        """The finished rounds' entries of report.json "rounds", in round order."""
        done = (json.loads(p.read_text()) for p in sorted(self.state_dir.glob("round_*/done.json")))
        return [d["entry"] for d in done if d.get("entry")]

    def prune_checkpoints(self, before: int) -> int:
        """Deletes the checkpoints of rounds before `before` and their ONNX exports (their reports stay); returns
        how many checkpoints."""
        old = [p for p in self.state_dir.glob("round_*/*.pt") if _index(p.parent) < before]
        for path in old:
            path.unlink(missing_ok=True)
            onnx_path(path).unlink(missing_ok=True)
        return len(old)

    def mark_failed(self, index: int, error: str) -> None:
        write_json(self.dir(index) / "failed.json", {"round": index, "error": error})


def deployed_checkpoint(checkpoints: Mapping[str, Path], strategy: str, warn: Callable[[str], None]) -> Path:
    """The round's checkpoint of the deployed `strategy`, with its ONNX export beside it (docs/CONTRACT.md section
    4), whether deploy publishes it or keeps it; an export that fails is one `warn` line, the round goes on."""
    deployed = Path(checkpoints[strategy]).resolve()
    export_beside(deployed, warn)
    return deployed


def _index(round_dir: Path) -> int:
    return int(round_dir.name.removeprefix("round_"))


def round_sets(cfg: AdaptConfig) -> list[str]:
    """What a round needs per keyframe besides colour and Y*: the pseudo-label sets, and the confidence
    images when fine-tuning weighs by them (a keyframe without one is incomplete, as without Y^MC)."""
    return [*cfg.label_sets(), *([MC_CONFIDENCE] if cfg.pseudo_weight == "confidence" else [])]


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
    if name != MC_CONFIDENCE and array.size and int(array.max()) > NUM_CLASSES - 1:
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


def gather_round(rnd: Round, frames: FrameStore, labels: FrameStore, cfg: AdaptConfig,
                 log: Callable[[str], None]) -> tuple[list[int], RoundData]:
    """(stamps, data) of the round's keyframes that are complete, posed and whose stored arrays fit."""
    sets = round_sets(cfg)
    unposed = set(rnd.unposed)
    stamps, images, label_sets, gts, skipped = load_keyframes(
        [s for s in complete_keyframes(rnd, frames, labels, sets) if s not in unposed], frames, labels, sets)
    if skipped:
        log(f"round {rnd.index}: {len(skipped)} keyframes skipped, their stored arrays do not fit "
            f"(first: {skipped[0]})")
    log(f"round {rnd.index}: {len(stamps)} of {len(rnd.keyframes)} keyframes complete and posed "
        f"({', '.join(['pt', *sets])}; {len(unposed)} without pose)")

    def masks(store: FrameStore, name: str, left_out_of: str) -> list[np.ndarray | None]:
        return [None if a is None else a.astype(bool)
                for a in _per_keyframe(rnd, stamps, images, store, name, left_out_of, log)]

    hits = masks(labels, MC_HIT, "coverage")  # Y^MC pixels from a real map hit
    # The pixels a 3D instance painted, when Y^IR3D is made (all of a round's, or coverage.ir_3d is left out).
    painted = masks(labels, INSTANCE_HIT, "coverage") if INSTANCE_SET in sets else []
    confidence = label_sets.pop(MC_CONFIDENCE, [])
    # Instance ground truth of every keyframe, or none (instance_purity scores a round's keyframes all or not at all).
    instances = _per_keyframe(rnd, stamps, images, frames, "instance", "instance purity", log)
    return stamps, RoundData(images, label_sets, gts, hits=hits, confidence=confidence,
                             instances=instances if all(x is not None for x in instances) else [],
                             instance_hits=painted if all(h is not None for h in painted) else [])


def _per_keyframe(rnd: Round, stamps: Sequence[int], images: Sequence[np.ndarray], store: FrameStore, name: str,
                  left_out_of: str, log: Callable[[str], None]) -> list[np.ndarray | None]:
    """Each keyframe's stored array `name`, None for a keyframe without one or with one not of its colour image's
    size (logged: it is left out of `left_out_of` only)."""
    out: list[np.ndarray | None] = []
    for s, rgb in zip(stamps, images, strict=True):
        array = store.get(s, name) if store.has(s, name) else None
        if array is not None and array.shape != rgb.shape[:2]:
            log(f"round {rnd.index}: keyframe {s} ns: {name} mask is {array.shape}, its colour image "
                f"{rgb.shape[:2]}; left out of {left_out_of}")
            array = None
        out.append(array)
    return out


def test_pairs(test: FrameStore, log: Callable[[str], None], group_of: Callable[[int], str | None] = lambda s: None
               ) -> tuple[Iterator[tuple[np.ndarray, np.ndarray, str | None]], int]:
    """(rgb, ground truth, group_of(stamp)) of the stored test frames, read as they are evaluated, and how
    many there are. A test frame whose stored arrays do not fit is left out, as a keyframe is."""
    stamps = test.stamps("rgb", "gt")
    pairs = ((rgb, gt, group_of(s)) for s in stamps for rgb, gt in (_test_pair(test, s, log),) if rgb is not None)
    return pairs, len(stamps)


def bag_test_frames(bag: Path, group_of_room: Callable[[int | None], str | None]
                    ) -> tuple[Iterator[tuple[np.ndarray, np.ndarray, str | None]], int]:
    """(rgb, ground truth, group of its room) of a test bag's frames read from disk, and how many there are:
    the per-round evaluation of an experiment, whose second walk the player reaches only after the first."""
    from uda_ros.io.bag_reader import BagReader
    from uda_ros.io.sim_rooms import room_of_frames

    reader = BagReader(bag)
    try:
        rooms: list[int | None] = list(room_of_frames(bag))
    except InputError:
        rooms = []
    rooms += [None] * (len(reader) - len(rooms))
    frames = ((f.rgb, f.semantic_gt, group_of_room(room)) for f, room in zip(reader, rooms, strict=False)
              if f.semantic_gt is not None)
    return frames, len(reader)


def rooms_seen(rnd: Round, sequence: SequenceInfo) -> list[int]:
    """The rooms the walk has entered by the round's newest keyframe (the rooms of its adapt frames so far)."""
    newest = max(rnd.keyframes, default=-1)
    return sorted({room for first, room in sequence.rooms if first <= newest and not sequence.is_test(first)})


def start_models(rnd: Round, record: RoundRecord, strategies: Sequence[str], model_name: str | None, device: str,
                 log: Callable[[str], None]) -> dict[str, Any]:
    """Continual "previous" rounds: each strategy's model of the newest finished round, to fine-tune on
    (a strategy it did not train starts from the source model). Empty for the first round or "cumulative"."""
    from uda_ros.models.checkpoint import load_checkpoint

    last = record.last_done() if rnd.continual == "previous" else None
    if last is None:
        return {}
    models = {}
    for s in strategies:
        path = Path(last["checkpoints"].get(s, ""))
        if s != "pt" and path.is_file():
            models[s], _ = load_checkpoint(path, model_name, device=device)
    log(f"round {rnd.index}: continual, fine-tuning round {last['round']}'s models of {', '.join(models) or 'none'}")
    return models


def round_entry(rnd: Round, keyframes: int, outcome: RoundOutcome, seen: Sequence[int],
                source: Mapping[str, float]) -> dict[str, Any]:
    """The round's entry of report.json "rounds" (docs/CONTRACT.md section 4)."""
    groups = outcome.evaluation.groups
    return {"round": rnd.index, "keyframes": keyframes, "rooms_seen": list(seen),
            "train_s": outcome.report.get("timing_s", {}).get("train", 0.0), "continual": rnd.continual,
            "replayed": len(rnd.replay), "coalesced": rnd.coalesced,
            "miou": {"seen": groups.get("seen", {}), "unseen": groups.get("unseen", {}), "source": dict(source)}}


@dataclass
class TrainedRound:
    outcome: RoundOutcome
    report_path: Path
    keyframes: int
    #: The round's entry of report.json "rounds".
    entry: dict[str, Any]
    #: The deployed strategy's checkpoint, its ONNX export beside it.
    deployed: Path


@dataclass(frozen=True)
class TrainerStores:
    """What the trainer has stored: the keyframes (colour, Y*, ground truth), the test frames, its rounds."""

    frames: FrameStore
    test: FrameStore
    record: RoundRecord


@dataclass(frozen=True)
class RoundReport:
    """Where a graph round's report goes and what it records besides the round.

    config: the report's config besides cfg (the other nodes' settings override cfg's fields of the same
    name: they made the pseudo-labels); stage_timing: the other nodes' stages; lost: the frames the
    player gave up on (report.json frames.lost).
    """

    dir: Path
    config: Mapping[str, Any]
    stage_timing: Mapping[str, float] = field(default_factory=dict)
    lost: int = 0

    @classmethod
    def of_graph(cls, report_dir: Path, config: Mapping[str, Any], nodes: dict[str, dict[str, Any]]) -> RoundReport:
        """The report of a round of the graph whose other nodes' latest status is `nodes`: their settings go into
        its config after `config`, their busy seconds into its stage timing, the player's lost frames into it."""
        return cls(report_dir, {**config, **node_settings(nodes)}, stage_timing=stage_seconds(nodes),
                   lost=int(nodes.get("bag_player_node", {}).get("lost", 0)))


@dataclass(frozen=True)
class RoundScoring:
    """What a round's models are scored on for its entry of "rounds".

    The test frames, grouped into the rooms seen so far and those not yet entered (sequence.rooms), and
    source_frames (the source domain). With test_bag, every round is scored on that bag read from disk
    (its rooms from its sim.json) instead of the test frames received so far.
    """

    sequence: SequenceInfo = SequenceInfo()
    test_bag: Path | None = None
    source_frames: Sequence[tuple[np.ndarray, np.ndarray]] = ()


@dataclass(frozen=True)
class TrainerHooks:
    """How a graph round reports as it goes."""

    log: Callable[[str], None] = print
    warn: Callable[[str], None] = print
    #: on_start(strategies, images) is called before fine-tuning and returns the per-batch progress callback.
    on_start: Callable[[Sequence[str], int], Callable[[str, int], None]] | None = None


def train_round(rnd: Round, stores: TrainerStores, source_model, cfg: AdaptConfig, *, report: RoundReport,
                scoring: RoundScoring = RoundScoring(), hooks: TrainerHooks = TrainerHooks(),
                rehearsal: Sequence[tuple[np.ndarray, np.ndarray]] = ()) -> TrainedRound:
    """Runs one graph round with pipeline.round.run_round, exports the deployed strategy's checkpoint to ONNX and
    writes the round's report into report.dir.

    Checkpoints go to the round's directory: one that exists is loaded instead of retrained, and an
    interrupted fine-tuning resumes. A continual ("previous") round fine-tunes the newest finished round's
    models; rehearsal: labelled source-domain pairs every strategy also trains on. The final round's report
    lists every round's entry (scoring) when there were several.
    """
    from uda_ros.models.predictor import Predictor
    from uda_ros.pipeline.stages import evaluate_models

    t_round = time.perf_counter()
    record, log, sequence, test_bag = stores.record, hooks.log, scoring.sequence, scoring.test_bag
    stamps, data = gather_round(rnd, stores.frames, record.labels(rnd.index), cfg, log)
    data.rehearsal = list(rehearsal)
    strategies = cfg.round_strategies()
    on_batch = (hooks.on_start([s for s in strategies if s != "pt"], len(stamps) + len(rehearsal))
                if hooks.on_start is not None else None)
    seen = rooms_seen(rnd, sequence)
    group = lambda room: None if room is None else "seen" if room in seen else "unseen"  # noqa: E731
    pairs, n_test = (bag_test_frames(test_bag, group) if test_bag is not None
                     else test_pairs(stores.test, log, lambda s: group(sequence.room_of(s))))
    model_name = getattr(source_model, "model_name", None)
    config = report.config
    run_config = {**config, "round": rnd.index, "final": rnd.final, "voxel_size": rnd.voxel_size,
                  "map_snapshot": rnd.map_snapshot, "continual": rnd.continual, "source_replay": len(rehearsal)}
    # The provenance records the inputs with their fingerprints, the graph's own settings (deploy mode, the
    # other nodes' reported ones, the round) beside the configs; the map's is the mapping node's at this voxel size.
    inputs = {"bag": config.get("bag"), "test_bag": test_bag, "model": config.get("model")}
    context = ReportContext(
        frames={"adapt": len(rnd.keyframes), "integrated": rnd.map_frames_integrated, "lost": report.lost},
        config={**cfg.to_dict(), **run_config},
        settings={"command": "graph", **{k: v for k, v in run_config.items() if k not in (*inputs, "map_snapshot")}},
        inputs=inputs, map_config=MapConfig(voxel_size=rnd.voxel_size), stage_timing=report.stage_timing,
        started=t_round)
    checkpoints = RoundCheckpoints(dir=record.dir(rnd.index), meta={"round": rnd.index, "keyframes": len(stamps)},
                                   start_models=start_models(rnd, record, strategies, model_name, cfg.device, log))
    outcome = run_round(data, EvalFrames(pairs, n_test), source_model, cfg, strategies=strategies, context=context,
                        checkpoints=checkpoints,
                        hooks=Hooks(log=lambda text: log(f"round {rnd.index}: {text}"), on_batch=on_batch,
                                    progress=False))
    source_frames = scoring.source_frames
    source = evaluate_models({s: Predictor(m, device=cfg.device) for s, m in outcome.models.items()},
                             source_frames, figure_rows=0).miou if source_frames else {}
    entry = round_entry(rnd, len(stamps), outcome, seen, source)
    if rnd.final:
        rounds = [*(e for e in record.entries() if e["round"] < rnd.index), entry]
        if len(rounds) > 1:
            outcome.report["rounds"] = rounds
    # The export before the report: a round whose report exists is complete, its X.onnx included.
    deployed = deployed_checkpoint(outcome.checkpoints, cfg.strategy, hooks.warn)
    return TrainedRound(outcome, outcome.write(report.dir, cfg.figure_rows), len(stamps), entry, deployed)
