"""Foxglove bridge node: the graph live in Foxglove, over the Foxglove WebSocket protocol (foxglove-sdk).

Served on ws://HOST:PORT (localhost by default), each on a channel named like its ROS topic, so
config/foxglove_layout.json works live and on a recording (uda_ros.graph.foxglove_view):
the colour image and the four label streams' NYU40-palette images (RawImage), the camera pose
(PoseInFrame on the pose topic, FrameTransform map -> camera on /tf), the semantic mesh (SceneUpdate
with one triangle list, on the mesh topic), the trainer's /uda/round/status (JSON) and the nodes'
counters from RUN_DIR/status (JSON on /uda/progress).

A ROS topic is subscribed only while a viewer subscribes to one of its channels, and image topics
best effort by default: with no viewer the bridge costs the graph nothing (the label nodes make
their /color images and the mapper its mesh only for subscribers), and a slow viewer never makes a
publisher wait.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import foxglove
from foxglove import channels as fc
from rclpy.qos import QoSProfile

from uda_ros.constants import FRAME_ID_MAP
from uda_ros.errors import InputError
from uda_ros.graph import foxglove_view as fv
from uda_ros.graph.params.foxglove_bridge import FoxgloveBridgeParams
from uda_ros.io import image_codec as codec
from uda_ros.nodes.messages import MARKER, decode, latched_qos
from uda_ros.nodes.node_base import UdaNode
from uda_ros.nodes.runtime import guarded, run


@dataclass
class Stream:
    """One ROS topic behind one or more Foxglove channels."""

    topic: str
    msgtype: str
    qos: QoSProfile
    channels: list[Any]
    take: Callable[[bytes], None]
    subscription: Any = None
    forwarded: int = field(default=0)

    def wanted(self) -> bool:
        return any(ch.has_sinks() for ch in self.channels)


class FoxgloveBridgeNode(UdaNode[FoxgloveBridgeParams]):
    def __init__(self) -> None:
        super().__init__("foxglove_bridge_node", FoxgloveBridgeParams)
        p = self.params
        self.run_dir, self.camera_frame = Path(p.run_dir), p.camera_frame
        qos, pose_topic, mesh_topic, status_topic = self.stream_qos, p.pose_topic, p.mesh_topic, p.round_status_topic
        self.streams = [self._image_stream(topic, msgtype, qos)
                        for topic, msgtype in [p.color_input] + [(t, codec.IMAGE) for t in p.label_color_topics]]
        pose_channel, tf_channel = fc.PoseInFrameChannel(pose_topic), fc.FrameTransformChannel(fv.TOPIC_TF)
        self.streams.append(Stream(pose_topic, codec.POSE_STAMPED, qos, [pose_channel, tf_channel],
                                   self._pose(pose_topic, pose_channel, tf_channel)))
        mesh_channel = fc.SceneUpdateChannel(mesh_topic)
        self.streams.append(Stream(mesh_topic, MARKER, latched_qos(), [mesh_channel],
                                   lambda raw: mesh_channel.log(fv.scene_update(fv.marker_arrays(raw, mesh_topic)))))
        status_channel = foxglove.Channel(status_topic, message_encoding="json")
        self.streams.append(Stream(status_topic, codec.STRING, latched_qos(), [status_channel],
                                   lambda raw: status_channel.log(fv.round_status(
                                       decode(raw, codec.STRING, status_topic).data))))
        self._progress = foxglove.Channel(fv.TOPIC_PROGRESS, message_encoding="json")
        try:
            self.server = foxglove.start_server(name="uda_ros", host=p.host, port=p.port)
        except Exception as exc:  # noqa: BLE001 - the SDK raises its own error types for a taken or bad address
            raise InputError(f"ws://{p.host}:{p.port}: cannot serve the Foxglove bridge ({exc})") from None
        self.get_logger().info(f"Foxglove WebSocket server on ws://{p.host}:{self.server.port} "
                               f"(layout: config/foxglove_layout.json)")
        self.create_timer(0.5, self._follow_viewers)
        if p.progress_period_s > 0:
            self.create_timer(p.progress_period_s, guarded(self, self.warn, fv.TOPIC_PROGRESS, self._send_progress))
        self.create_timer(p.log_period_s, self._report)

    def _image_stream(self, topic: str, msgtype: str, qos: QoSProfile) -> Stream:
        channel = fc.RawImageChannel(topic)

        def take(raw: bytes) -> None:
            msg = decode(raw, msgtype, topic)
            channel.log(fv.raw_image(codec.decode_color(msg, topic), codec.stamp_ns(msg), msg.header.frame_id))

        return Stream(topic, msgtype, qos, [channel], take)

    def _pose(self, topic: str, pose_channel, tf_channel) -> Callable[[bytes], None]:
        def take(raw: bytes) -> None:
            msg = decode(raw, codec.POSE_STAMPED, topic)
            T, stamp = codec.decode_pose(msg), codec.stamp_ns(msg)
            if T is None:
                raise InputError(f"{topic}: pose at {stamp} ns has NaN/inf values; not shown")
            world = msg.header.frame_id or FRAME_ID_MAP
            pose_channel.log(fv.pose_in_frame(T, stamp, world))
            tf_channel.log(fv.frame_transform(T, stamp, world, self.camera_frame))
        return take

    def _follow_viewers(self) -> None:
        """Subscribe to a ROS topic while a viewer watches one of its channels, and only then."""
        for s in self.streams:
            wanted = s.wanted()
            if wanted and s.subscription is None:
                s.subscription = self.subscribe(s.msgtype, s.topic, self._forward(s), s.qos)
                self.get_logger().info(f"a viewer watches {s.topic}: subscribed")
            elif not wanted and s.subscription is not None:
                self.destroy_subscription(s.subscription)
                s.subscription = None
                self.get_logger().info(f"no viewer watches {s.topic}: unsubscribed")

    @staticmethod
    def _forward(stream: Stream) -> Callable[[bytes], None]:
        def take(raw: bytes) -> None:
            stream.take(raw)
            stream.forwarded += 1
        return take

    def _send_progress(self) -> None:
        if self._progress.has_sinks():
            self._progress.log(fv.progress_message(self.run_dir))

    def _report(self) -> None:
        watched = [f"{s.topic} {s.forwarded}" for s in self.streams if s.subscription is not None]
        self.get_logger().info("forwarded: " + (", ".join(watched) if watched else "nothing (no viewer)"))

    def close(self) -> None:
        super().close()
        self.server.stop()


def main(args: list[str] | None = None) -> None:
    run(FoxgloveBridgeNode, args)


if __name__ == "__main__":
    main()
