"""What each node of the graph is doing, as one console line (`uda-ros graph` prints it every 10 s).

Every node writes its own counters to RUN_DIR/status/<node>.json (atomically, every couple of
seconds); the launcher (graph/launcher.py) reads them: status_line is one line over the nodes, round_line
"round K done ..." once the trainer has finished a round (printed once). So the line shows the nodes' own
state, never a guess from elapsed time, and a node that has not reported yet is simply missing from it. On
a host without the trainer, the render node's view of it stands in (final_state: "done" or "failed" once the
final round is over there); where the trainer runs, deployed() says when the segmentation node runs the
model it published last.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from uda_ros.io.atomic import write_json

if TYPE_CHECKING:
    from uda_ros.pipeline.config import AdaptConfig

STATUS_DIR = "status"


def write_progress(run_dir: Path, node: str, fields: dict[str, Any]) -> None:
    write_json(Path(run_dir) / STATUS_DIR / f"{node}.json", {**fields, "time": time.time()})


def read_progress(run_dir: Path) -> dict[str, dict[str, Any]]:
    """{node: its latest fields}; unreadable files (a node writing right now) are left out."""
    out = {}
    for path in sorted((Path(run_dir) / STATUS_DIR).glob("*.json")):
        try:
            data = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        if isinstance(data, dict):
            out[path.stem] = data
    return out


class TrainingProgress:
    """The trainer's position in a round: strategy k of n, epoch e of E, and the round's ETA from the
    images trained so far (every strategy of the round trains the same images per epoch)."""

    def __init__(self, strategies: list[str], epochs: dict[str, int], images_per_epoch: dict[str, int],
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.strategies = strategies
        self.total = {s: epochs[s] * images_per_epoch[s] for s in strategies}
        self.epochs, self.per_epoch = epochs, images_per_epoch
        self.done = {s: 0 for s in strategies}
        self.current = strategies[0] if strategies else None
        self._clock = clock
        self._t0 = clock()

    @classmethod
    def for_round(cls, strategies: list[str], images: int, cfg: AdaptConfig,
                  clock: Callable[[], float] = time.monotonic) -> TrainingProgress:
        """Progress of fine-tuning `strategies` on `images` keyframes with cfg's epochs."""
        # Imported here: the launcher reads this module's status functions, and the method's config pulls in the
        # refiners (scipy), half a second of start-up it does not need.
        from uda_ros.pipeline.config import TRAINING_LABELS, epochs_for

        return cls(strategies, {s: epochs_for(s, cfg.epochs) for s in strategies},
                   {s: images * len(TRAINING_LABELS[s]) for s in strategies}, clock)

    def add(self, strategy: str, images: int) -> None:
        self.current = strategy
        self.done[strategy] += images

    def fields(self) -> dict[str, Any]:
        if self.current is None:
            return {}
        s = self.current
        done, total = sum(self.done.values()), sum(self.total.values())
        elapsed = self._clock() - self._t0
        return {"strategy": s, "strategy_index": self.strategies.index(s) + 1, "strategies": len(self.strategies),
                "epoch": min(self.epochs[s], self.done[s] // max(self.per_epoch[s], 1) + 1), "epochs": self.epochs[s],
                "eta_s": round(elapsed * (total - done) / done, 1) if done else None}


#: `uda-ros adapt`'s timing stages that the graph's nodes time: stage -> (node, its status field).
STAGE_SECONDS = {"segment": ("segmentation_node", "segment_s"), "integrate": ("mapping_node", "integrate_s"),
                 "render": ("render_node", "render_s"), "refine": ("refine_node", "refine_s"),
                 "instances": ("render_node", "instances_s")}


def stage_seconds(progress: dict[str, dict[str, Any]]) -> dict[str, float]:
    """Each stage's busy seconds so far, from the nodes' counters; a node that has not reported is left out."""
    return {stage: float(progress[node][field]) for stage, (node, field) in STAGE_SECONDS.items()
            if field in progress.get(node, {})}


#: Settings of the nodes that make the pseudo-labels, as the trainer's report.json config names them:
#: field -> the node whose status reports it.
NODE_SETTINGS = {"segmenter": "refine_node", "grid_spacing": "refine_node", "min_area_frac": "refine_node",
                 "mc_fill": "render_node"}
#: ... and those a node reports only when it has them (the instance layer's rules, when it is on).
OPTIONAL_NODE_SETTINGS = {"instance_layer": "render_node"}


def node_settings(progress: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """What the other nodes were run with (segmenter, refinement, Y^MC fill), "unknown" where not reported, and
    the optional settings that were reported."""
    return {**{name: progress.get(node, {}).get(name, "unknown") for name, node in NODE_SETTINGS.items()},
            **{name: progress[node][name] for name, node in OPTIONAL_NODE_SETTINGS.items()
               if name in progress.get(node, {})}}


def _duration(seconds: float) -> str:
    seconds = int(round(seconds))
    return f"{seconds // 60}m{seconds % 60:02d}s" if seconds >= 60 else f"{seconds}s"


def status_line(progress: dict[str, dict[str, Any]]) -> str:
    """One line over the nodes that have reported, in pipeline order."""
    parts = []
    if p := progress.get("bag_player_node"):
        parts.append(f"played {p.get('played', 0)}/{p.get('frames', '?')}"
                     + (f" ({p['lost']} lost: not acknowledged after every resend)" if p.get("lost") else ""))
    if p := progress.get("segmentation_node"):
        parts.append(f"segmented {p.get('segmented', 0)}")
    if p := progress.get("mapping_node"):
        parts.append(f"integrated {p.get('integrated', 0)}")
    if p := progress.get("render_node"):
        parts.append(f"keyframes {p.get('keyframes', 0)}, rendered {p.get('rendered', 0)}"
                     + (f", {p['coalesced']} rounds coalesced" if p.get("coalesced") else "")
                     + (f", {p['dropped']} keyframes dropped (cap)" if p.get("dropped") else ""))
    if p := progress.get("refine_node"):
        parts.append(f"refined {p.get('refined', 0)}")
    if p := progress.get("trainer_node"):
        text = f"trainer: {p.get('state', 'idle')}"
        if p.get("round") is not None:
            text += f" round {p['round']}"
        if p.get("state") == "training" and p.get("strategy"):
            text += (f", {p['strategy']} ({p['strategy_index']}/{p['strategies']}) epoch {p['epoch']}/{p['epochs']}"
                     + (f", ETA {_duration(p['eta_s'])}" if p.get("eta_s") is not None else ""))
        parts.append(text)
    # A stage that takes input but puts nothing out says so, with its reason (graph/faults.py StallWatch).
    parts += [f"STALLED {p['stall']}" for p in progress.values() if p.get("stall")]
    return "; ".join(parts) if parts else "no node has reported yet"


def round_line(progress: dict[str, dict[str, Any]]) -> str | None:
    """"round K done: ..." once the trainer has finished a round (None before); the console prints it once."""
    p = progress.get("trainer_node") or (progress.get("render_node") or {}).get("trainer") or {}
    if p.get("state") not in ("done", "failed") or p.get("round") is None:
        return None
    if p["state"] == "failed":
        return f"round {p['round']} failed"
    summary = p.get("summary") or {}
    scores = ", ".join(f"{s.upper()} {v:.1f}" for s, v in (summary.get("adapted") or {}).items())
    took = f" in {_duration(p['train_s'])}" if p.get("train_s") is not None else ""
    rounds = summary.get("rounds") or {}  # seen alone is the adapted mIoU again
    sets = "; ".join(f"{name} " + ", ".join(f"{s.upper()} {v:.1f}" for s, v in miou.items())
                     for name, miou in rounds.items()) if len(rounds) > 1 else ""
    return (f"round {p['round']} done{took}" + (f": adapted mIoU {scores}" if scores else "")
            + (f" ({sets})" if sets else ""))


def final_state(progress: dict[str, dict[str, Any]]) -> str | None:
    """Where the render node runs without the trainer: "done" once the trainer has finished the final round and the
    segmentation node, if it runs here, runs the model deployed (same SHA-256), "failed" when that round failed."""
    render = progress.get("render_node") or {}
    trainer, final = render.get("trainer") or {}, render.get("final_round")
    if final is None or trainer.get("round") != final or trainer.get("state") not in ("done", "failed"):
        return None
    if trainer["state"] == "failed":
        return "failed"
    segmentation = progress.get("segmentation_node")
    if segmentation is not None and segmentation.get("model_sha256") != trainer.get("sha256"):
        return None
    return "done"


def deployed(progress: dict[str, dict[str, Any]]) -> bool:
    """Where the trainer runs: the final round is done (so its model, if deploy hands it over, is published: the
    report is written a moment before) and the segmentation node, as the trainer hears it on any host, runs it."""
    trainer = progress.get("trainer_node") or {}
    return (trainer.get("state") == "done" and bool(trainer.get("final")) and trainer.get("sha256") is not None
            and trainer.get("segmentation_sha256") == trainer["sha256"])
