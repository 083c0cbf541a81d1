"""Semantic mapping node: depth + pose + Y* (exact stamps) -> semantic TSDF, snapshots, RViz mesh.

Every synced frame is acknowledged on /uda/map/integrated (frame_id "integrated" or "skipped"),
which the bag player's flow control waits for. Test frames (SequenceInfo) are acknowledged but
never integrated. The map is saved atomically to its snapshot file every `snapshot_every`
integrated frames, on the /uda/map/snapshot service (which the render node calls before a round)
and on shutdown; a restarted node resumes from that file. The mesh is coloured by class or, with
mesh_color instance, by the 3D instances of the render node's instance layer file (mapping/instance_file.py).
"""

from __future__ import annotations

import time
from pathlib import Path

from uda_ros.constants import FRAME_ID_MAP
from uda_ros.errors import InputError
from uda_ros.graph import (INSTANCE_LAYER_FILE, SERVICE_MAP_SNAPSHOT, TOPIC_MAP_INTEGRATED, TOPIC_MAP_MESH,
                           TOPIC_SEQUENCE)
from uda_ros.graph.params.mapping import MappingParams
from uda_ros.graph.rounds import SequenceInfo
from uda_ros.graph.sync import ExactStampSync
from uda_ros.io import image_codec as codec
from uda_ros.mapping.config import MapConfig
from uda_ros.mapping.instance_file import InstanceFile
from uda_ros.mapping.mesh_preview import mesh_preview
from uda_ros.mapping.semantic_tsdf import MapMemoryError, SemanticTSDF
from uda_ros.nodes.messages import (HEADER, MARKER, TRIGGER, decode, latched_qos, mesh_marker, ros_type, stamp_header,
                                    state_qos, stream_qos)
from uda_ros.nodes.node_base import UdaNode
from uda_ros.nodes.runtime import guarded, report_progress, run, watch_stall


class MappingNode(UdaNode[MappingParams]):
    def __init__(self) -> None:
        super().__init__("mapping_node", MappingParams)
        p = self.params
        self.depth_topic, self.pose_topic, self.pred_topic = p.depth_topic, p.pose_topic, p.prediction_topic
        self.faults = p.faults
        self.snapshot_path = Path(p.snapshot) if p.snapshot else Path(p.run_dir) / "mapping" / "map.npz"
        self.tsdf = None
        if p.restore and self.snapshot_path.exists():
            try:
                self.tsdf = SemanticTSDF.load(self.snapshot_path)
                self.get_logger().info(f"restored {self.snapshot_path}: {self.tsdf.frames_integrated} frames, "
                                       f"{self.tsdf.num_blocks} blocks")
            except InputError as exc:
                self.get_logger().warning(f"{exc}; starting an empty map")
        if self.tsdf is None:
            self.tsdf = SemanticTSDF(MapConfig(voxel_size=p.voxel_size, memory_budget_mb=p.memory_budget_mb))
        self.sequence = SequenceInfo()
        self.intrinsics = None
        self.acked = {"integrated": 0, "skipped": 0}
        self._since_snapshot = 0
        self.integrate_s = 0.0  # summed integration time, as `uda-ros adapt` times its integrate stage
        self._mesh_shown = (0, None)  # (frames, instance layer) of the last mesh; an empty map has no mesh to show
        self.instances = None
        if p.mesh_color == "instance":
            path = Path(p.instances_file) if p.instances_file else Path(p.run_dir) / INSTANCE_LAYER_FILE
            self.instances = InstanceFile(path, self.get_logger().info, lambda line: self.warn(str(path), line))
        self.sync = ExactStampSync([self.depth_topic, self.pose_topic, self.pred_topic], capacity=p.sync_capacity)
        self.received = 0  # frame parts that arrived, for the stall check

        self._ack = self.create_publisher(ros_type(HEADER), TOPIC_MAP_INTEGRATED, stream_qos(100))
        self._mesh = self.create_publisher(ros_type(MARKER), TOPIC_MAP_MESH, latched_qos())
        self.create_service(ros_type(TRIGGER), SERVICE_MAP_SNAPSHOT, self._on_snapshot)
        self.subscribe(codec.STRING, TOPIC_SEQUENCE, self._on_sequence, state_qos())
        self.subscribe(codec.CAMERA_INFO, p.camera_info_topic, self._on_info(p.camera_info_topic))
        for topic, decoder, msgtype in ((self.depth_topic, codec.decode_depth, codec.IMAGE),
                                        (self.pose_topic, None, codec.POSE_STAMPED),
                                        (self.pred_topic, codec.decode_mono8, codec.IMAGE)):
            self.subscribe(msgtype, topic, self._on_part(topic, msgtype, decoder))
        if p.mesh_period_s > 0:
            self.create_timer(p.mesh_period_s, guarded(self, self.warn, TOPIC_MAP_MESH, self._publish_mesh))
        self.create_timer(p.log_period_s, self._report)
        stall = watch_stall(self, "mapping", p.stall_s,
                            lambda: (self.received, sum(self.acked.values()), self.sync.stats.describe()))
        report_progress(self, Path(p.run_dir), lambda: {"integrated": self.acked["integrated"],
                                                           "skipped": self.acked["skipped"],
                                                           "integrate_s": round(self.integrate_s, 2),
                                                           "stall": stall.stalled})

    def _on_sequence(self, raw: bytes) -> None:
        self.sequence = SequenceInfo.from_json(decode(raw, codec.STRING, TOPIC_SEQUENCE).data)

    def _on_info(self, topic: str):
        def take(raw: bytes) -> None:
            self.intrinsics = codec.decode_camera_info(decode(raw, codec.CAMERA_INFO, topic), topic)
        return take

    def _on_part(self, topic: str, msgtype: str, decoder):
        def take(raw: bytes) -> None:
            self.received += 1
            msg = decode(raw, msgtype, topic)
            if decoder is None:
                value = codec.decode_pose(msg)
                if value is None:  # still synced, so the frame is acknowledged as skipped
                    self.warn(topic, f"{topic}: pose at {codec.stamp_ns(msg)} ns has NaN/inf values; frame not integrated")
            else:
                value = decoder(msg, topic)
            match = self.sync.add(topic, codec.stamp_ns(msg), value)
            if match is not None:
                for held, line in match.warnings:
                    self.warn(held, line)
                if match.jump is not None:
                    self._time_jump(match.jump)
                self._integrate(match.stamp_ns, match.items)
        return take

    def _time_jump(self, jump) -> None:
        if self.faults.reset_map:
            self.tsdf = SemanticTSDF(self.tsdf.cfg)
            self._since_snapshot = 1  # the empty map replaces the snapshot at the next save
        kept = "map reset (on_time_jump reset_map)" if self.faults.reset_map else \
            f"map of {self.tsdf.frames_integrated} frames kept (on_time_jump keep_map)"
        self.get_logger().warning(f"{jump.describe()}: sync restarted, {kept}")

    def _integrate(self, stamp: int, parts: dict) -> None:
        done = False
        if self.sequence.is_test(stamp):
            pass  # test frames are segmented and evaluated, never mapped
        elif self.intrinsics is None:
            self.warn(self.depth_topic, f"frame at {stamp} ns: no camera_info received yet; frame not integrated")
        else:
            t0 = time.perf_counter()
            try:
                done = self.tsdf.integrate(parts[self.depth_topic], self.intrinsics, parts[self.pose_topic],
                                           parts[self.pred_topic])
            except (ValueError, MapMemoryError) as exc:  # depth, labels and camera_info disagree in size; map full
                self.warn(self.depth_topic, f"frame at {stamp} ns not integrated: {exc}")
            self.integrate_s += time.perf_counter() - t0
        status = "integrated" if done else "skipped"
        self.acked[status] += 1
        self._ack.publish(stamp_header(stamp, status))
        if done:
            self._since_snapshot += 1
            if self.params.snapshot_every and self._since_snapshot >= self.params.snapshot_every:
                self._save()

    def _save(self) -> Path:
        t0 = time.perf_counter()
        self.tsdf.save(self.snapshot_path)
        self._since_snapshot = 0
        self.get_logger().info(f"snapshot {self.snapshot_path} ({self.tsdf.frames_integrated} frames, "
                               f"{time.perf_counter() - t0:.2f} s)")
        return self.snapshot_path

    def _on_snapshot(self, request, response):
        try:
            response.message = str(self._save().resolve())
            response.success = True
        except OSError as exc:
            response.success, response.message = False, f"{self.snapshot_path}: {exc}"
        return response

    def _publish_mesh(self) -> None:
        if self._mesh.get_subscription_count() == 0:
            return
        layer = self.instances.poll() if self.instances is not None else None  # None: by class
        if (self.tsdf.frames_integrated, layer) == self._mesh_shown:
            return
        self._mesh_shown = (self.tsdf.frames_integrated, layer)
        vertices, ids = mesh_preview(self.tsdf, self.params.mesh_max_triangles, layer)
        self._mesh.publish(mesh_marker(vertices, ids, self.get_clock().now().nanoseconds, FRAME_ID_MAP,
                                       by_instance=layer is not None))

    def _report(self) -> None:
        s = self.sync.stats
        self.get_logger().info(
            f"frames integrated {self.acked['integrated']}, skipped {self.acked['skipped']} (map: "
            f"{self.tsdf.frames_integrated} frames, {self.tsdf.num_blocks} blocks, {self.tsdf.memory_bytes / 2**20:.0f} MB); "
            f"sync: dropped {s.dropped}, incomplete {s.superseded}, rejected {sum(s.rejected.values())}, "
            f"pending {max(self.sync.pending().values())}")

    def close(self) -> None:
        super().close()
        if self._since_snapshot:
            self._save()


def main(args: list[str] | None = None) -> None:
    run(MappingNode, args)


if __name__ == "__main__":
    main()
