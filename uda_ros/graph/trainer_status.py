"""What the trainer node reports, without ROS: its state on /uda/round/status and the fields of its progress
(RUN_DIR/status/trainer_node.json and /uda/status), and the other nodes' latest /uda/status it keeps for the report."""

from __future__ import annotations

import json
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from uda_ros.graph.progress import TrainingProgress
from uda_ros.graph.rounds import Round
from uda_ros.graph.trainer_round import TrainedRound
from uda_ros.pipeline.config import AdaptConfig


def done_line(rnd: Round, deployed: Path, kept_by: str | None, summary: dict[str, Any]) -> str:
    """The log line of a finished round: its deployed model, published or kept here (kept_by: the deploy mode that
    keeps it), and its summary (TrainerStatus.round_done)."""
    where = "published" if kept_by is None else f"kept here (deploy {kept_by})"
    return f"round {rnd.index} done: {deployed} {where}; {json.dumps(summary)}"


class TrainerStatus:
    """The trainer's state (idle, collecting, training, done or failed) and round, the last finished round's
    summary, the fine-tuning's progress, the model the segmentation node is to run, and the other nodes' status."""

    def __init__(self, cfg: AdaptConfig) -> None:
        self.cfg = cfg  # its epochs: how far a round's fine-tuning has got
        self.state, self.round, self.final = "idle", None, False
        self.summary: dict = {}  # the last finished round's mIoU, for the console
        self.training: TrainingProgress | None = None
        self.deployed: str | None = None  # SHA-256 of the model the segmentation node is to run (None: no round yet)
        self._nodes: dict[str, dict] = {}  # the other nodes' latest /uda/status
        self._lock = threading.Lock()

    def enter(self, rnd: Round, state: str, **extra: Any) -> str:
        """The round's new state; returns its /uda/round/status text (extra: e.g. the checkpoint, the SHA-256)."""
        self.state, self.round, self.final = state, rnd.index, rnd.final
        return json.dumps({"round": rnd.index, "state": state, **extra})

    def node_status(self, status: dict[str, Any]) -> None:
        """A node's /uda/status ({"node": name, ...})."""
        with self._lock:
            self._nodes[status.pop("node")] = status

    def nodes(self) -> dict[str, dict]:
        """A copy of the other nodes' latest status: their settings and busy seconds."""
        with self._lock:
            return dict(self._nodes)

    def start_training(self, strategies: Sequence[str], images: int) -> Callable[[str, int], None]:
        """A round's fine-tuning starts (TrainerHooks.on_start); returns the per-batch progress callback."""
        self.training = TrainingProgress.for_round(list(strategies), images, self.cfg)
        return self.training.add

    def round_done(self, result: TrainedRound) -> dict[str, Any]:
        """Keeps a finished round's summary for the console; returns it (pseudo-labels, adapted and rounds mIoU)."""
        outcome = result.outcome
        summary = {k: outcome.report[k] for k in ("pseudo_labels", "adapted") if k in outcome.report}
        summary["rounds"] = {k: v for k, v in result.entry["miou"].items() if v}
        self.summary = {"summary": summary, "train_s": outcome.report.get("timing_s", {}).get("train")}
        return summary

    def fields(self, stalled: str | None) -> dict[str, Any]:
        """The trainer's progress fields; stalled: why its frames stopped being stored (None: they did not)."""
        fields = {"state": self.state, "round": self.round, "final": self.final, **self.summary,
                  # uda-ros graph stops the trainer only once the final round is done and published and the
                  # segmentation node, wherever it runs, runs its model.
                  "sha256": self.deployed,
                  "segmentation_sha256": self._nodes.get("segmentation_node", {}).get("model_sha256"),
                  "stall": stalled}
        if self.state == "training" and self.training is not None:
            fields.update(self.training.fields())
        return fields
