"""Bag player node: publishes a contract bag frame by frame, marks the test split, starts the final round.

Before the first frame it publishes the sequence description (SequenceInfo, latched on
/uda/sequence): frames from test_start_ns on are the last (1 - adapt_fraction) of the bag, as in
`uda-ros adapt`, and are segmented and evaluated but never mapped or trained on (with test_bag:
every frame of the bag adapts and the test bag's frames follow), and, for bags of a simulated
building, which room each frame shows (sim.json "rooms"; SequenceInfo.rooms). Playback is at a
real-time factor (`rate`), or as fast as the graph consumes it (`rate` 0 with flow control): after
each frame the player waits, up to ack_timeout_s, for a message with the frame's stamp on every
topic in `wait_for`, and for frames with a pose also in `wait_for_posed` (the mapper's
acknowledgement); a frame not acknowledged in time is sent again once every node is up (a node
restarted mid-run). At the end of the bag it waits for the last frame, then calls /uda/adapt.
Progress is kept in RUN_DIR/player/progress.json: a restarted player resumes after the last frame
it sent. With passes > 1 the bag is played again from its start after its end: each pass after the
first goes back in time, as a bag replayed on a robot does (docs/ROBOT.md "Faults and restarts").
"""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

from rclpy.node import Node

from uda_ros.constants import TOPIC_PREDICTION
from uda_ros.errors import InputError
from uda_ros.graph import SERVICE_ADAPT, TOPIC_MAP_INTEGRATED, TOPIC_ROUND, TOPIC_ROUND_STATUS, TOPIC_SEQUENCE
from uda_ros.graph.rounds import Round, SequenceInfo, parse_round_status
from uda_ros.io import image_codec as codec
from uda_ros.io.bag_reader import BagReader
from uda_ros.io.sim_rooms import played_rooms
from uda_ros.io.split import adapt_count, restamped, shift_to_follow
from uda_ros.io.topics import BagTopics
from uda_ros.nodes.messages import (TRIGGER, decode, encode, latched_qos, ros_type, stamp_of, state_qos, stream_qos,
                                    string)
from uda_ros.nodes.parameters import declare, declare_faults
from uda_ros.nodes.runtime import WarnOnce, call_trigger, guarded, report_progress, run
from uda_ros.pipeline.config import AdaptConfig


class BagPlayerNode(Node):
    def __init__(self) -> None:
        super().__init__("bag_player_node")
        p = lambda name, default, text: declare(self, name, default, text)  # noqa: E731
        bag = p("bag", "", "contract bag to play (rosbag2 directory or .mcap)")
        self.rate = p("rate", 0.0, "real-time factor (0: as fast as flow control allows)")
        self.test_rate = p("test_rate", -1.0, "real-time factor of the test frames, which are only evaluated "
                                              "(-1: rate; 0: as fast as flow control allows)")
        self.flow_control = p("flow_control", True, "wait for the graph's acknowledgements of each frame")
        self.pause_for_rounds = p("pause_for_rounds", False, "pause while a round announced on /uda/round is not done "
                                                             "(an experiment's lockstep: no round is coalesced)")
        self.ack_timeout = p("ack_timeout_s", 30.0, "seconds to wait for one frame's acknowledgements")
        self.resend_attempts = p("resend_attempts", 3, "times an unacknowledged frame is sent again (flow control)")
        self.wait_for = p("wait_for", [TOPIC_PREDICTION], "topics that must echo every frame's stamp")
        self.wait_for_posed = p("wait_for_posed", [TOPIC_MAP_INTEGRATED], "topics that must echo the stamp of "
                                                                          "frames with a pose")
        self.wait_for_nodes = p("wait_for_nodes", [], "node names whose subscriptions must be up before playing")
        self.startup_timeout = p("startup_timeout_s", 300.0, "seconds to wait for those nodes")
        self.start_delay = p("start_delay_s", 1.0, "pause after they are up, for DDS matching")
        adapt_fraction = p("adapt_fraction", AdaptConfig.adapt_fraction,
                           "leading fraction of the frames that adapt; the rest test")
        test_bag = p("test_bag", "", "second sequence to test on, played after the bag (then every frame of bag "
                                     "adapts), as `uda-ros adapt --test-bag`")
        self.color_format = p("color_format", "rgb8", "colour encoding: rgb8, bgr8, jpeg or png (lossy jpeg changes "
                                                      "Y* against uda-ros adapt)")
        self.depth_encoding = p("depth_encoding", "32FC1", "depth encoding: 32FC1 (lossless) or 16UC1")
        self.adapt_at_end = p("adapt_at_end", True, "call /uda/adapt after the last frame")
        self.settle = p("settle_s", 2.0, "seconds between the last frame and /uda/adapt")
        self.adapt_timeout = p("adapt_timeout_s", 60.0, "seconds to wait for the /uda/adapt service")
        run_dir = Path(p("run_dir", "runs/graph", "run directory (progress in RUN_DIR/player)"))
        resume = p("resume", True, "skip the frames a previous run of this player already sent")
        depth = p("qos_depth", 10, "publisher queue depth")
        self.passes = p("passes", 1, "times the bag is played in a row; each pass after the first goes back in time, "
                                     "which the nodes handle as on_time_jump says (a resumed player resumes the first)")
        self.faults = declare_faults(self, ("on_time_jump",))
        if not bag:
            raise InputError("parameter bag is required (bag:=PATH)")
        if self.color_format not in codec.COLOR_FORMATS or self.depth_encoding not in codec.DEPTH_ENCODINGS:
            raise InputError(f"color_format {self.color_format!r} / depth_encoding {self.depth_encoding!r} unknown")
        if self.passes < 1:
            raise InputError(f"passes must be >= 1, got {self.passes}")
        if not 0.0 < adapt_fraction <= 1.0:
            raise InputError(f"adapt_fraction must be in (0, 1], got {adapt_fraction}")

        self.topics = BagTopics()
        self.reader = BagReader(bag, self.topics)
        self.progress_path = run_dir / "player" / "progress.json"
        self.resume_after = (json.loads(self.progress_path.read_text())["last_stamp_ns"]
                             if resume and self.progress_path.exists() else -1)
        stamps = self.reader.stamps()  # the split is over the frames the reader yields, like adapt's
        played = [(bag, list(stamps))]
        self.test_reader, self.test_shift = None, 0
        if test_bag:
            # Cross-sequence protocol: the whole bag adapts; the test bag's frames follow it and are only
            # segmented and evaluated.
            self.test_reader = BagReader(test_bag, self.topics)
            test_stamps = self.test_reader.stamps()
            if not test_stamps:
                raise InputError(f"{test_bag}: no frames to test on")
            self.test_shift = shift_to_follow(stamps, test_stamps)
            played.append((test_bag, [s + self.test_shift for s in test_stamps]))
            n_adapt = len(stamps)
            stamps += [s + self.test_shift for s in test_stamps]
        else:
            n_adapt = adapt_count(len(self.reader), adapt_fraction)
        self.sequence = SequenceInfo(source=str(Path(bag).resolve()), frames=len(stamps), adapt_frames=min(n_adapt, len(stamps)),
                                     test_start_ns=stamps[n_adapt] if n_adapt < len(stamps) else None,
                                     has_semantic_gt=self.reader.has_semantic_gt,
                                     has_instance_gt=self.reader.has_instance_gt, rooms=played_rooms(played))
        self._acks: dict[str, set[int]] = {}
        self._acked = threading.Condition()
        self.sent = 0
        self.ack_timeouts = 0
        self.lost = 0  # frames given up on after resend_attempts (report.json frames.lost)
        self._stop = threading.Event()
        self._warn = WarnOnce(self)
        self._write_progress = report_progress(self, run_dir, lambda: {
            "played": self.sent, "frames": self.sequence.frames * self.passes, "lost": self.lost})

        t = self.topics
        qos = stream_qos(depth)
        color_topic, color_type = ((t.color_compressed, codec.COMPRESSED_IMAGE)
                                   if self.color_format in ("jpeg", "png") else (t.color, codec.IMAGE))
        self._pubs = {name: self.create_publisher(ros_type(msgtype), topic, qos) for name, topic, msgtype in (
            ("color", color_topic, color_type), ("depth", t.depth, codec.IMAGE), ("info", t.camera_info, codec.CAMERA_INFO),
            ("pose", t.pose, codec.POSE_STAMPED), ("gt", t.semantic_gt, codec.IMAGE), ("instance", t.instance_gt, codec.IMAGE))}
        self._seq_pub = self.create_publisher(ros_type(codec.STRING), TOPIC_SEQUENCE, latched_qos())
        self._seq_pub.publish(string(self.sequence.to_json()))
        self._adapt = self.create_client(ros_type(TRIGGER), SERVICE_ADAPT)
        self._rounds = [-1, -1]  # the newest round announced, the newest over (done or failed)
        self._round_over = threading.Event()
        if self.pause_for_rounds:
            self.create_subscription(ros_type(codec.STRING), TOPIC_ROUND,
                                     guarded(self, self._warn, TOPIC_ROUND, self._on_round), state_qos(), raw=True)
            self.create_subscription(ros_type(codec.STRING), TOPIC_ROUND_STATUS,
                                     guarded(self, self._warn, TOPIC_ROUND_STATUS, self._on_round_status),
                                     state_qos(), raw=True)
        self.get_logger().info(f"{bag}: {len(stamps)} frames, {self.sequence.adapt_frames} adapt, test from "
                               f"{self.sequence.test_start_ns} ns" + (f"; resuming after {self.resume_after} ns"
                                                                      if self.resume_after >= 0 else ""))
        self._worker = threading.Thread(target=self._play, daemon=True)
        self._worker.start()

    # --- rounds (pause_for_rounds) ------------------------------------------------------------------

    def _on_round(self, raw: bytes) -> None:
        self._rounds[0] = max(self._rounds[0], Round.from_json(decode(raw, codec.STRING, TOPIC_ROUND).data).index)

    def _on_round_status(self, raw: bytes) -> None:
        status = parse_round_status(decode(raw, codec.STRING, TOPIC_ROUND_STATUS).data)
        if status["state"] in ("done", "failed"):
            self._rounds[1] = max(self._rounds[1], status["round"])
            self._round_over.set()

    def _await_round(self) -> bool:
        """With pause_for_rounds: returns once no announced round is still being collected or trained; True
        when it paused."""
        if self._rounds[0] <= self._rounds[1]:
            return False
        self.get_logger().info(f"pausing for round {self._rounds[0]}")
        while self._rounds[0] > self._rounds[1] and not self._stop.is_set():
            self._round_over.wait(1.0)
            self._round_over.clear()
        return True

    # --- acknowledgements ---------------------------------------------------------------------------

    def _subscribe_acks(self) -> None:
        """Subscribes to each acknowledgement topic with the type the graph advertises for it."""
        for topic in dict.fromkeys([*self.wait_for, *self.wait_for_posed]):
            deadline = time.monotonic() + self.startup_timeout
            msgtype = None
            while msgtype is None and time.monotonic() < deadline and not self._stop.is_set():
                msgtype = dict(self.get_topic_names_and_types()).get(topic, [None])[0]
                if msgtype is None:
                    time.sleep(0.2)
            if msgtype is None:
                raise InputError(f"{topic}: nobody publishes it; cannot use it for flow control")
            self._acks[topic] = set()
            self.create_subscription(ros_type(msgtype), topic,
                                     guarded(self, self._warn, topic, self._on_ack(topic, msgtype)),
                                     stream_qos(100), raw=True)

    def _on_ack(self, topic: str, msgtype: str):
        def take(raw: bytes) -> None:
            stamp = stamp_of(decode(raw, msgtype, topic))
            with self._acked:
                self._acks[topic].add(stamp)
                self._acked.notify_all()
        return take

    def _await_acks(self, stamp: int, topics: list[str]) -> list[str]:
        """Waits for `stamp` on every topic; returns the topics that did not echo it in time."""
        deadline = time.monotonic() + self.ack_timeout
        missing = []
        with self._acked:
            for topic in topics:
                if not self._acked.wait_for(lambda topic=topic: stamp in self._acks[topic] or self._stop.is_set(),
                                            max(0.0, deadline - time.monotonic())):
                    self.ack_timeouts += 1
                    missing.append(topic)
                    self.get_logger().warning(f"{topic}: no message for frame {stamp} ns within {self.ack_timeout:.0f} s")
            for seen in self._acks.values():  # older stamps are never waited for again
                seen.difference_update([s for s in seen if s <= stamp])
        return missing

    def _send(self, frame, topics: list[str], rate: float) -> None:
        """Publishes a frame; with flow control, sends it again while a node that acknowledges it was away.

        A node killed and restarted mid-run misses what was sent meanwhile: the frame is resent
        (up to resend_attempts times) once every node in wait_for_nodes is up again. Nodes that already
        have the frame reject the repeated stamp (logged), so a resend never integrates a frame twice.
        """
        for attempt in range(self.resend_attempts + 1):
            if attempt:
                self.get_logger().warning(f"frame {frame.stamp_ns} ns: sending it again ({attempt}/{self.resend_attempts}) "
                                          "once every node is up")
                self._await_nodes()
                self._stop.wait(self.start_delay)
            self._publish(frame)
            if not (self.flow_control and rate == 0) or not (missing := self._await_acks(frame.stamp_ns, topics)):
                return
            if self._stop.is_set():
                return
        self.lost += 1
        self.get_logger().warning(f"frame {frame.stamp_ns} ns: no acknowledgement on {', '.join(missing)} after "
                                  f"{self.resend_attempts} resends; given up, going on ({self.lost} lost so far)")
        self._write_progress()

    def _await_nodes(self) -> None:
        deadline = time.monotonic() + self.startup_timeout
        missing = list(self.wait_for_nodes)
        while missing and time.monotonic() < deadline and not self._stop.is_set():
            names = dict((n, ns) for n, ns in self.get_node_names_and_namespaces())
            # Nodes create their subscriptions last, after loading models and maps: up = subscribed.
            missing = [n for n in missing if not (n in names and self.get_subscriber_names_and_types_by_node(n, names[n]))]
            if missing:
                time.sleep(0.5)
        if missing:
            self.get_logger().warning(f"nodes not up after {self.startup_timeout:.0f} s: {', '.join(missing)}; playing anyway")

    # --- playback -----------------------------------------------------------------------------------

    def _publish(self, frame) -> None:
        s, pub = frame.stamp_ns, self._pubs
        pub["info"].publish(encode(codec.encode_camera_info(frame.intrinsics, s)))
        pub["depth"].publish(encode(codec.encode_depth(frame.depth, s, self.depth_encoding)))
        if frame.pose is not None:
            pub["pose"].publish(encode(codec.encode_pose(frame.pose, s)))
        if frame.semantic_gt is not None:
            pub["gt"].publish(encode(codec.encode_mono8(frame.semantic_gt, s)))
        if frame.instance_gt is not None:
            pub["instance"].publish(encode(codec.encode_instance(frame.instance_gt, s)))
        pub["color"].publish(encode(codec.encode_color(frame.rgb, s, self.color_format)))

    def _frames(self):
        for n in range(self.passes):
            if n:
                self.get_logger().warning(f"pass {n + 1} of {self.passes}: playing the bag again from its start, back "
                                          f"in time; the nodes take it as a time jump (on_time_jump "
                                          f"{self.faults.on_time_jump})")
            yield from ((n, f) for f in self.reader)
            if self.test_reader is not None:
                yield from ((n, f) for f in restamped(self.test_reader, self.test_shift))

    def _play(self) -> None:
        from uda_ros.io.atomic import write_json

        try:
            self._await_nodes()
            if self.flow_control:
                self._subscribe_acks()
        except InputError as exc:
            self.get_logger().error(f"{exc}; playing without flow control")
            self.flow_control = False
        self._stop.wait(self.start_delay)
        t_start, first, last, topics, rate = time.monotonic(), None, None, [], self.rate
        for n, frame in self._frames():
            if self._stop.is_set():
                return
            if n == 0 and frame.stamp_ns <= self.resume_after:
                continue
            if self._await_round():
                first = None  # the real-time clock starts again after the pause
            frame_rate = self.test_rate if self.sequence.is_test(frame.stamp_ns) and self.test_rate >= 0 else self.rate
            if first is None or frame_rate != rate:  # the clock starts again where the rate changes
                t_start, first, rate = time.monotonic(), frame.stamp_ns, frame_rate
            if rate > 0:
                self._stop.wait(max(0.0, t_start + (frame.stamp_ns - first) / 1e9 / rate - time.monotonic()))
            topics = self.wait_for + (self.wait_for_posed if frame.pose is not None else [])
            self._send(frame, topics, rate)
            self.sent += 1
            last = frame.stamp_ns
            write_json(self.progress_path, {"last_stamp_ns": last, "sent": self.sent})
            if self.sent % 50 == 0:
                self.get_logger().info(f"sent {self.sent} frames ({self.ack_timeouts} acknowledgement timeouts)")
        if self.flow_control and rate > 0 and last is not None:
            self._await_acks(last, topics)
        self.get_logger().info(f"end of bag: {self.sent} frames sent, {self.ack_timeouts} acknowledgement timeouts")
        self._stop.wait(self.settle)
        if self.adapt_at_end and not self._stop.is_set():
            self._call_adapt()

    def _call_adapt(self) -> None:
        try:
            response = call_trigger(self._adapt, self.adapt_timeout, self.adapt_timeout)
        except TimeoutError as exc:
            self.get_logger().error(f"{SERVICE_ADAPT}: {exc}")
            return
        self.get_logger().info(f"{SERVICE_ADAPT}: {response.message}")

    def close(self) -> None:
        self._stop.set()
        with self._acked:
            self._acked.notify_all()
        self._worker.join(timeout=5.0)


def main(args: list[str] | None = None) -> None:
    run(BagPlayerNode, args)


if __name__ == "__main__":
    main()
