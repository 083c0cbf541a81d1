"""The trainer node's rounds without ROS (Trainer): what they start from (the source model, the source-domain
frames, test_bag), what they read (TrainerFrames) and where they are recorded (RoundRecord, RUN_DIR/trainer)."""

from __future__ import annotations

import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

from uda_ros.errors import InputError
from uda_ros.graph.params.trainer import TrainerParams
from uda_ros.graph.rounds import Round
from uda_ros.graph.trainer_collect import SourceDomain, TrainerFrames
from uda_ros.graph.trainer_round import (RoundRecord, RoundReport, RoundScoring, TrainedRound, TrainerHooks,
                                        TrainerStores, train_round)
from uda_ros.io.atomic import write_json


def round_failure(exc: BaseException) -> str:
    """Why a round failed, for the log: the message of an InputError or ValueError (what it was given), the
    traceback of anything else (a bug)."""
    return str(exc) if isinstance(exc, (InputError, ValueError)) else "".join(traceback.format_exception(exc))


class Trainer:
    """The source model every round fine-tunes (and its SHA-256 where deploy may keep it running), the
    source-domain frames every round is scored on and rehearses, the frames received and the rounds' record."""

    def __init__(self, p: TrainerParams, log: Callable[[str], None]) -> None:
        from uda_ros.graph.transfer import file_sha256
        from uda_ros.models.checkpoint import load_source_model

        self.run_dir, self.cfg, self.deploy = Path(p.run_dir), p.adapt, p.deploy
        self.model_path, self.source_model, meta = load_source_model(p.model, self.cfg.device)
        # The model the segmentation node runs until a round's is published; hashed once, not every round.
        self.source_sha256 = None if self.deploy == "every_round" else file_sha256(self.model_path)
        self.test_bag = Path(p.test_bag) if p.test_bag else None
        if self.test_bag is not None and not self.test_bag.exists():
            raise InputError(f"test_bag {p.test_bag}: no such bag")
        source = SourceDomain.load(p.source_test_bags, p.source_replay_bags, p.source_replay)
        for line in source.describe(len(p.source_test_bags), len(p.source_replay_bags)):
            log(line)
        self.source_frames, self.rehearsal = source.scored, source.rehearsal
        self.model_name = meta.get("model_name") or getattr(self.source_model, "model_name", None)
        state_dir = self.run_dir / "trainer"
        self.record = RoundRecord(state_dir)
        self.inputs = TrainerFrames(state_dir, p.color_input[0], p.prediction_topic, p.semantic_gt_topic,
                                    p.sync_capacity, p.instance_gt_topic)

    def train(self, rnd: Round, nodes: dict[str, dict[str, Any]], hooks: TrainerHooks) -> TrainedRound:
        """Runs the round (trainer_round.train_round) on what is stored; nodes: the other nodes' latest status. The
        final round's report goes to RUN_DIR, the others' to their round's directory."""
        sequence = self.inputs.sequence
        config = {"graph": True, "bag": sequence.source, "test_bag": None, "labels_topic": None,
                  "model": str(self.model_path), "model_name": self.model_name, "deploy": self.deploy}
        return train_round(
            rnd, TrainerStores(self.inputs.frames, self.inputs.test, self.record), self.source_model, self.cfg,
            report=RoundReport.of_graph(self.run_dir if rnd.final else self.record.dir(rnd.index), config, nodes),
            scoring=RoundScoring(sequence, self.test_bag, self.source_frames), hooks=hooks, rehearsal=self.rehearsal)

    def done(self, rnd: Round, result: TrainedRound, log: Callable[[str], None]) -> None:
        """Records the round done and deletes the checkpoints of the rounds before the one before it (a
        segmentation node may still be loading that one): the disk stays bounded."""
        self.record.mark_done(rnd.index, result.deployed, result.outcome.checkpoints, result.report_path,
                              result.entry)
        if pruned := self.record.prune_checkpoints(before=rnd.index - 1):
            log(f"round {rnd.index}: deleted {pruned} checkpoints of rounds before {rnd.index - 1}")

    def fail(self, rnd: Round, error: str) -> None:
        """Records the round failed; the final round's failure is also RUN_DIR/failed.json, where
        scripts/run_graph.sh stops waiting for a report when it sees it."""
        self.record.mark_failed(rnd.index, error)
        if rnd.final:
            write_json(self.run_dir / "failed.json", {"round": rnd.index, "error": error})
