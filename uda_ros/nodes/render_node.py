"""Label rendering node: selects the adapt keyframes, runs the adaptation rounds, renders Y^MC (and Y^IR3D).

A frame is camera_info + pose at one stamp; keyframes are chosen from the adapt frames (rounds.KeyframeSelector),
stored (pose, intrinsics) in RUN_DIR/render/keyframes and announced; a stamp that never gets a pose is a keyframe
without pose, rendered all unlabeled, as `uda-ros adapt` does. A round (rounds.RoundScheduler: every_n_keyframes,
or /uda/adapt at the end of the sequence) starts once the trainer has finished the one before (render_rounds.
RoundGate; rounds due meanwhile are coalesced into it), takes a fresh map snapshot, announces itself on /uda/round,
waits until the trainer collects it and publishes its labels (render_outputs.RoundOutput). In continual "previous"
mode a round renders its new keyframes and the replay memory; keyframe_cap drops the oldest keyframes not in it.
State is saved after every change: a restart resumes.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from uda_ros.errors import InputError
from uda_ros.graph import SERVICE_ADAPT, TOPIC_ROUND, TOPIC_ROUND_STATUS, TOPIC_SEQUENCE
from uda_ros.graph.params.render import RenderParams
from uda_ros.graph.pose_match import Offer
from uda_ros.graph.render_rounds import FrameInput, KeyframeBook, RoundGate, collecting, releases
from uda_ros.graph.rounds import SequenceInfo, parse_round_status
from uda_ros.graph.sync import TimeJump
from uda_ros.io import image_codec as codec
from uda_ros.mapping.semantic_tsdf import SemanticTSDF
from uda_ros.nodes.messages import TRIGGER, decode, latched_qos, ros_type, state_qos, string
from uda_ros.nodes.node_base import UdaNode
from uda_ros.nodes.render_outputs import KeyframeAnnouncer, MapSnapshots, RoundOutput
from uda_ros.nodes.runtime import report_progress, run, watch_stall


class RenderNode(UdaNode[RenderParams]):
    def __init__(self) -> None:
        super().__init__("render_node", RenderParams)
        p = self.params
        run_dir = Path(p.run_dir)
        self.book = KeyframeBook(run_dir / "render", p.rounds, p.keyframes)
        if self.book.resumed:
            self.get_logger().info(f"resumed: {len(self.book.scheduler.keyframes)} keyframes, "
                                   f"{self.book.scheduler.rounds_started} rounds started")
        self.sequence = SequenceInfo()
        self.trainer_status: dict = {}
        self.frames = FrameInput(p.camera_info_topic, p.pose_topic)
        self.gate = RoundGate(p.round_wait_s)
        self._lock = threading.Lock()
        self._wake = threading.Event()

        self._announce = KeyframeAnnouncer(self)
        self._round_pub = self.create_publisher(ros_type(codec.STRING), TOPIC_ROUND, latched_qos())
        self.output = RoundOutput(self, p)
        self._snapshots = MapSnapshots(self, p)
        self.create_service(ros_type(TRIGGER), SERVICE_ADAPT, self._on_adapt)
        self.subscribe(codec.STRING, TOPIC_SEQUENCE, self._on_sequence, state_qos())
        self.subscribe(codec.STRING, TOPIC_ROUND_STATUS, self._on_status, state_qos())
        self.subscribe(codec.CAMERA_INFO, p.camera_info_topic, self._on_info)
        self.subscribe(codec.POSE_STAMPED, p.pose_topic, self._on_pose)
        stall = watch_stall(self, "keyframe selection", p.faults.stall_s,
                            lambda: (self.frames.frames_in, self.book.offers,
                                     f"camera_info and pose: {self.frames.jumps.stats.describe()}"))
        self._write_progress = report_progress(self, run_dir, lambda: {
            "stall": stall.stalled, "keyframes": len(self.book.scheduler.keyframes), **self.output.progress(),
            "mc_fill": p.mc_fill, "rounds_started": self.book.scheduler.rounds_started, "coalesced": self.gate.coalesced,
            "dropped": self.book.scheduler.dropped,
            # The trainer's state as heard here: on a host without the trainer, run_graph.sh waits for the final round.
            "final_round": self.gate.final_round, "trainer": self.trainer_status})
        self.start_worker(self._round_loop, "rounds")
        self.create_timer(p.log_period_s, self._report)

    # --- inputs -------------------------------------------------------------------------------------

    def _on_sequence(self, raw: bytes) -> None:
        self.sequence = SequenceInfo.from_json(decode(raw, codec.STRING, TOPIC_SEQUENCE).data)

    def _on_status(self, raw: bytes) -> None:
        # Checked here (ValueError: skipped by guarded): a malformed latched status must not reach the round loop.
        self.trainer_status = parse_round_status(decode(raw, codec.STRING, TOPIC_ROUND_STATUS).data)
        if releases(self.trainer_status, self.book.scheduler.rounds_started):
            with self._lock:
                self.book.scheduler.release_round()
        self._wake.set()

    def _on_info(self, raw: bytes) -> None:
        topic = self.params.camera_info_topic
        msg = decode(raw, codec.CAMERA_INFO, topic)
        stamp = codec.stamp_ns(msg)
        self._offer(*self.frames.camera_info(stamp, codec.decode_camera_info(msg, topic), self.sequence.is_test(stamp)))

    def _on_pose(self, raw: bytes) -> None:
        topic = self.params.pose_topic
        msg = decode(raw, codec.POSE_STAMPED, topic)
        stamp, pose = codec.stamp_ns(msg), codec.decode_pose(msg)
        if pose is None:
            raise InputError(f"{topic}: pose at {stamp} ns has NaN/inf values; the frame gets no view of the map")
        self._offer(*self.frames.pose(stamp, pose, self.sequence.is_test(stamp)))

    def _time_jump(self, jump: TimeJump) -> None:
        """The keyframe selection starts again; with reset_map the keyframes kept so far are dropped (announced, so
        the refine and trainer nodes delete them too)."""
        faults = self.params.faults
        with self._lock:
            dropped = self.book.time_jump(faults.reset_map)
            self._announce.dropped(dropped)
        kept = f"{len(dropped)} keyframes dropped" if faults.reset_map else \
            f"{len(self.book.scheduler.keyframes)} keyframes kept"
        self.get_logger().warning(f"{jump.describe()}: keyframe selection restarted, {kept} "
                                  f"(on_time_jump {faults.on_time_jump})")

    def _offer(self, jump: TimeJump | None, offers: Iterator[Offer]) -> None:
        """Adapt frames for the keyframe selector, in the order PoseMatcher gives them, after a time jump's reset."""
        if jump is not None:
            self._time_jump(jump)
        with self._lock:
            for stamp, pose in offers:
                self._offer_locked(stamp, pose)
        if self.book.scheduler.due():
            self._wake.set()

    def _offer_locked(self, stamp: int, pose: np.ndarray | None) -> None:
        taken = self.book.offer(stamp, pose, self.frames.camera, self.sequence.room_of(stamp))
        self._announce.dropped(taken.dropped)
        if taken.cap_reached:
            self.get_logger().info(f"keyframe cap {self.params.keyframe_cap} reached: dropping the oldest "
                                   "keyframes not in the replay memory from now on")
        if taken.keyframe is not None:
            self._announce.keyframe(taken.keyframe)

    def _on_adapt(self, request, response):
        with self._lock:
            for stamp, pose in self.frames.poses.end():
                self._offer_locked(stamp, pose)
            n = len(self.book.scheduler.keyframes)
            self.gate.final_requested = n > 0
        response.success = n > 0
        response.message = (f"final round requested over {n} keyframes" if n else "no keyframes yet: nothing to adapt on")
        self.get_logger().info(f"/uda/adapt: {response.message}")
        self._wake.set()
        return response

    # --- rounds -------------------------------------------------------------------------------------

    def _round_loop(self) -> None:
        while not self.stopping.is_set():
            self._wake.wait(1.0)
            self._wake.clear()
            with self._lock:
                final = self.gate.wanted(self.book.scheduler.due())
            if final is None:
                continue
            idle, late = self.gate.trainer_idle(self.trainer_status, self.book.scheduler.rounds_started,
                                                time.monotonic())
            if late:
                self.get_logger().warning(late)
            if idle:
                try:
                    self._run_round(final)
                except InputError as exc:
                    self.get_logger().error(f"round not run: {exc}")
                    self.stopping.wait(5.0)
                    self._wake.set()

    def _run_round(self, final: bool) -> None:
        t0 = time.perf_counter()
        path = self._snapshots.fetch()
        tsdf = SemanticTSDF.load(path)
        with self._lock:
            rnd = self.book.start_round(final)
            folded = self.gate.started(rnd, time.monotonic())
        rnd = dataclasses.replace(rnd, map_snapshot=str(path), map_frames_integrated=tsdf.frames_integrated,
                                  voxel_size=tsdf.cfg.voxel_size)
        self._round_pub.publish(string(rnd.to_json()))
        self.get_logger().info(f"round {rnd.index} ({'final' if final else 'online'}, {rnd.continual}): "
                               f"{len(rnd.keyframes)} keyframes ({len(rnd.replay)} replayed), "
                               f"map of {tsdf.frames_integrated} frames{folded}")
        if not self.wait_until(lambda: collecting(self.trainer_status, rnd), self.params.handshake_timeout_s):
            self.get_logger().warning(f"trainer did not acknowledge round {rnd.index} in "
                                      f"{self.params.handshake_timeout_s:.0f} s; publishing Y^MC anyway")
        if not self.output.publish_mc(tsdf, rnd.keyframes, self.book.view):
            return
        self._write_progress()  # at once: the trainer's report takes the render time from it
        self.get_logger().info(f"round {rnd.index}: Y^MC of {len(rnd.keyframes)} keyframes published "
                               f"({time.perf_counter() - t0:.1f} s)")
        self.output.publish_instances(rnd.index)

    def _report(self) -> None:
        status, scheduler = self.trainer_status, self.book.scheduler
        self.get_logger().info(f"keyframes {len(scheduler.keyframes)}, rounds started {scheduler.rounds_started}"
                               f", trainer: {status.get('state', 'no news')} (round {status.get('round', '-')})")

    def close(self) -> None:
        self.stopping.set()
        self._wake.set()  # the round loop sees `stopping` at once
        super().close()


def main(args: list[str] | None = None) -> None:
    run(RenderNode, args)


if __name__ == "__main__":
    main()
