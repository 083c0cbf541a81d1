"""Label rendering node: selects the adapt keyframes, runs the adaptation rounds, renders Y^MC.

Keyframes are chosen from the adapt frames (rounds.KeyframeSelector), stored (pose, intrinsics) in
RUN_DIR/render/keyframes and announced on /uda/keyframe so the refine and trainer nodes keep their
colour. A frame is seen on camera_info and pose; one whose stamp never gets a pose (known once a
later pose arrives, or at the end of the sequence) is a keyframe without pose, rendered all
unlabeled, as `uda-ros adapt` does. A round (rounds.RoundScheduler: every_n_keyframes, or the /uda/adapt
service at the end of the sequence) asks the mapper for a fresh snapshot, announces itself on
/uda/round, waits until the trainer is collecting it, and publishes Y^MC of the round's keyframes
on /uda/labels/multiview with the keyframe's stamp. A new round waits for the trainer to finish the
previous one: rounds that fall due meanwhile are coalesced into it. In continual "previous" mode a
round renders only its new keyframes and the replay memory (rounds.RoundScheduler), and with
keyframe_cap the oldest keyframes not in the memory are dropped (announced on /uda/keyframe/drop).
State (keyframes, rounds) is saved after every change, so a restart resumes.
"""

from __future__ import annotations

import dataclasses
import json
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from rclpy.node import Node

from uda_ros.constants import (FRAME_ID_CAMERA, TOPIC_CAMERA_INFO, TOPIC_MULTIVIEW, TOPIC_MULTIVIEW_CONFIDENCE,
                               TOPIC_POSE)
from uda_ros.errors import InputError
from uda_ros.frames import CameraIntrinsics
from uda_ros.graph import (SERVICE_ADAPT, SERVICE_MAP_SNAPSHOT, TOPIC_KEYFRAME, TOPIC_KEYFRAME_DROP, TOPIC_MULTIVIEW_HIT,
                           TOPIC_ROUND, TOPIC_ROUND_STATUS, TOPIC_SEQUENCE)
from uda_ros.graph.frame_store import FrameStore
from uda_ros.graph.sync import ExactStampSync, StampRejected, TimeJump
from uda_ros.graph.pose_match import Offer, PoseMatcher
from uda_ros.graph.rounds import (KeyframeConfig, KeyframeSelector, Round, RoundConfig, RoundScheduler, SequenceInfo,
                                  parse_round_status)
from uda_ros.io import image_codec as codec
from uda_ros.mapping.config import RenderConfig
from uda_ros.mapping.label_renderer import LabelRenderer
from uda_ros.mapping.semantic_tsdf import SemanticTSDF
from uda_ros.nodes.messages import (HEADER, TRIGGER, LabelPublisher, decode, encode, latched_qos, ros_type,
                                    stamp_header, state_qos, stream_qos, string)
from uda_ros.nodes.parameters import declare, declare_faults
from uda_ros.nodes.runtime import WarnOnce, call_trigger, guarded, report_progress, run, watch_stall


class RenderNode(Node):
    def __init__(self) -> None:
        super().__init__("render_node")
        p = lambda name, default, text: declare(self, name, default, text)  # noqa: E731
        pose_topic = p("pose_topic", TOPIC_POSE, "geometry_msgs/PoseStamped T_world_camera (optical frame)")
        info_topic = p("camera_info_topic", TOPIC_CAMERA_INFO, "camera intrinsics (the latest is used)")
        out_topic = p("multiview_topic", TOPIC_MULTIVIEW, "Y^MC mono8 per keyframe, stamped like the keyframe")
        run_dir = Path(p("run_dir", "runs/graph", "run directory (state in RUN_DIR/render)"))
        snapshot = p("snapshot", "", "map snapshot to render from when the mapper's snapshot service does not "
                                     "answer (empty: RUN_DIR/mapping/map.npz)")
        try:
            self.render_cfg = RenderConfig(p("mc_fill", RenderConfig.fill, "Y^MC pixels without a map hit: nearest (the "
                                             "class of the nearest pixel with a hit) or none (left 0)"))
            rounds = RoundConfig(p("mode", RoundConfig.mode, "end_of_sequence or every_n_keyframes"),
                                 p("every_n", RoundConfig.every_n, "every_n_keyframes: new keyframes per round"),
                                 p("continual", RoundConfig.continual, "every_n_keyframes: previous (each round fine-tunes "
                                   "the round before's models on its new keyframes + the replay memory) or "
                                   "cumulative (the source model on every keyframe kept)"),
                                 p("replay", RoundConfig.replay, "previous: earlier keyframes replayed per round, "
                                   "balanced over the rooms seen (0: none)"),
                                 p("keyframe_cap", RoundConfig.keyframe_cap, "keyframes kept at most, the oldest not "
                                   "in the replay memory dropped first (0: all)"))
            keyframes = KeyframeConfig(p("keyframe_stride", KeyframeConfig.stride, "every n-th posed adapt frame is a keyframe candidate"),
                                       p("min_translation_m", KeyframeConfig.min_translation_m, "candidate needs this much motion since the last "
                                                                   "keyframe (0: off)"),
                                       p("min_rotation_deg", KeyframeConfig.min_rotation_deg, "... or this much rotation (0: off)"))
        except ValueError as exc:
            raise InputError(str(exc)) from None
        self.snapshot_timeout = p("snapshot_timeout_s", 60.0, "seconds to wait for the mapper's snapshot")
        self.handshake_timeout = p("handshake_timeout_s", 30.0, "seconds to wait for the trainer to collect a round")
        self.round_wait = p("round_wait_s", 3600.0, "seconds a due round waits for the trainer's previous round")
        qos = stream_qos(p("qos_depth", 10, "subscription queue depth"),
                            p("qos_reliability", "reliable", "reliable or best_effort"))
        log_period = p("log_period_s", 10.0, "seconds between progress lines")
        color_labels = p("color_labels", True, "also publish the labels in the NYU40 palette (rgb8) on <label topic>/color while subscribed")
        self.faults = declare_faults(self)

        self.snapshot_path = Path(snapshot) if snapshot else run_dir / "mapping" / "map.npz"
        self.state_path = run_dir / "render" / "state.json"
        self.store = FrameStore(run_dir / "render" / "keyframes")
        state = json.loads(self.state_path.read_text()) if self.state_path.exists() else {}
        self.scheduler = RoundScheduler(rounds, state.get("scheduler"))
        self.selector = KeyframeSelector(keyframes, state.get("selector"))
        if state:
            self.get_logger().info(f"resumed: {len(self.scheduler.keyframes)} keyframes, "
                                   f"{self.scheduler.rounds_started} rounds started")
        self.sequence = SequenceInfo()
        self.intrinsics: CameraIntrinsics | None = None
        self.trainer_status: dict = {}
        self.poses = PoseMatcher()
        # Frames are camera_info + pose at one stamp: a sync over the two only to notice the clock going back.
        self._jumps = ExactStampSync([info_topic, pose_topic])
        self._frames_in = self._offers = 0  # adapt frames heard, and offered to the selector: the stall check
        self._final_requested = False
        self.rendered = 0  # Y^MC published, over all rounds
        self.render_s = 0.0  # summed ray-casting time, as `uda-ros adapt` times its render stage
        self._round_started_at = 0.0
        self._final_round: int | None = None  # index of the final round, once started
        self._coalesced = 0  # due rounds folded into later ones while the trainer was busy
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._warn = WarnOnce(self)

        self._keyframe_pub = self.create_publisher(ros_type(HEADER), TOPIC_KEYFRAME, stream_qos(100))
        self._drop_pub = self.create_publisher(ros_type(HEADER), TOPIC_KEYFRAME_DROP, stream_qos(100))
        self._round_pub = self.create_publisher(ros_type(codec.STRING), TOPIC_ROUND, latched_qos())
        self._labels_pub = LabelPublisher(self, out_topic, stream_qos(1000), color=color_labels)
        self._hit_pub = self.create_publisher(ros_type(codec.IMAGE), TOPIC_MULTIVIEW_HIT, stream_qos(1000))
        self._confidence_pub = self.create_publisher(ros_type(codec.IMAGE), TOPIC_MULTIVIEW_CONFIDENCE,
                                                     stream_qos(1000))
        self._snapshot_client = self.create_client(ros_type(TRIGGER), SERVICE_MAP_SNAPSHOT)
        self.create_service(ros_type(TRIGGER), SERVICE_ADAPT, self._on_adapt)
        self.create_subscription(ros_type(codec.STRING), TOPIC_SEQUENCE,
                                 guarded(self, self._warn, TOPIC_SEQUENCE, self._on_sequence), state_qos(), raw=True)
        self.create_subscription(ros_type(codec.STRING), TOPIC_ROUND_STATUS,
                                 guarded(self, self._warn, TOPIC_ROUND_STATUS, self._on_status), state_qos(),
                                 raw=True)
        self.create_subscription(ros_type(codec.CAMERA_INFO), info_topic,
                                 guarded(self, self._warn, info_topic, self._on_info(info_topic)), qos, raw=True)
        self.create_subscription(ros_type(codec.POSE_STAMPED), pose_topic,
                                 guarded(self, self._warn, pose_topic, self._on_pose(pose_topic)), qos, raw=True)
        stall = watch_stall(self, "keyframe selection", self.faults.stall_s,
                               lambda: (self._frames_in, self._offers,
                                        f"camera_info and pose: {self._jumps.stats.describe()}"))
        self._write_progress = report_progress(self, run_dir, lambda: {
            "stall": stall.stalled,
            "keyframes": len(self.scheduler.keyframes), "rendered": self.rendered, "render_s": round(self.render_s, 2),
            "mc_fill": self.render_cfg.fill, "rounds_started": self.scheduler.rounds_started,
            "coalesced": self._coalesced, "dropped": self.scheduler.dropped,
            # The trainer's state as heard here: on a host without the trainer, run_graph.sh waits for the final round.
            "final_round": self._final_round, "trainer": self.trainer_status})
        self._worker = threading.Thread(target=self._round_loop, daemon=True)
        self._worker.start()
        self.create_timer(log_period, self._report)

    # --- inputs -------------------------------------------------------------------------------------

    def _on_sequence(self, raw: bytes) -> None:
        self.sequence = SequenceInfo.from_json(decode(raw, codec.STRING, TOPIC_SEQUENCE).data)

    def _on_status(self, raw: bytes) -> None:
        # Checked here (ValueError: skipped by guarded): a malformed latched status must not reach the round loop.
        self.trainer_status = parse_round_status(decode(raw, codec.STRING, TOPIC_ROUND_STATUS).data)
        if (self.trainer_status["round"] == self.scheduler.rounds_started - 1
                and self.trainer_status["state"] in ("training", "done", "failed")):
            with self._lock:
                self.scheduler.release_round()
        self._wake.set()

    def _on_info(self, topic: str):
        def take(raw: bytes) -> None:
            msg = decode(raw, codec.CAMERA_INFO, topic)
            self.intrinsics = codec.decode_camera_info(msg, topic)
            stamp = codec.stamp_ns(msg)
            self._watch_clock(topic, stamp)
            self._offer(self.poses.camera_info(stamp, test=self.sequence.is_test(stamp)))
        return take

    def _on_pose(self, topic: str):
        def take(raw: bytes) -> None:
            msg = decode(raw, codec.POSE_STAMPED, topic)
            stamp, pose = codec.stamp_ns(msg), codec.decode_pose(msg)
            if pose is None:
                raise InputError(f"{topic}: pose at {stamp} ns has NaN/inf values; the frame gets no view of the map")
            self._watch_clock(topic, stamp)
            if self.sequence.is_test(stamp):
                return
            self._frames_in += 1
            self._offer(self.poses.pose(stamp, pose))
        return take

    def _watch_clock(self, topic: str, stamp: int) -> None:
        try:
            match = self._jumps.add(topic, stamp, None)
        except StampRejected:
            return  # a repeated or stray stamp: the keyframe checks judge the frame itself
        if match is not None and match.jump is not None:
            self._time_jump(match.jump)

    def _time_jump(self, jump: TimeJump) -> None:
        """The keyframe selection starts again; with reset_map the keyframes kept so far are dropped (announced, so
        the refine and trainer nodes delete them too)."""
        with self._lock:
            self.poses = PoseMatcher()
            self.selector = KeyframeSelector(self.selector.cfg)
            dropped = self.scheduler.time_jump(drop=self.faults.reset_map)
            for old in dropped:
                self.store.drop(old)
                self._drop_pub.publish(stamp_header(old, "drop"))
            self._save_state()
        kept = f"{len(dropped)} keyframes dropped" if self.faults.reset_map else \
            f"{len(self.scheduler.keyframes)} keyframes kept"
        self.get_logger().warning(f"{jump.describe()}: keyframe selection restarted, {kept} "
                                  f"(on_time_jump {self.faults.on_time_jump})")

    def _offer(self, offers: Iterator[Offer]) -> None:
        """Adapt frames for the keyframe selector, in the order PoseMatcher gives them."""
        with self._lock:
            for stamp, pose in offers:
                self._offer_locked(stamp, pose)
        if self.scheduler.due():
            self._wake.set()

    def _offer_locked(self, stamp: int, pose: np.ndarray | None) -> None:
        if stamp <= self.scheduler.last_stamp:
            raise InputError(f"frame at {stamp} ns is not newer than the last keyframe; skipped")
        self._offers += 1
        if not self.selector.offer(pose):
            return
        arrays = {"camera": self.intrinsics.to_array()}
        if pose is not None:
            arrays["pose"] = pose
        self.store.put_many(stamp, arrays)
        if stamp in self.scheduler.keyframes:  # taken again after a time jump (keep_map): announced again only
            self._keyframe_pub.publish(stamp_header(stamp, "adapt"))
            return
        dropped = self.scheduler.add_keyframe(stamp, self.sequence.room_of(stamp))
        for old in dropped:
            self.store.drop(old)
            self._drop_pub.publish(stamp_header(old, "drop"))
        if dropped and self.scheduler.dropped == len(dropped):
            self.get_logger().info(f"keyframe cap {self.scheduler.cfg.keyframe_cap} reached: dropping the oldest "
                                   "keyframes not in the replay memory from now on")
        self._save_state()
        self._keyframe_pub.publish(stamp_header(stamp, "adapt"))

    def _on_adapt(self, request, response):
        with self._lock:
            for stamp, pose in self.poses.end():
                self._offer_locked(stamp, pose)
            n = len(self.scheduler.keyframes)
            self._final_requested = n > 0
        response.success = n > 0
        response.message = (f"final round requested over {n} keyframes" if n else "no keyframes yet: nothing to adapt on")
        self.get_logger().info(f"/uda/adapt: {response.message}")
        self._wake.set()
        return response

    def _save_state(self) -> None:
        from uda_ros.io.atomic import write_json

        write_json(self.state_path, {"scheduler": self.scheduler.to_dict(), "selector": self.selector.to_dict()})

    # --- rounds -------------------------------------------------------------------------------------

    def _trainer_idle(self) -> bool:
        """The trainer has finished the last round started (or never got one, or gave no news for too long)."""
        last = self.scheduler.rounds_started - 1
        if last < 0 or (self.trainer_status.get("round") == last and self.trainer_status.get("state") in ("done", "failed")):
            return True
        if time.monotonic() - self._round_started_at > self.round_wait:
            self.get_logger().warning(f"trainer has not finished round {last} in {self.round_wait:.0f} s; starting the next")
            return True
        return False

    def _round_loop(self) -> None:
        while not self._stop.is_set():
            self._wake.wait(1.0)
            self._wake.clear()
            with self._lock:
                final = self._final_requested
                wanted = final or self.scheduler.due()
            if wanted and self._trainer_idle():
                try:
                    self._run_round(final)
                except InputError as exc:
                    self.get_logger().error(f"round not run: {exc}")
                    self._stop.wait(5.0)
                    self._wake.set()

    def _snapshot(self) -> Path:
        """A fresh snapshot from the mapper, else the last one on disk."""
        try:
            response = call_trigger(self._snapshot_client, min(5.0, self.snapshot_timeout), self.snapshot_timeout)
        except TimeoutError as exc:
            self.get_logger().warning(f"mapper snapshot: {exc}; using {self.snapshot_path}")
        else:
            if response.success:
                return Path(response.message)
            self.get_logger().warning(f"mapper snapshot failed ({response.message}); using {self.snapshot_path}")
        if not self.snapshot_path.exists():
            raise InputError(f"{self.snapshot_path}: no map snapshot to render from")
        return self.snapshot_path

    def _run_round(self, final: bool) -> None:
        t0 = time.perf_counter()
        path = self._snapshot()
        tsdf = SemanticTSDF.load(path)
        with self._lock:
            rnd = self.scheduler.start_round(final=final)
            self._final_requested = self._final_requested and not final
            self._save_state()
        if final:
            self._final_round = rnd.index
        rnd = dataclasses.replace(rnd, map_snapshot=str(path), map_frames_integrated=tsdf.frames_integrated,
                                  voxel_size=tsdf.cfg.voxel_size,
                                  unposed=tuple(s for s in rnd.keyframes if not self.store.has(s, "pose")))
        self._round_started_at = time.monotonic()
        self._coalesced += rnd.coalesced
        self._round_pub.publish(string(rnd.to_json()))
        folded = f", {rnd.coalesced} due round(s) coalesced into it (the trainer was busy)" if rnd.coalesced else ""
        self.get_logger().info(f"round {rnd.index} ({'final' if final else 'online'}, {rnd.continual}): "
                               f"{len(rnd.keyframes)} keyframes ({len(rnd.replay)} replayed), "
                               f"map of {tsdf.frames_integrated} frames{folded}")
        self._await_collecting(rnd)
        renderer = LabelRenderer(tsdf, self.render_cfg)
        for stamp in rnd.keyframes:
            if self._stop.is_set():
                return
            camera = CameraIntrinsics.from_array(self.store.get(stamp, "camera"))
            # No pose: all unlabeled, published so the round is complete; the trainer skips it (rnd.unposed).
            pose = self.store.get(stamp, "pose") if self.store.has(stamp, "pose") else None
            t_render = time.perf_counter()
            out = renderer.render(camera, pose)
            self.render_s += time.perf_counter() - t_render
            self._labels_pub.publish(out.labels, stamp, FRAME_ID_CAMERA)
            self._hit_pub.publish(encode(codec.encode_mono8(out.hit.astype(np.uint8), stamp, FRAME_ID_CAMERA)))
            self._confidence_pub.publish(encode(codec.encode_mono8(out.confidence, stamp, FRAME_ID_CAMERA)))
            self.rendered += 1
        self._write_progress()  # at once: the trainer's report takes the render time from it
        self.get_logger().info(f"round {rnd.index}: Y^MC of {len(rnd.keyframes)} keyframes published "
                               f"({time.perf_counter() - t0:.1f} s)")

    def _await_collecting(self, rnd: Round) -> None:
        deadline = time.monotonic() + self.handshake_timeout
        while time.monotonic() < deadline and not self._stop.is_set():
            if self.trainer_status.get("round") == rnd.index and self.trainer_status.get("state") != "idle":
                return
            time.sleep(0.05)
        self.get_logger().warning(f"trainer did not acknowledge round {rnd.index} in {self.handshake_timeout:.0f} s; "
                                  "publishing Y^MC anyway")

    def _report(self) -> None:
        status = self.trainer_status
        self.get_logger().info(f"keyframes {len(self.scheduler.keyframes)}, rounds started {self.scheduler.rounds_started}"
                               f", trainer: {status.get('state', 'no news')} (round {status.get('round', '-')})")

    def close(self) -> None:
        self._stop.set()
        self._wake.set()
        self._worker.join(timeout=5.0)


def main(args: list[str] | None = None) -> None:
    run(RenderNode, args)


if __name__ == "__main__":
    main()
