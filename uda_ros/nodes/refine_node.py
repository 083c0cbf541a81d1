"""Refinement node: colour + Y^MC (+ depth, intrinsics for the geometric segmenter) -> Y^IR grid / informed.

Y^MC of a keyframe arrives at round time, long after its colour went by: so the colour, depth and
intrinsics of every announced keyframe (/uda/keyframe, exact-stamp synced) are kept on disk in
RUN_DIR/refine/keyframes, which also survives a restart (a keyframe the render node drops,
/uda/keyframe/drop, is deleted). Each Y^MC is queued (FIFO: every keyframe
counts) and refined in a worker thread with the same refiners as `uda-ros adapt`
(stages.make_refiners); the results carry the keyframe's stamp.
"""

from __future__ import annotations

import queue
import threading
import time
from pathlib import Path

import numpy as np
from rclpy.node import Node

from uda_ros.constants import (TOPIC_CAMERA_INFO, TOPIC_COLOR, TOPIC_COLOR_COMPRESSED, TOPIC_DEPTH, TOPIC_INSTANCE_GT,
                               TOPIC_MULTIVIEW, TOPIC_REFINED_GRID, TOPIC_REFINED_INFORMED)
from uda_ros.errors import InputError
from uda_ros.frames import CameraIntrinsics, Frame
from uda_ros.graph import TOPIC_KEYFRAME, TOPIC_SEQUENCE
from uda_ros.graph.frame_store import FrameStore
from uda_ros.graph.rounds import SequenceInfo
from uda_ros.graph.sync import ExactStampSync
from uda_ros.io import image_codec as codec
from uda_ros.nodes.messages import HEADER, LabelPublisher, decode, ros_type, stamp_of, state_qos, stream_qos
from uda_ros.nodes.parameters import color_input, declare, declare_faults
from uda_ros.nodes.runtime import WarnOnce, forget_dropped_keyframes, guarded, report_progress, run, watch_stall
from uda_ros.pipeline.config import AdaptConfig
from uda_ros.refine.refine import RefineConfig

#: Y^MC waiting for its keyframe's colour (only in a race at the very end of a sequence).
MAX_WAITING = 64


class RefineNode(Node):
    def __init__(self) -> None:
        super().__init__("refine_node")
        p = lambda name, default, text: declare(self, name, default, text)  # noqa: E731
        transport = p("color_transport", "raw", "raw (sensor_msgs/Image) or compressed (sensor_msgs/CompressedImage)")
        color_topic = p("color_topic", TOPIC_COLOR, "raw colour topic")
        compressed_topic = p("color_compressed_topic", TOPIC_COLOR_COMPRESSED, "compressed colour topic")
        depth_topic = p("depth_topic", TOPIC_DEPTH, "depth image registered to colour")
        info_topic = p("camera_info_topic", TOPIC_CAMERA_INFO, "camera intrinsics (the latest is used)")
        instance_topic = p("instance_topic", TOPIC_INSTANCE_GT, "16UC1 instance ids (segmenter oracle only)")
        multiview_topic = p("multiview_topic", TOPIC_MULTIVIEW, "Y^MC input")
        outputs = {"ir_g": p("grid_topic", TOPIC_REFINED_GRID, "Y^IR from grid prompts"),
                   "ir_i": p("informed_topic", TOPIC_REFINED_INFORMED, "Y^IR from informed prompts")}
        sets = p("label_sets", ["ir_g", "ir_i"], "refined sets to produce: ir_g (grid), ir_i (informed)")
        segmenter = p("segmenter", AdaptConfig.segmenter, "promptable segmenter: geometric, sam or oracle")
        sam_checkpoint = p("sam_checkpoint", "", "Ultralytics SAM checkpoint for segmenter sam")
        device = p("device", AdaptConfig.device, "torch device for segmenter sam")
        grid_spacing = p("grid_spacing", RefineConfig.grid_spacing, "grid prompt spacing d in pixels")
        min_area_frac = p("min_area_frac", RefineConfig.min_area_frac, "informed prompts: smallest Y^MC component a, fraction of the image")
        run_dir = Path(p("run_dir", "runs/graph", "run directory (keyframe cache in RUN_DIR/refine)"))
        capacity = p("sync_capacity", 30, "messages buffered per topic while waiting for the rest of a frame")
        self._queue: queue.Queue = queue.Queue(maxsize=p("queue_capacity", 1000, "Y^MC images queued for refinement"))
        qos = stream_qos(p("qos_depth", 10, "subscription queue depth"),
                            p("qos_reliability", "reliable", "reliable or best_effort"))
        log_period = p("log_period_s", 10.0, "seconds between progress lines")
        self.faults = declare_faults(self)
        color_labels = p("color_labels", True, "also publish the labels in the NYU40 palette (rgb8) on <label topic>/color while subscribed")
        self.color_topic, color_type = color_input(transport, color_topic, compressed_topic)
        if segmenter == "sam" and not sam_checkpoint:
            raise InputError("segmenter sam needs sam_checkpoint (no weights are downloaded)")

        from uda_ros.pipeline.stages import make_refiners

        self.refiners = make_refiners(sets, segmenter, sam_checkpoint=Path(sam_checkpoint) if sam_checkpoint else None,
                                      device=device, refine=RefineConfig(grid_spacing, min_area_frac))
        if not self.refiners:
            raise InputError(f"label_sets {sets}: none of ir_g, ir_i")
        self.store = FrameStore(run_dir / "refine" / "keyframes")
        self.depth_topic, self.instance_topic = depth_topic, instance_topic
        needed = [self.color_topic, depth_topic, TOPIC_KEYFRAME] + ([instance_topic] if segmenter == "oracle" else [])
        self.sync = ExactStampSync(needed, capacity=capacity)
        self.intrinsics: CameraIntrinsics | None = None
        self.sequence = SequenceInfo()
        self._waiting: dict[int, tuple[np.ndarray, str]] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.refined = 0
        self.announced = 0  # keyframe announcements heard, for the stall check
        self.dropped = 0
        self.seconds = 0.0
        self._warn = WarnOnce(self)

        self._pubs = {n: LabelPublisher(self, outputs[n], stream_qos(1000), color=color_labels)
                      for n in self.refiners}
        sub = lambda msgtype, topic, fn, q=qos: self.create_subscription(  # noqa: E731
            ros_type(msgtype), topic, guarded(self, self._warn, topic, fn), q, raw=True)
        sub(codec.STRING, TOPIC_SEQUENCE, self._on_sequence, state_qos())
        sub(codec.CAMERA_INFO, info_topic, self._on_info(info_topic))
        sub(color_type, self.color_topic, self._on_part(self.color_topic, color_type, codec.decode_color))
        sub(codec.IMAGE, depth_topic, self._on_part(depth_topic, codec.IMAGE, codec.decode_depth))
        sub(HEADER, TOPIC_KEYFRAME, self._on_part(TOPIC_KEYFRAME, HEADER, None), stream_qos(100))
        forget_dropped_keyframes(self, self._warn, self.store)
        if segmenter == "oracle":
            sub(codec.IMAGE, instance_topic, self._on_part(instance_topic, codec.IMAGE, codec.decode_instance))
        sub(codec.IMAGE, multiview_topic, self._on_multiview(multiview_topic), stream_qos(1000))
        stall = watch_stall(self, "refine keyframes", self.faults.stall_s,
                               lambda: (self.announced, self.sync.stats.matched, self.sync.stats.describe()))
        self._write_progress = report_progress(self, run_dir, lambda: {"refined": self.refined, "dropped": self.dropped,
                                                   "queue": self._queue.qsize(),
                                                   "stall": stall.stalled,
                                                   "refine_s": round(self.seconds, 2), "segmenter": segmenter,
                                                   "grid_spacing": grid_spacing, "min_area_frac": min_area_frac})
        self._worker = threading.Thread(target=self._refine_loop, daemon=True)
        self._worker.start()
        self.create_timer(log_period, self._report)

    def _on_info(self, topic: str):
        def take(raw: bytes) -> None:
            self.intrinsics = codec.decode_camera_info(decode(raw, codec.CAMERA_INFO, topic), topic)
        return take

    def _on_sequence(self, raw: bytes) -> None:
        self.sequence = SequenceInfo.from_json(decode(raw, codec.STRING, TOPIC_SEQUENCE).data)

    def _on_part(self, topic: str, msgtype: str, decoder):
        def take(raw: bytes) -> None:
            msg = decode(raw, msgtype, topic)
            stamp = stamp_of(msg)
            if self.sequence.is_test(stamp):
                return  # never a keyframe: do not let test frames push keyframes out of the buffers
            self.announced += topic == TOPIC_KEYFRAME
            match = self.sync.add(topic, stamp, None if decoder is None else decoder(msg, topic))
            if match is not None:
                for held, line in match.warnings:
                    self._warn(held, line)
                if match.jump is not None:
                    # The keyframes stored stay until the render node drops them (it does with reset_map).
                    self.get_logger().warning(f"{match.jump.describe()}: keyframe sync restarted "
                                              f"(on_time_jump {self.faults.on_time_jump})")
                self._keep(match.stamp_ns, match.items)
        return take

    def _keep(self, stamp: int, parts: dict) -> None:
        if self.intrinsics is None:
            raise InputError(f"{self.depth_topic}: keyframe at {stamp} ns arrived before any camera_info; not kept")
        rgb, depth = parts[self.color_topic], parts[self.depth_topic]
        k = self.intrinsics
        if depth.shape != rgb.shape[:2] or (k.height, k.width) != rgb.shape[:2]:
            raise InputError(f"{self.depth_topic}: keyframe at {stamp} ns: depth {depth.shape}, colour {rgb.shape[:2]} "
                             f"and camera_info {k.height}x{k.width} disagree; not kept")
        arrays = {"rgb": rgb, "depth": depth, "camera": k.to_array()}
        if self.instance_topic in parts:
            arrays["instance"] = parts[self.instance_topic]
        self.store.put_many(stamp, arrays)
        with self._lock:
            waiting = self._waiting.pop(stamp, None)
        if waiting is not None:
            self._enqueue(stamp, *waiting)

    def _on_multiview(self, topic: str):
        def take(raw: bytes) -> None:
            msg = decode(raw, codec.IMAGE, topic)
            self._enqueue(codec.stamp_ns(msg), codec.decode_mono8(msg, topic), msg.header.frame_id)
        return take

    def _enqueue(self, stamp: int, y_mc: np.ndarray, frame_id: str) -> None:
        try:
            self._queue.put_nowait((stamp, y_mc, frame_id))
        except queue.Full:
            self.dropped += 1
            self._warn("refine queue", f"Y^MC at {stamp} ns dropped: {self._queue.maxsize} already queued")

    def _frame(self, stamp: int) -> Frame:
        a = self.store.sample(stamp, ["rgb", "depth", "camera"])
        instance = self.store.get(stamp, "instance") if self.store.has(stamp, "instance") else None
        return Frame(stamp, a["rgb"], a["depth"], CameraIntrinsics.from_array(a["camera"]), instance_gt=instance)

    def _refine_loop(self) -> None:
        while not self._stop.is_set():
            try:
                stamp, y_mc, frame_id = self._queue.get(timeout=0.5)
            except queue.Empty:
                continue
            with self._lock:  # checked under the lock that _keep() takes after storing, so none is missed
                missing = not self.store.has(stamp, "rgb", "depth", "camera")
                parked = missing and len(self._waiting) < MAX_WAITING
                if parked:
                    self._waiting[stamp] = (y_mc, frame_id)
            if missing:
                if not parked:
                    self._warn("refine queue", f"Y^MC at {stamp} ns: no stored keyframe with that stamp; skipped")
                continue
            t0 = time.perf_counter()
            try:
                frame = self._frame(stamp)
                if frame.rgb.shape[:2] != y_mc.shape:
                    raise ValueError(f"Y^MC at {stamp} ns is {y_mc.shape}, its keyframe {frame.rgb.shape[:2]}")
                for name, refine in self.refiners.items():
                    self._pubs[name].publish(refine(frame, y_mc), stamp, frame_id)
            except (InputError, ValueError) as exc:
                self._warn("refine queue", str(exc))
                continue
            self.refined += 1
            self.seconds += time.perf_counter() - t0
            if self._queue.empty():  # at once when idle: the trainer's report takes the refine time from it
                self._write_progress()

    def _report(self) -> None:
        s = self.sync.stats
        per = 1000 * self.seconds / self.refined if self.refined else float("nan")
        self.get_logger().info(
            f"keyframes kept {s.matched}, Y^MC refined {self.refined} ({per:.0f} ms each), queued {self._queue.qsize()}, "
            f"waiting for colour {len(self._waiting)}, dropped {self.dropped}")

    def close(self) -> None:
        self._stop.set()
        self._worker.join(timeout=10.0)


def main(args: list[str] | None = None) -> None:
    run(RefineNode, args)


if __name__ == "__main__":
    main()
