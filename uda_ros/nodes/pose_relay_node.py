"""Pose relay node: a robot's body poses (nav_msgs/Odometry or geometry_msgs/PoseStamped) -> /camera/pose.

The graph needs T_world_camera of the colour camera's optical frame, stamped exactly like the
images (uda_ros.graph.pose_relay). For every camera_info (or colour image) stamp, the relay publishes
the body pose at that stamp (interpolated between the two bracketing body poses, or the nearest
within `tolerance_s` at the ends of the stream) times the fixed body -> camera-optical extrinsic; a
stamp with no body pose within the tolerance gets no pose (a logged skip), so the frame is segmented
but not mapped.
"""

from __future__ import annotations

from uda_ros.errors import InputError
from uda_ros.graph.params.pose_relay import PoseRelayParams
from uda_ros.graph.pose_relay import Match, PoseRelay, extrinsic
from uda_ros.io import image_codec as codec
from uda_ros.nodes.messages import decode, encode, ros_type
from uda_ros.nodes.node_base import UdaNode
from uda_ros.nodes.runtime import run

INPUT_TYPES = {"odometry": "nav_msgs/msg/Odometry", "pose_stamped": codec.POSE_STAMPED}
STAMP_TYPES = {"camera_info": codec.CAMERA_INFO, "image": codec.IMAGE, "compressed_image": codec.COMPRESSED_IMAGE}


class PoseRelayNode(UdaNode[PoseRelayParams]):
    def __init__(self) -> None:
        super().__init__("pose_relay_node", PoseRelayParams)
        p = self.params
        self.input_topic, self.stamp_topic, self.input_type = p.input_topic, p.stamp_topic, p.input_type
        self.relay = PoseRelay(extrinsic(p.extrinsic_translation, p.extrinsic_rotation), int(p.tolerance_s * 1e9),
                               wait_ns=int(p.wait_s * 1e9))
        self.counts = {"exact": 0, "interpolated": 0, "nearest": 0, "skipped": 0}
        self._frame = p.world_frame
        self._pub = self.create_publisher(ros_type(codec.POSE_STAMPED), p.output_topic, self.stream_qos)
        self.subscribe(INPUT_TYPES[p.input_type], p.input_topic, self._on_body)
        msgtype = STAMP_TYPES[p.stamp_type]
        self.subscribe(msgtype, p.stamp_topic, self._on_stamp(msgtype))
        self.create_timer(p.log_period_s, self._report)

    def _on_body(self, raw: bytes) -> None:
        msg = decode(raw, INPUT_TYPES[self.input_type], self.input_topic)
        # Odometry's pose is a PoseWithCovariance, whose .pose reads like PoseStamped's.
        T = codec.decode_pose(msg.pose if self.input_type == "odometry" else msg)
        if T is None:
            raise InputError(f"{self.input_topic}: body pose at {codec.stamp_ns(msg)} ns has NaN/inf values; not used")
        self._frame = self.params.world_frame or msg.header.frame_id
        self._publish(self.relay.add_body(codec.stamp_ns(msg), T))

    def _on_stamp(self, msgtype: str):
        def take(raw: bytes) -> None:
            self._publish(self.relay.add_stamp(codec.stamp_ns(decode(raw, msgtype, self.stamp_topic))))
        return take

    def _publish(self, matches: list[Match]) -> None:
        for m in matches:
            if m.T_world_camera is None:
                self.counts["skipped"] += 1
                self.warn(self.stamp_topic, f"image at {m.stamp_ns} ns: no camera pose ({m.how}); frame not posed")
                continue
            self.counts[m.how] += 1
            self._pub.publish(encode(codec.encode_pose(m.T_world_camera, m.stamp_ns, self._frame)))

    def _report(self) -> None:
        self.get_logger().info("camera poses: " + ", ".join(f"{k} {v}" for k, v in self.counts.items()))

    def close(self) -> None:
        super().close()
        self._publish(self.relay.flush())
        self._report()


def main(args: list[str] | None = None) -> None:
    run(PoseRelayNode, args)


if __name__ == "__main__":
    main()
