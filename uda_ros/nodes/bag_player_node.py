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

from pathlib import Path

from uda_ros.errors import InputError
from uda_ros.graph import SERVICE_ADAPT, TOPIC_ROUND, TOPIC_ROUND_STATUS, TOPIC_SEQUENCE
from uda_ros.graph.params.bag_player import BagPlayerParams
from uda_ros.graph.playback import (Acks, Playback, PlayerProgress, RateClock, RoundPause, frame_messages, frame_topics,
                                    pass_line, playing_line, poll)
from uda_ros.graph.rounds import Round, parse_round_status
from uda_ros.io import image_codec as codec
from uda_ros.io.topics import BagTopics
from uda_ros.nodes.messages import (TRIGGER, decode, encode, latched_qos, ros_type, stamp_of, state_qos, stream_qos,
                                    string)
from uda_ros.nodes.node_base import UdaNode
from uda_ros.nodes.runtime import call_trigger, report_progress, run


class BagPlayerNode(UdaNode[BagPlayerParams]):
    def __init__(self) -> None:
        super().__init__("bag_player_node", BagPlayerParams)
        p = self.params
        if not p.bag:
            raise InputError("parameter bag is required (bag:=PATH)")
        self.flow_control = p.flow_control  # off when the acknowledgement topics cannot be subscribed to
        self.topics = BagTopics()
        self.playback = Playback.open(p.bag, p.test_bag, p.adapt_fraction, self.topics)
        self.sequence = self.playback.sequence
        self._progress = PlayerProgress(p.run_dir)
        self.resume_after = self._progress.resume_after() if p.resume else -1
        self._acks = Acks()
        self.sent = 0
        self.ack_timeouts = 0
        self.lost = 0  # frames given up on after resend_attempts (report.json frames.lost)
        self._write_progress = report_progress(self, Path(p.run_dir), lambda: {
            "played": self.sent, "frames": self.sequence.frames * p.passes, "lost": self.lost})

        qos = stream_qos(p.qos_depth)
        self._pubs = {name: self.create_publisher(ros_type(msgtype), topic, qos)
                      for name, (topic, msgtype) in frame_topics(self.topics, p.color_format).items()}
        self._seq_pub = self.create_publisher(ros_type(codec.STRING), TOPIC_SEQUENCE, latched_qos())
        self._seq_pub.publish(string(self.sequence.to_json()))
        self._adapt = self.create_client(ros_type(TRIGGER), SERVICE_ADAPT)
        self._rounds = RoundPause()
        if p.pause_for_rounds:
            self.subscribe(codec.STRING, TOPIC_ROUND, self._on_round, state_qos())
            self.subscribe(codec.STRING, TOPIC_ROUND_STATUS, self._on_round_status, state_qos())
        self.get_logger().info(playing_line(p.bag, self.sequence, self.resume_after))
        self.start_worker(self._play, "player")

    # --- rounds (pause_for_rounds) ------------------------------------------------------------------

    def _on_round(self, raw: bytes) -> None:
        self._rounds.announce(Round.from_json(decode(raw, codec.STRING, TOPIC_ROUND).data).index)

    def _on_round_status(self, raw: bytes) -> None:
        self._rounds.status(parse_round_status(decode(raw, codec.STRING, TOPIC_ROUND_STATUS).data))

    # --- acknowledgements ---------------------------------------------------------------------------

    def _subscribe_acks(self) -> None:
        """Subscribes to each acknowledgement topic with the type the graph advertises for it."""
        for topic in dict.fromkeys([*self.params.wait_for, *self.params.wait_for_posed]):
            msgtype = poll(lambda _, topic=topic: dict(self.get_topic_names_and_types()).get(topic, [None])[0],
                           lambda found: found is not None, None, self.params.startup_timeout_s, self.stopping, 0.2)
            if msgtype is None:
                raise InputError(f"{topic}: nobody publishes it; cannot use it for flow control")
            self._acks.watch(topic)
            self.subscribe(msgtype, topic, self._on_ack(topic, msgtype), stream_qos(100))

    def _on_ack(self, topic: str, msgtype: str):
        def take(raw: bytes) -> None:
            self._acks.add(topic, stamp_of(decode(raw, msgtype, topic)))
        return take

    def _await_acks(self, stamp: int, topics: list[str]) -> list[str]:
        """Waits for `stamp` on every topic; returns the topics that did not echo it in time."""
        timeout = self.params.ack_timeout_s
        missing = self._acks.wait(stamp, topics, timeout, self.stopping)
        self.ack_timeouts += len(missing)
        for topic in missing:
            self.get_logger().warning(f"{topic}: no message for frame {stamp} ns within {timeout:.0f} s")
        return missing

    def _send(self, frame, topics: list[str], rate: float) -> None:
        """Publishes a frame; with flow control, sends it again while a node that acknowledges it was away.

        A node killed and restarted mid-run misses what was sent meanwhile: the frame is resent
        (up to resend_attempts times) once every node in wait_for_nodes is up again. Nodes that already
        have the frame reject the repeated stamp (logged), so a resend never integrates a frame twice.
        """
        attempts = self.params.resend_attempts
        for attempt in range(attempts + 1):
            if attempt:
                self.get_logger().warning(f"frame {frame.stamp_ns} ns: sending it again ({attempt}/{attempts}) "
                                          "once every node is up")
                self._await_nodes()
                self.stopping.wait(self.params.start_delay_s)
            self._publish(frame)
            if not (self.flow_control and rate == 0) or not (missing := self._await_acks(frame.stamp_ns, topics)):
                return
            if self.stopping.is_set():
                return
        self.lost += 1
        self.get_logger().warning(f"frame {frame.stamp_ns} ns: no acknowledgement on {', '.join(missing)} after "
                                  f"{attempts} resends; given up, going on ({self.lost} lost so far)")
        self._write_progress()

    def _await_nodes(self) -> None:
        timeout = self.params.startup_timeout_s
        missing = poll(self._not_up, lambda left: not left, list(self.params.wait_for_nodes), timeout, self.stopping,
                       0.5)
        if missing:
            self.get_logger().warning(f"nodes not up after {timeout:.0f} s: {', '.join(missing)}; playing anyway")

    def _not_up(self, left: list[str]) -> list[str]:
        names = dict((n, ns) for n, ns in self.get_node_names_and_namespaces())
        # Nodes create their subscriptions last, after loading models and maps: up = subscribed.
        return [n for n in left if not (n in names and self.get_subscriber_names_and_types_by_node(n, names[n]))]

    # --- playback -----------------------------------------------------------------------------------

    def _publish(self, frame) -> None:
        for name, msg in frame_messages(frame, self.params.color_format, self.params.depth_encoding):
            self._pubs[name].publish(encode(msg))

    def _new_pass(self, n: int) -> None:
        self.get_logger().warning(pass_line(n, self.params.passes, self.params.on_time_jump))

    def _play(self) -> None:
        p = self.params
        try:
            self._await_nodes()
            if self.flow_control:
                self._subscribe_acks()
        except InputError as exc:
            self.get_logger().error(f"{exc}; playing without flow control")
            self.flow_control = False
        self.stopping.wait(p.start_delay_s)
        clock, last, topics = RateClock(p.rate, p.test_rate), None, []
        for n, frame in self.playback.frames(p.passes, self._new_pass):
            if self.stopping.is_set():
                return
            if n == 0 and frame.stamp_ns <= self.resume_after:
                continue
            if self._rounds.wait(self.stopping, lambda index: self.get_logger().info(f"pausing for round {index}")):
                clock.restart()  # the real-time clock starts again after the pause
            self.stopping.wait(clock.delay(frame.stamp_ns, self.sequence.is_test(frame.stamp_ns)))
            topics = [*p.wait_for, *(p.wait_for_posed if frame.pose is not None else ())]
            self._send(frame, topics, clock.rate)
            self.sent += 1
            last = frame.stamp_ns
            self._progress.write(last, self.sent)
            if self.sent % 50 == 0:
                self.get_logger().info(f"sent {self.sent} frames ({self.ack_timeouts} acknowledgement timeouts)")
        if self.flow_control and clock.rate > 0 and last is not None:
            self._await_acks(last, topics)
        self.get_logger().info(f"end of bag: {self.sent} frames sent, {self.ack_timeouts} acknowledgement timeouts")
        self.stopping.wait(p.settle_s)
        if p.adapt_at_end and not self.stopping.is_set():
            self._call_adapt()

    def _call_adapt(self) -> None:
        try:
            response = call_trigger(self._adapt, self.params.adapt_timeout_s, self.params.adapt_timeout_s)
        except TimeoutError as exc:
            self.get_logger().error(f"{SERVICE_ADAPT}: {exc}")
            return
        self.get_logger().info(f"{SERVICE_ADAPT}: {response.message}")

    def close(self) -> None:
        self.stopping.set()
        self._acks.wake()
        super().close()


def main(args: list[str] | None = None) -> None:
    run(BagPlayerNode, args)


if __name__ == "__main__":
    main()
