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

import time
from pathlib import Path

from uda_ros.constants import TOPIC_MULTIVIEW_CONFIDENCE
from uda_ros.graph import (TOPIC_INSTANCE3D_HIT, TOPIC_KEYFRAME, TOPIC_MULTIVIEW_HIT, TOPIC_NODE_STATUS, TOPIC_ROUND,
                           TOPIC_ROUND_STATUS, TOPIC_SEQUENCE)
from uda_ros.graph.params.trainer import TrainerParams
from uda_ros.graph.rounds import INSTANCE_HIT, MC_CONFIDENCE, MC_HIT, Round, SequenceInfo
from uda_ros.graph.trainer import Trainer, round_failure
from uda_ros.graph.trainer_collect import Collecting, jump_line, sequence_line
from uda_ros.graph.trainer_round import TrainerHooks, publishes, round_sets
from uda_ros.graph.trainer_status import TrainerStatus, done_line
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
        color_topic, color_type = p.color_input
        set_torch_threads(p.torch_threads)
        self.trainer = Trainer(p, self.get_logger().info)
        self.record, self.inputs, self.frames = self.trainer.record, self.trainer.inputs, self.trainer.inputs.frames
        self.collecting = Collecting()  # the round being collected or trained
        self.status = TrainerStatus(self.trainer.cfg)
        self._stall = watch_stall(self, "trainer frames", p.faults.stall_s, self.inputs.stall_counts)

        self._status_pub = self.create_publisher(ros_type(codec.STRING), TOPIC_ROUND_STATUS, latched_qos())
        self._update_pub = self.create_publisher(ros_type(codec.STRING), p.model_update_topic, latched_qos())
        self._chunk_pub = FilePublisher(self, p.model_chunks_topic, p.model_chunk_kb * 1024)
        self._write_progress = report_progress(self, Path(p.run_dir), lambda: self.status.fields(self._stall.stalled))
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
            self.get_logger().info(sequence_line(sequence))

    def _on_node_status(self, raw: bytes) -> None:
        self.status.node_status(json_object(raw, TOPIC_NODE_STATUS, {"node": str}, required=("node",)))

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
                self.get_logger().warning(jump_line(match.jump, test, self.params.on_time_jump))
        return take

    def _on_label(self, name: str, topic: str):
        def take(raw: bytes) -> None:
            msg = decode(raw, codec.IMAGE, topic)
            stamp = codec.stamp_ns(msg)
            self.collecting.add_label(stamp, lambda rnd: self.record.labels(rnd.index).put(
                stamp, name, codec.decode_mono8(msg, topic)))
        return take

    # --- rounds -------------------------------------------------------------------------------------

    def _status(self, rnd: Round, state: str, **extra) -> None:
        self._status_pub.publish(string(self.status.enter(rnd, state, **extra)))
        self._write_progress()

    def _deploy(self, checkpoint: Path, publish: bool) -> str:
        """The checkpoint's bytes, then its path, to the segmentation nodes; returns its SHA-256. Without
        publish (deploy does not hand this round's over) nothing is: they go on with the source model, whose
        SHA-256 it returns."""
        if not publish:
            self.status.deployed = self.trainer.source_sha256
            return self.trainer.source_sha256
        t0 = time.perf_counter()
        header = self._chunk_pub.publish(checkpoint)
        self._update_pub.publish(string(str(checkpoint)))
        self.get_logger().info(f"published {header.describe()} in {header.chunks} chunks "
                               f"({time.perf_counter() - t0:.2f} s)")
        self.status.deployed = header.sha256
        return header.sha256

    def _republish_last_model(self) -> None:
        """After a restart: the newest finished round's model again, for segmentation nodes that restart too."""
        if (info := self.record.last_done()) is not None:
            try:
                final = self.record.announced(info["round"]).final
                sha256 = self._deploy(Path(info["deployed"]), publishes(self.params.deploy, final))
            except (OSError, ValueError) as exc:
                self.get_logger().warning(f"round {info['round']}'s model not published again: {exc}")
                return
            self._status(self.record.announced(info["round"]), "done", sha256=sha256)

    def _resume_round(self) -> None:
        """After a restart: carry on with the round that was being collected or trained."""
        if (rnd := self.record.unfinished()) is not None:
            self.collecting.start(rnd)
            self.get_logger().info(f"resuming round {rnd.index}: {len(rnd.keyframes)} keyframes")
            self._status(rnd, "collecting")

    def _on_round(self, raw: bytes) -> None:
        rnd = Round.from_json(decode(raw, codec.STRING, TOPIC_ROUND).data)
        if (state := self.record.state(rnd.index)) is not None:
            self._status(rnd, state)
            return
        if not self.collecting.start(rnd, self.record.announce):
            return
        self.get_logger().info(f"collecting round {rnd.index}: {len(rnd.keyframes)} keyframes")
        self._status(rnd, "collecting")

    def _round_loop(self) -> None:
        p = self.params
        while not self.stopping.wait(1.0):
            due = self.collecting.due(self.frames, self.record, round_sets(self.trainer.cfg), p.frame_grace_s,
                                      p.label_timeout_s)
            if due is None:
                continue
            rnd, complete, short = due
            if short is not None:
                self.get_logger().warning(f"round {rnd.index}: {short}")
            self._train(rnd, complete)
            self.collecting.finish(rnd)

    def _train(self, rnd: Round, complete: int) -> None:
        self._status(rnd, "training", keyframes=complete)
        log = self.get_logger().info
        try:
            result = self.trainer.train(rnd, self.status.nodes(),
                                        TrainerHooks(log, self.get_logger().warning, self.status.start_training))
        except Exception as exc:  # noqa: BLE001 - the node must survive a failed round and say why
            self.get_logger().error(f"round {rnd.index} failed: {round_failure(exc)}")
            self._status(rnd, "failed", error=str(exc))
            self.trainer.fail(rnd, str(exc))
            return
        self.trainer.done(rnd, result, log)
        summary, deployed = self.status.round_done(result), result.deployed
        publish = publishes(self.params.deploy, rnd.final)
        sha256 = self._deploy(deployed, publish)
        self._status(rnd, "done", checkpoint=str(deployed), report=str(result.report_path), sha256=sha256)
        log(done_line(rnd, deployed, None if publish else self.params.deploy, summary))

    def _report(self) -> None:
        self.get_logger().info(self.inputs.describe(self.collecting.current()))


def main(args: list[str] | None = None) -> None:
    run(TrainerNode, args)


if __name__ == "__main__":
    main()
