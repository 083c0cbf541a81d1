"""Trainer node: collects training pairs, fine-tunes per round, publishes the new model, writes the report.

On disk (RUN_DIR/trainer), so that a restart loses nothing already received:
  frames/   colour, Y* ("pt") and ground truth of every announced keyframe (exact-stamp synced);
  test/     colour and ground truth of the test frames (SequenceInfo.test_start_ns onwards);
  round_NNN/  the round's record (graph/trainer_round.py: RoundRecord).
A round (announced on /uda/round, or unfinished on disk after a restart) is collected until every
keyframe is complete or no label has arrived for label_timeout_s, then trainer_round.train_round runs
it with the round runner of `uda-ros adapt` (strategies fine-tuned side by side); the deployed
strategy's checkpoint is published, latched, as its path on /uda/model/update and as its bytes in
chunks with its SHA-256 on /uda/model/update/chunks (for a segmentation node on another host): after
the final round only (deploy final, the default: the map is fed by the source model's Y* all along),
after every round (every_round: the self-training loop of deployed models) or never. The
final round writes RUN_DIR/report.json + report.md like `uda-ros adapt` (RUN_DIR/failed.json when it
fails), with report.json "rounds" when there were several (each round's models scored on the rooms
seen, the rooms not yet entered and source_test_bags); the other nodes' settings and busy seconds in it come from their /uda/status. Progress is
published on /uda/round/status (latched): collecting, training, done or failed.
"""

from __future__ import annotations

import json
import threading
import time
import traceback
from pathlib import Path

from uda_ros.constants import TOPIC_MULTIVIEW_CONFIDENCE
from uda_ros.errors import InputError
from uda_ros.graph import (TOPIC_INSTANCE3D_HIT, TOPIC_KEYFRAME, TOPIC_MULTIVIEW_HIT, TOPIC_NODE_STATUS, TOPIC_ROUND,
                           TOPIC_ROUND_STATUS, TOPIC_SEQUENCE)
from uda_ros.graph.frame_store import FrameStore
from uda_ros.graph.params.trainer import TrainerParams
from uda_ros.graph.progress import TrainingProgress, node_settings, stage_seconds
from uda_ros.graph.rounds import INSTANCE_HIT, MC_CONFIDENCE, MC_HIT, Round, SequenceInfo
from uda_ros.graph.trainer_collect import Collected, SourceDomain, TrainerFrames
from uda_ros.graph.trainer_round import (RoundRecord, RoundReport, RoundScoring, TrainerHooks, TrainerStores,
                                        complete_keyframes, publishes, round_sets, train_round)
from uda_ros.io import image_codec as codec
from uda_ros.nodes.messages import (HEADER, FilePublisher, decode, json_object, latched_qos, ros_type, stamp_of,
                                    state_qos, stream_qos, string)
from uda_ros.nodes.node_base import UdaNode
from uda_ros.nodes.parameters import set_torch_threads
from uda_ros.nodes.runtime import forget_dropped_keyframes, report_progress, run, watch_stall
from uda_ros.pipeline.config import INSTANCE_SET


class TrainerNode(UdaNode[TrainerParams]):
    def __init__(self) -> None:
        super().__init__("trainer_node", TrainerParams)
        p = self.params
        self.run_dir, self.cfg, self.deploy = Path(p.run_dir), p.adapt, p.deploy
        color_topic, color_type = p.color_input

        from uda_ros.graph.transfer import file_sha256
        from uda_ros.models.checkpoint import load_source_model

        set_torch_threads(p.torch_threads)
        self.model_path, self.source_model, meta = load_source_model(p.model, self.cfg.device)
        # The model the segmentation node runs until a round's is published; hashed once, not every round.
        self._source_sha256 = None if self.deploy == "every_round" else file_sha256(self.model_path)
        self.test_bag = Path(p.test_bag) if p.test_bag else None
        if self.test_bag is not None and not self.test_bag.exists():
            raise InputError(f"test_bag {p.test_bag}: no such bag")
        source = SourceDomain.load(p.source_test_bags, p.source_replay_bags, p.source_replay)
        for line in source.describe(len(p.source_test_bags), len(p.source_replay_bags)):
            self.get_logger().info(line)
        self.source_frames, self.rehearsal = source.scored, source.rehearsal
        self.model_name = meta.get("model_name") or getattr(self.source_model, "model_name", None)
        self.state_dir = self.run_dir / "trainer"
        self.record = RoundRecord(self.state_dir)
        self.inputs = TrainerFrames(self.state_dir, color_topic, p.prediction_topic, p.semantic_gt_topic,
                                    p.sync_capacity, p.instance_gt_topic)
        self.frames, self.test = self.inputs.frames, self.inputs.test  # what train_round reads
        self.round: Round | None = None  # the round being collected or trained
        self._state, self._state_round, self._state_final = "idle", None, False
        self._round_summary: dict = {}  # the last finished round's mIoU, for the console
        self._training: TrainingProgress | None = None
        self._last_label = self._round_started = 0.0
        self._lock = threading.Lock()
        self._nodes: dict[str, dict] = {}  # the other nodes' latest /uda/status
        self._deployed: str | None = None  # SHA-256 of the model the segmentation node is to run (None: no round yet)
        self._stall = watch_stall(self, "trainer frames", p.faults.stall_s, self.inputs.stall_counts)

        self._status_pub = self.create_publisher(ros_type(codec.STRING), TOPIC_ROUND_STATUS, latched_qos())
        self._update_pub = self.create_publisher(ros_type(codec.STRING), p.model_update_topic, latched_qos())
        self._chunk_pub = FilePublisher(self, p.model_chunks_topic, p.model_chunk_kb * 1024)
        self._write_progress = report_progress(self, self.run_dir, self._progress_fields)
        self._republish_last_model()
        self._resume_round()
        self.subscribe(codec.STRING, TOPIC_SEQUENCE, self._on_sequence, state_qos())
        self.subscribe(codec.STRING, TOPIC_ROUND, self._on_round, state_qos())
        self.subscribe(codec.STRING, TOPIC_NODE_STATUS, self._on_node_status, latched_qos(100))
        self.subscribe(color_type, color_topic, self._on_frame_part(color_topic, color_type, codec.decode_color))
        for topic in (p.prediction_topic, p.semantic_gt_topic):
            self.subscribe(codec.IMAGE, topic, self._on_frame_part(topic, codec.IMAGE, codec.decode_mono8))
        self.subscribe(codec.IMAGE, p.instance_gt_topic,
                       self._on_frame_part(p.instance_gt_topic, codec.IMAGE, codec.decode_instance))
        self.subscribe(HEADER, TOPIC_KEYFRAME, self._on_frame_part(TOPIC_KEYFRAME, HEADER, None), stream_qos(100))
        labels = {"mc": p.multiview_topic, "ir_g": p.grid_topic, "ir_i": p.informed_topic, MC_HIT: TOPIC_MULTIVIEW_HIT,
                  MC_CONFIDENCE: TOPIC_MULTIVIEW_CONFIDENCE, INSTANCE_SET: p.instance3d_topic,
                  INSTANCE_HIT: TOPIC_INSTANCE3D_HIT}
        for name, topic in labels.items():
            self.subscribe(codec.IMAGE, topic, self._on_label(name, topic), stream_qos(1000))
        forget_dropped_keyframes(self, self.warn, self.frames)
        self.start_worker(self._round_loop, "rounds")
        self.create_timer(p.log_period_s, self._report)

    # --- collecting ---------------------------------------------------------------------------------

    def _on_sequence(self, raw: bytes) -> None:
        sequence = SequenceInfo.from_json(decode(raw, codec.STRING, TOPIC_SEQUENCE).data)
        if self.inputs.set_sequence(sequence):
            self.get_logger().info(f"sequence {sequence.source}: test frames from {sequence.test_start_ns} ns, "
                                   f"ground truth {'yes' if sequence.has_semantic_gt else 'no'}")

    @property
    def sequence(self) -> SequenceInfo:
        return self.inputs.sequence

    def _on_node_status(self, raw: bytes) -> None:
        status = json_object(raw, TOPIC_NODE_STATUS, {"node": str}, required=("node",))
        with self._lock:
            self._nodes[status.pop("node")] = status

    def _on_frame_part(self, topic: str, msgtype: str, decoder):
        def take(raw: bytes) -> None:
            msg = decode(raw, msgtype, topic)
            stamp = stamp_of(msg)
            test, match = self.inputs.add(topic, stamp, None if decoder is None else decoder(msg, topic))
            if match is None:
                return
            for held, line in match.warnings:
                self.warn(held, line)
            if match.jump is not None:
                # The render node drops the keyframes of before the jump with reset_map.
                self.get_logger().warning(f"{match.jump.describe()}: {'test' if test else 'keyframe'} sync "
                                          f"restarted (on_time_jump {self.params.on_time_jump})")
        return take

    def _on_label(self, name: str, topic: str):
        def take(raw: bytes) -> None:
            msg = decode(raw, codec.IMAGE, topic)
            stamp = codec.stamp_ns(msg)
            with self._lock:
                rnd = self.round
                if rnd is None or stamp not in rnd.keyframes:
                    return  # not for the round being collected (e.g. a late label of a finished round)
                self._labels(rnd).put(stamp, name, codec.decode_mono8(msg, topic))
                self._last_label = time.monotonic()
        return take

    # --- rounds -------------------------------------------------------------------------------------

    def _labels(self, rnd: Round) -> FrameStore:
        return self.record.labels(rnd.index)

    def _status(self, rnd: Round, state: str, **extra) -> None:
        self._state, self._state_round, self._state_final = state, rnd.index, rnd.final
        self._status_pub.publish(string(json.dumps({"round": rnd.index, "state": state, **extra})))
        self._write_progress()

    def _deploy(self, checkpoint: Path, publish: bool) -> str:
        """The checkpoint's bytes, then its path, to the segmentation nodes; returns its SHA-256. Without
        publish (deploy does not hand this round's over) nothing is: they go on with the source model, whose
        SHA-256 it returns."""
        if not publish:
            self._deployed = self._source_sha256
            return self._deployed
        t0 = time.perf_counter()
        header = self._chunk_pub.publish(checkpoint)
        self._update_pub.publish(string(str(checkpoint)))
        self.get_logger().info(f"published {header.describe()} in {header.chunks} chunks "
                               f"({time.perf_counter() - t0:.2f} s)")
        self._deployed = header.sha256
        return header.sha256

    def _republish_last_model(self) -> None:
        """After a restart: the newest finished round's model again, for segmentation nodes that restart too."""
        if (info := self.record.last_done()) is not None:
            try:
                final = self.record.announced(info["round"]).final
                sha256 = self._deploy(Path(info["deployed"]), publishes(self.deploy, final))
            except (OSError, ValueError) as exc:
                self.get_logger().warning(f"round {info['round']}'s model not published again: {exc}")
                return
            self._status(self.record.announced(info["round"]), "done", sha256=sha256)

    def _resume_round(self) -> None:
        """After a restart: carry on with the round that was being collected or trained."""
        if (rnd := self.record.unfinished()) is not None:
            self.round = rnd
            self._last_label = self._round_started = time.monotonic()
            self.get_logger().info(f"resuming round {rnd.index}: {len(rnd.keyframes)} keyframes")
            self._status(rnd, "collecting")

    def _on_round(self, raw: bytes) -> None:
        rnd = Round.from_json(decode(raw, codec.STRING, TOPIC_ROUND).data)
        if (state := self.record.state(rnd.index)) is not None:
            self._status(rnd, state)
            return
        with self._lock:
            if self.round is not None and self.round.index == rnd.index:
                return
            self.record.announce(rnd)
            self.round, self._last_label = rnd, time.monotonic()
            self._round_started = self._last_label
        self.get_logger().info(f"collecting round {rnd.index}: {len(rnd.keyframes)} keyframes")
        self._status(rnd, "collecting")

    def _round_loop(self) -> None:
        while not self.stopping.wait(1.0):
            with self._lock:
                rnd, now = self.round, time.monotonic()
                idle, age = now - self._last_label, now - self._round_started
            if rnd is None:
                continue
            complete = len(complete_keyframes(rnd, self.frames, self._labels(rnd), round_sets(self.cfg)))
            collected = Collected.of(rnd, self.frames, complete, age, self.params.frame_grace_s)
            if not collected.ready(idle, self.params.label_timeout_s):
                continue
            if (short := collected.shortfall(idle)) is not None:
                self.get_logger().warning(f"round {rnd.index}: {short}")
            self._train(rnd, complete)
            with self._lock:
                if self.round is rnd:
                    self.round = None

    def _train(self, rnd: Round, complete: int) -> None:
        from uda_ros.io.atomic import write_json

        self._status(rnd, "training", keyframes=complete)
        with self._lock:
            progress = dict(self._nodes)  # the other nodes' settings and busy seconds
        config = {"graph": True, "bag": self.sequence.source, "test_bag": None, "labels_topic": None,
                  "model": str(self.model_path), "model_name": self.model_name, "deploy": self.deploy,
                  **node_settings(progress)}
        try:
            result = train_round(
                rnd, TrainerStores(self.frames, self.test, self.record), self.source_model, self.cfg,
                report=RoundReport(self.run_dir if rnd.final else self.record.dir(rnd.index), config,
                                   stage_timing=stage_seconds(progress),
                                   lost=int(progress.get("bag_player_node", {}).get("lost", 0))),
                scoring=RoundScoring(self.sequence, self.test_bag, self.source_frames),
                hooks=TrainerHooks(self.get_logger().info, self.get_logger().warning, self._start_training),
                rehearsal=self.rehearsal)
        except Exception as exc:  # noqa: BLE001 - the node must survive a failed round and say why
            detail = str(exc) if isinstance(exc, (InputError, ValueError)) else traceback.format_exc()
            self.get_logger().error(f"round {rnd.index} failed: {detail}")
            self._status(rnd, "failed", error=str(exc))
            self.record.mark_failed(rnd.index, str(exc))
            if rnd.final:  # scripts/run_graph.sh stops waiting for a report when it sees this
                write_json(self.run_dir / "failed.json", {"round": rnd.index, "error": str(exc)})
            return
        outcome = result.outcome
        deployed = result.deployed
        self.record.mark_done(rnd.index, deployed, outcome.checkpoints, result.report_path, result.entry)
        # The round before stays (a segmentation node may still be loading it); older ones go: disk stays bounded.
        if pruned := self.record.prune_checkpoints(before=rnd.index - 1):
            self.get_logger().info(f"round {rnd.index}: deleted {pruned} checkpoints of rounds before {rnd.index - 1}")
        summary = {k: outcome.report[k] for k in ("pseudo_labels", "adapted") if k in outcome.report}
        summary["rounds"] = {k: v for k, v in result.entry["miou"].items() if v}
        self._round_summary = {"summary": summary, "train_s": outcome.report.get("timing_s", {}).get("train")}
        publish = publishes(self.deploy, rnd.final)
        sha256 = self._deploy(deployed, publish)
        self._status(rnd, "done", checkpoint=str(deployed), report=str(result.report_path), sha256=sha256)
        where = "published" if publish else f"kept here (deploy {self.deploy})"
        self.get_logger().info(f"round {rnd.index} done: {deployed} {where}; {json.dumps(summary)}")

    def _start_training(self, strategies, images: int):
        self._training = TrainingProgress.for_round(list(strategies), images, self.cfg)
        return self._training.add

    def _progress_fields(self) -> dict:
        fields = {"state": self._state, "round": self._state_round, "final": self._state_final,
                  **self._round_summary,
                  # uda-ros graph stops the trainer only once the final round is done and published and the
                  # segmentation node, wherever it runs, runs its model.
                  "sha256": self._deployed,
                  "segmentation_sha256": self._nodes.get("segmentation_node", {}).get("model_sha256"),
                  "stall": self._stall.stalled}
        if self._state == "training" and self._training is not None:
            fields.update(self._training.fields())
        return fields

    def _report(self) -> None:
        with self._lock:
            rnd = self.round
        text = "no round" if rnd is None else f"round {rnd.index} of {len(rnd.keyframes)} keyframes in progress"
        self.get_logger().info(f"keyframes stored {self.inputs.keyframe_sync.stats.matched}, test frames stored "
                               f"{self.inputs.test_sync.stats.matched}; {text}")


def main(args: list[str] | None = None) -> None:
    run(TrainerNode, args)


if __name__ == "__main__":
    main()
