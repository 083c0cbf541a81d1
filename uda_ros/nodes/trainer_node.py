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

from rclpy.node import Node

from uda_ros.constants import (TOPIC_COLOR, TOPIC_COLOR_COMPRESSED, TOPIC_MODEL_UPDATE, TOPIC_MULTIVIEW,
                               TOPIC_MULTIVIEW_CONFIDENCE, TOPIC_PREDICTION, TOPIC_REFINED_GRID, TOPIC_REFINED_INFORMED,
                               TOPIC_SEMANTIC_GT)
from uda_ros.errors import InputError
from uda_ros.graph import (TOPIC_KEYFRAME, TOPIC_MODEL_CHUNKS, TOPIC_MULTIVIEW_HIT, TOPIC_NODE_STATUS, TOPIC_ROUND,
                           TOPIC_ROUND_STATUS, TOPIC_SEQUENCE)
from uda_ros.graph.frame_store import FrameStore
from uda_ros.graph.progress import TrainingProgress, node_settings, stage_seconds
from uda_ros.graph.rounds import MC_CONFIDENCE, MC_HIT, Round, SequenceInfo
from uda_ros.graph.trainer_round import (RoundRecord, RoundReport, RoundScoring, TrainerHooks, TrainerStores,
                                        complete_keyframes, deployed_checkpoint, publishes, round_sets, train_round)
from uda_ros.graph.sync import ExactStampSync
from uda_ros.io import image_codec as codec
from uda_ros.nodes.messages import (HEADER, FilePublisher, decode, json_object, latched_qos, ros_type, stamp_of,
                                    state_qos, stream_qos, string)
from uda_ros.nodes.parameters import color_input, declare, declare_faults, declare_fields, set_torch_threads
from uda_ros.nodes.runtime import WarnOnce, forget_dropped_keyframes, guarded, report_progress, run, watch_stall
from uda_ros.pipeline.config import AdaptConfig


#: The trainer's parameters that are the method's settings (pipeline/config.py owns their defaults).
PARAMETERS = {
    "strategy": "strategy whose model the segmentation node gets after each round: mc, ir_g, ir_i, ir_gi",
    "strategies": "strategies trained (pt: the source model as is) and evaluated in every round",
    "epochs": "fine-tuning epochs (ir_gi runs half)",
    "lr": "learning rate (Adam)",
    "batch_size": "batch size",
    "freeze_batchnorm": "keep BatchNorm statistics frozen while fine-tuning (batch 4 of one room is one view's)",
    "loss": "fine-tuning loss: ce or softmax_ce (the paper's code)",
    "seed": "training seed",
    "device": "torch device: cpu or cuda",
    "train_workers": "processes fine-tuning strategies side by side (0: one per strategy up to one per CPU core)",
    "figure_rows": "rows per figure of the report",
    "pseudo_weight": "none (every pseudo-label pixel counts) or confidence (pixels whose map confidence on "
                     "/uda/labels/multiview/confidence is below pseudo_threshold are ignored)",
    "pseudo_threshold": "with pseudo_weight confidence: the confidence (0..1) a pixel needs",
}


class TrainerNode(Node):
    def __init__(self) -> None:
        super().__init__("trainer_node")
        p = lambda name, default, text: declare(self, name, default, text)  # noqa: E731
        self.run_dir = Path(p("run_dir", "runs/graph", "run directory: report.json, report.md; state in RUN_DIR/trainer"))
        model = p("model", "", "source checkpoint every strategy is fine-tuned from (empty: the committed default)")
        self.cfg = AdaptConfig(**declare_fields(self, AdaptConfig, PARAMETERS))
        round_sets(self.cfg)  # a strategy the graph cannot train fails here, before the model loads
        transport = p("color_transport", "raw", "raw (sensor_msgs/Image) or compressed (sensor_msgs/CompressedImage)")
        color_topic = p("color_topic", TOPIC_COLOR, "raw colour topic")
        compressed_topic = p("color_compressed_topic", TOPIC_COLOR_COMPRESSED, "compressed colour topic")
        self.pred_topic = p("prediction_topic", TOPIC_PREDICTION, "Y* of the current model")
        self.gt_topic = p("semantic_gt_topic", TOPIC_SEMANTIC_GT, "mono8 ground truth (evaluation only)")
        label_topics = {"mc": p("multiview_topic", TOPIC_MULTIVIEW, "Y^MC"),
                        "ir_g": p("grid_topic", TOPIC_REFINED_GRID, "Y^IR grid"),
                        "ir_i": p("informed_topic", TOPIC_REFINED_INFORMED, "Y^IR informed")}
        update_topic = p("model_update_topic", TOPIC_MODEL_UPDATE, "where new checkpoint paths are published")
        chunks_topic = p("model_chunks_topic", TOPIC_MODEL_CHUNKS, "where new checkpoints' bytes go, in chunks")
        chunk_kb = p("model_chunk_kb", 1024, "bytes per chunk on model_chunks_topic, in KiB")
        self.capacity = p("sync_capacity", 30, "messages buffered per topic while waiting for the rest of a frame")
        self.label_timeout = p("label_timeout_s", 60.0, "a round trains once no label arrived for this long")
        self.frame_grace = p("frame_grace_s", 5.0, "after this long a round stops waiting for keyframes whose "
                                                   "colour/Y* were never stored")
        test_bag = p("test_bag", "", "score every round on this bag read from disk, with its rooms (an experiment's "
                                     "second walk; empty: the test frames received so far)")
        source_bags = p("source_test_bags", [], "source-domain bags every round's models are also scored on, "
                                                "their frames pooled (forgetting; empty: none)")
        source_replay = p("source_replay", 0, "labelled source-domain frames every round also fine-tunes on, against "
                                              "forgetting (0: none; picked evenly from source_replay_bags)")
        replay_bags = p("source_replay_bags", [], "bags of labelled source-domain frames (e.g. rooms the source "
                                                 "model was trained on) to rehearse with")
        self.deploy = p("deploy", "final", "when the deployed strategy's model goes to the segmentation node: final "
                                           "(after the final round: the map takes Y* of the source model all along), "
                                           "every_round (later Y* come from adapted models: a self-training loop) "
                                           "or never")
        threads = p("torch_threads", 0, "torch intra-op threads (0: torch's default)")
        qos = stream_qos(p("qos_depth", 10, "subscription queue depth"),
                            p("qos_reliability", "reliable", "reliable or best_effort"))
        log_period = p("log_period_s", 10.0, "seconds between progress lines")
        self.faults = declare_faults(self)
        self.color_topic, color_type = color_input(transport, color_topic, compressed_topic)

        from uda_ros.graph.transfer import file_sha256
        from uda_ros.models.checkpoint import load_source_model

        publishes(self.deploy, final=True)  # a bad value fails here, before anything loads
        set_torch_threads(threads)
        self.model_path, self.source_model, meta = load_source_model(model, self.cfg.device)
        # The model the segmentation node runs until a round's is published; hashed once, not every round.
        self._source_sha256 = None if self.deploy == "every_round" else file_sha256(self.model_path)
        self.test_bag = Path(test_bag) if test_bag else None
        if self.test_bag is not None and not self.test_bag.exists():
            raise InputError(f"test_bag {test_bag}: no such bag")
        self.source_frames = self._source_frames(source_bags)
        self.rehearsal = self._rehearsal(replay_bags, source_replay)
        self.model_name = meta.get("model_name") or getattr(self.source_model, "model_name", None)
        self.state_dir = self.run_dir / "trainer"
        self.record = RoundRecord(self.state_dir)
        self.frames = FrameStore(self.state_dir / "frames")
        self.test = FrameStore(self.state_dir / "test")
        self.sequence = SequenceInfo()
        self._make_syncs()
        self.round: Round | None = None  # the round being collected or trained
        self._state, self._state_round, self._state_final = "idle", None, False
        self._round_summary: dict = {}  # the last finished round's mIoU, for the console
        self._training: TrainingProgress | None = None
        self._last_label = self._round_started = 0.0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._warn = WarnOnce(self)
        self._nodes: dict[str, dict] = {}  # the other nodes' latest /uda/status
        self._deployed: str | None = None  # SHA-256 of the model the segmentation node is to run (None: no round yet)
        self._arrived = 0  # keyframe announcements and test colour heard, for the stall check
        self._stall = watch_stall(self, "trainer frames", self.faults.stall_s, self._stall_counts)

        self._status_pub = self.create_publisher(ros_type(codec.STRING), TOPIC_ROUND_STATUS, latched_qos())
        self._update_pub = self.create_publisher(ros_type(codec.STRING), update_topic, latched_qos())
        if chunk_kb <= 0:
            raise InputError(f"model_chunk_kb must be positive, got {chunk_kb}")
        self._chunk_pub = FilePublisher(self, chunks_topic, chunk_kb * 1024)
        self._write_progress = report_progress(self, self.run_dir, self._progress_fields)
        self._republish_last_model()
        self._resume_round()
        sub = lambda msgtype, topic, fn, q=qos: self.create_subscription(  # noqa: E731
            ros_type(msgtype), topic, guarded(self, self._warn, topic, fn), q, raw=True)
        sub(codec.STRING, TOPIC_SEQUENCE, self._on_sequence, state_qos())
        sub(codec.STRING, TOPIC_ROUND, self._on_round, state_qos())
        sub(codec.STRING, TOPIC_NODE_STATUS, self._on_node_status, latched_qos(100))
        sub(color_type, self.color_topic, self._on_frame_part(self.color_topic, color_type, codec.decode_color))
        sub(codec.IMAGE, self.pred_topic, self._on_frame_part(self.pred_topic, codec.IMAGE, codec.decode_mono8))
        sub(codec.IMAGE, self.gt_topic, self._on_frame_part(self.gt_topic, codec.IMAGE, codec.decode_mono8))
        sub(HEADER, TOPIC_KEYFRAME, self._on_frame_part(TOPIC_KEYFRAME, HEADER, None), stream_qos(100))
        for name, topic in {**label_topics, MC_HIT: TOPIC_MULTIVIEW_HIT,
                            MC_CONFIDENCE: TOPIC_MULTIVIEW_CONFIDENCE}.items():
            sub(codec.IMAGE, topic, self._on_label(name, topic), stream_qos(1000))
        forget_dropped_keyframes(self, self._warn, self.frames)
        self._worker = threading.Thread(target=self._round_loop, daemon=True)
        self._worker.start()
        self.create_timer(log_period, self._report)

    def _source_frames(self, bags: list[str]) -> list:
        from uda_ros.train.datasets import bag_frames, labeled_arrays

        frames = [pair for bag in bags
                  for pair in zip(*labeled_arrays(bag_frames(bag), source=f"source_test_bags {bag}"), strict=True)]
        if frames:
            self.get_logger().info(f"every round is also scored on {len(frames)} source-domain frames of "
                                   f"{len(bags)} bags (source_test_bags)")
        return frames

    def _rehearsal(self, bags: list[str], count: int) -> list:
        from uda_ros.train.rehearsal import rehearsal_frames

        if count < 0:
            raise InputError(f"source_replay must be >= 0, got {count}")
        pairs = rehearsal_frames(bags, count)
        if pairs:
            self.get_logger().info(f"every round also fine-tunes on {len(pairs)} labelled source-domain frames of "
                                   f"{len(bags)} bags (source_replay)")
        return pairs

    # --- collecting ---------------------------------------------------------------------------------

    def _make_syncs(self) -> None:
        gt = [self.gt_topic] if self.sequence.has_semantic_gt else []
        self.keyframe_sync = ExactStampSync([self.color_topic, self.pred_topic, TOPIC_KEYFRAME, *gt], capacity=self.capacity)
        self.test_sync = ExactStampSync([self.color_topic, self.gt_topic], capacity=self.capacity)

    def _on_sequence(self, raw: bytes) -> None:
        sequence = SequenceInfo.from_json(decode(raw, codec.STRING, TOPIC_SEQUENCE).data)
        if sequence != self.sequence:
            self.sequence = sequence
            self._make_syncs()
            self.get_logger().info(f"sequence {sequence.source}: test frames from {sequence.test_start_ns} ns, "
                                   f"ground truth {'yes' if sequence.has_semantic_gt else 'no'}")

    def _on_node_status(self, raw: bytes) -> None:
        status = json_object(raw, TOPIC_NODE_STATUS, {"node": str}, required=("node",))
        with self._lock:
            self._nodes[status.pop("node")] = status

    def _on_frame_part(self, topic: str, msgtype: str, decoder):
        names = {self.color_topic: "rgb", self.pred_topic: "pt", self.gt_topic: "gt"}

        def take(raw: bytes) -> None:
            msg = decode(raw, msgtype, topic)
            stamp, value = stamp_of(msg), None if decoder is None else decoder(msg, topic)
            test = self.sequence.is_test(stamp)
            # Test colour counts only where ground truth comes to complete it.
            self._arrived += topic == TOPIC_KEYFRAME or (test and topic == self.color_topic
                                                         and self.sequence.has_semantic_gt)
            if test and topic in (self.color_topic, self.gt_topic):
                match, store = self.test_sync.add(topic, stamp, value), self.test
            elif not test:
                if topic not in self.keyframe_sync.topics:
                    raise InputError(f"{topic}: message at {stamp} ns for an adapt frame, but {TOPIC_SEQUENCE} says "
                                     "the sequence has no ground truth; skipped")
                match, store = self.keyframe_sync.add(topic, stamp, value), self.frames
            else:
                return
            if match is not None:
                for held, line in match.warnings:
                    self._warn(held, line)
                if match.jump is not None:
                    # Frames are stored by stamp: a replayed frame replaces itself; the render node drops the
                    # keyframes of before the jump with reset_map.
                    self.get_logger().warning(f"{match.jump.describe()}: {'test' if test else 'keyframe'} sync "
                                              f"restarted (on_time_jump {self.faults.on_time_jump})")
                store.put_many(match.stamp_ns, {names[t]: v for t, v in match.items.items() if t in names})
        return take

    def _stall_counts(self) -> tuple[int, int, str]:
        k, t = self.keyframe_sync.stats, self.test_sync.stats
        return self._arrived, k.matched + t.matched, f"keyframes: {k.describe()}; test frames: {t.describe()}"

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
        while not self._stop.wait(1.0):
            with self._lock:
                rnd, now = self.round, time.monotonic()
                idle, age = now - self._last_label, now - self._round_started
            if rnd is None:
                continue
            complete = len(complete_keyframes(rnd, self.frames, self._labels(rnd), round_sets(self.cfg)))
            # A keyframe whose colour or Y* never got here (dropped by a busy segmentation node, or sent while
            # this node was down) will not come any more once the round is a few seconds old.
            stored = set(self.frames.stamps("rgb", "pt"))
            expected = len(rnd.keyframes) if age < self.frame_grace else sum(s in stored for s in rnd.keyframes)
            if complete < expected and idle < self.label_timeout:
                continue
            if complete < len(rnd.keyframes):
                self.get_logger().warning(
                    f"round {rnd.index}: training on {complete} of {len(rnd.keyframes)} keyframes "
                    f"({len(rnd.keyframes) - expected} without stored colour/Y*, {expected - complete} without labels "
                    f"after {idle:.0f} s)")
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
                hooks=TrainerHooks(self.get_logger().info, self._start_training), rehearsal=self.rehearsal)
        except Exception as exc:  # noqa: BLE001 - the node must survive a failed round and say why
            detail = str(exc) if isinstance(exc, (InputError, ValueError)) else traceback.format_exc()
            self.get_logger().error(f"round {rnd.index} failed: {detail}")
            self._status(rnd, "failed", error=str(exc))
            self.record.mark_failed(rnd.index, str(exc))
            if rnd.final:  # scripts/run_graph.sh stops waiting for a report when it sees this
                write_json(self.run_dir / "failed.json", {"round": rnd.index, "error": str(exc)})
            return
        outcome = result.outcome
        deployed = deployed_checkpoint(outcome.checkpoints, self.cfg.strategy, self.get_logger().warning)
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
        self.get_logger().info(f"keyframes stored {self.keyframe_sync.stats.matched}, test frames stored "
                               f"{self.test_sync.stats.matched}; {text}")

    def close(self) -> None:
        self._stop.set()
        self._worker.join(timeout=5.0)


def main(args: list[str] | None = None) -> None:
    run(TrainerNode, args)


if __name__ == "__main__":
    main()
