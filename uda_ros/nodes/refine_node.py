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

from uda_ros.errors import InputError
from uda_ros.frames import CameraIntrinsics, Frame
from uda_ros.graph import TOPIC_KEYFRAME, TOPIC_SEQUENCE
from uda_ros.graph.frame_store import FrameStore
from uda_ros.graph.params.refine import RefineParams
from uda_ros.graph.rounds import SequenceInfo
from uda_ros.graph.sync import ExactStampSync
from uda_ros.io import image_codec as codec
from uda_ros.nodes.messages import HEADER, LabelPublisher, decode, encode, ros_type, stamp_of, state_qos, stream_qos
from uda_ros.nodes.node_base import UdaNode
from uda_ros.nodes.runtime import forget_dropped_keyframes, report_progress, run, watch_stall
from uda_ros.refine.refine import RefineConfig

#: Y^MC waiting for its keyframe's colour (only in a race at the very end of a sequence).
MAX_WAITING = 64


class RefineNode(UdaNode[RefineParams]):
    def __init__(self) -> None:
        super().__init__("refine_node", RefineParams)
        p = self.params
        self.faults = p.faults
        self.color_topic, color_type = p.color_input
        from uda_ros.pipeline.stages import InformedMasks, build_segmenter, instance_masker, make_refiners

        refine = RefineConfig(p.grid_spacing, p.min_area_frac)
        informed = InformedMasks(build_segmenter(p.segmenter, device=p.device,
                                                 sam_checkpoint=Path(p.sam_checkpoint) if p.sam_checkpoint else None),
                                 refine)
        self.refiners = make_refiners(p.label_sets, p.segmenter, refine=refine, informed=informed)
        # The 3D instance layer's input: the masks IR_I paints (made once), sent to the render node beside the map.
        self.masker = instance_masker(informed) if p.instance_masks else None
        self.store = FrameStore(Path(p.run_dir) / "refine" / "keyframes")
        self.depth_topic, self.instance_topic = p.depth_topic, p.instance_topic
        oracle = p.segmenter == "oracle"
        needed = [self.color_topic, self.depth_topic, TOPIC_KEYFRAME] + ([self.instance_topic] if oracle else [])
        self.sync = ExactStampSync(needed, capacity=p.sync_capacity)
        self.intrinsics: CameraIntrinsics | None = None
        self.sequence = SequenceInfo()
        self._queue: queue.Queue = queue.Queue(maxsize=p.queue_capacity)
        self._waiting: dict[int, tuple[np.ndarray, str]] = {}
        self._lock = threading.Lock()
        self.refined = 0
        self.announced = 0  # keyframe announcements heard, for the stall check
        self.dropped = 0
        self.seconds = 0.0

        outputs = {"ir_g": p.grid_topic, "ir_i": p.informed_topic}
        self._pubs = {n: LabelPublisher(self, outputs[n], stream_qos(1000), color=p.color_labels)
                      for n in self.refiners}
        self._masks_pub = self.create_publisher(ros_type(codec.IMAGE), p.masks_topic, stream_qos(1000))
        self.subscribe(codec.STRING, TOPIC_SEQUENCE, self._on_sequence, state_qos())
        self.subscribe(codec.CAMERA_INFO, p.camera_info_topic, self._on_info(p.camera_info_topic))
        self.subscribe(color_type, self.color_topic, self._on_part(self.color_topic, color_type, codec.decode_color))
        self.subscribe(codec.IMAGE, self.depth_topic, self._on_part(self.depth_topic, codec.IMAGE, codec.decode_depth))
        self.subscribe(HEADER, TOPIC_KEYFRAME, self._on_part(TOPIC_KEYFRAME, HEADER, None), stream_qos(100))
        forget_dropped_keyframes(self, self.warn, self.store)
        if oracle:
            self.subscribe(codec.IMAGE, self.instance_topic,
                           self._on_part(self.instance_topic, codec.IMAGE, codec.decode_instance))
        self.subscribe(codec.IMAGE, p.multiview_topic, self._on_multiview(p.multiview_topic), stream_qos(1000))
        stall = watch_stall(self, "refine keyframes", p.stall_s,
                            lambda: (self.announced, self.sync.stats.matched, self.sync.stats.describe()))
        self._write_progress = report_progress(self, Path(p.run_dir), lambda: {
            "refined": self.refined, "dropped": self.dropped, "queue": self._queue.qsize(), "stall": stall.stalled,
            "refine_s": round(self.seconds, 2), "segmenter": p.segmenter, "grid_spacing": p.grid_spacing,
            "min_area_frac": p.min_area_frac})
        self.start_worker(self._refine_loop, "refine")
        self.create_timer(p.log_period_s, self._report)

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
                    self.warn(held, line)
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
            self.warn("refine queue", f"Y^MC at {stamp} ns dropped: {self._queue.maxsize} already queued")

    def _frame(self, stamp: int) -> Frame:
        a = self.store.sample(stamp, ["rgb", "depth", "camera"])
        instance = self.store.get(stamp, "instance") if self.store.has(stamp, "instance") else None
        return Frame(stamp, a["rgb"], a["depth"], CameraIntrinsics.from_array(a["camera"]), instance_gt=instance)

    def _refine_loop(self) -> None:
        while not self.stopping.is_set():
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
                    self.warn("refine queue", f"Y^MC at {stamp} ns: no stored keyframe with that stamp; skipped")
                continue
            t0 = time.perf_counter()
            try:
                frame = self._frame(stamp)
                if frame.rgb.shape[:2] != y_mc.shape:
                    raise ValueError(f"Y^MC at {stamp} ns is {y_mc.shape}, its keyframe {frame.rgb.shape[:2]}")
                for name, refine in self.refiners.items():
                    self._pubs[name].publish(refine(frame, y_mc), stamp, frame_id)
                if self.masker is not None:
                    self._masks_pub.publish(encode(codec.encode_instance(self.masker(frame, y_mc), stamp, frame_id)))
            except (InputError, ValueError) as exc:
                self.warn("refine queue", str(exc))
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


def main(args: list[str] | None = None) -> None:
    run(RefineNode, args)


if __name__ == "__main__":
    main()
