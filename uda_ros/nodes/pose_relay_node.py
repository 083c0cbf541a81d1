"""Pose relay node: a robot's body poses (nav_msgs/Odometry or geometry_msgs/PoseStamped) -> /camera/pose.

The graph needs T_world_camera of the colour camera's optical frame, stamped exactly like the
images (uda_ros.graph.pose_relay). For every camera_info (or colour image) stamp, the relay publishes
the body pose at that stamp (interpolated between the two bracketing body poses, or the nearest
within `tolerance_s` at the ends of the stream) times the fixed body -> camera-optical extrinsic; a
stamp with no body pose within the tolerance gets no pose (a logged skip), so the frame is segmented
but not mapped.
"""

from __future__ import annotations

from rclpy.node import Node

from uda_ros.constants import TOPIC_CAMERA_INFO, TOPIC_POSE
from uda_ros.errors import InputError
from uda_ros.graph.pose_relay import BODY_TO_OPTICAL_XYZW, Match, PoseRelay, extrinsic
from uda_ros.io import image_codec as codec
from uda_ros.nodes.messages import decode, encode, ros_type, stream_qos
from uda_ros.nodes.parameters import declare
from uda_ros.nodes.runtime import WarnOnce, guarded, run

INPUT_TYPES = {"odometry": "nav_msgs/msg/Odometry", "pose_stamped": codec.POSE_STAMPED}
STAMP_TYPES = {"camera_info": codec.CAMERA_INFO, "image": codec.IMAGE, "compressed_image": codec.COMPRESSED_IMAGE}


class PoseRelayNode(Node):
    def __init__(self) -> None:
        super().__init__("pose_relay_node")
        p = lambda name, default, text: declare(self, name, default, text)  # noqa: E731
        self.input_topic = p("input_topic", "/odom", "body poses of the robot (odometry or SLAM)")
        input_type = p("input_type", "odometry", "odometry (nav_msgs/Odometry) or pose_stamped (geometry_msgs/PoseStamped)")
        self.stamp_topic = p("stamp_topic", TOPIC_CAMERA_INFO, "topic whose stamps the camera poses get")
        stamp_type = p("stamp_type", "camera_info", "camera_info, image or compressed_image")
        output_topic = p("output_topic", TOPIC_POSE, "geometry_msgs/PoseStamped T_world_camera (optical frame)")
        translation = p("extrinsic_translation", [0.0, 0.0, 0.0], "camera optical frame origin in the body frame (m)")
        rotation = p("extrinsic_rotation", list(BODY_TO_OPTICAL_XYZW), "body -> camera optical frame rotation, "
                     "quaternion x, y, z, w (default: the REP-103 body -> optical rotation, no offset)")
        tolerance = p("tolerance_s", 0.05, "a body pose farther than this from an image stamp is not used")
        wait = p("wait_s", 1.0, "an image stamp waits this long (in image time) for a body pose after it")
        self.world_frame = p("world_frame", "", "frame_id of the published poses (empty: the body poses' own)")
        qos = stream_qos(p("qos_depth", 100, "subscription and publisher queue depth"),
                            p("qos_reliability", "reliable", "reliable or best_effort"))
        log_period = p("log_period_s", 10.0, "seconds between progress lines")
        if input_type not in INPUT_TYPES:
            raise InputError(f"input_type must be one of {', '.join(INPUT_TYPES)}, got {input_type!r}")
        if stamp_type not in STAMP_TYPES:
            raise InputError(f"stamp_type must be one of {', '.join(STAMP_TYPES)}, got {stamp_type!r}")
        self.relay = PoseRelay(extrinsic(translation, rotation), int(tolerance * 1e9), wait_ns=int(wait * 1e9))
        self.input_type = input_type
        self.counts = {"exact": 0, "interpolated": 0, "nearest": 0, "skipped": 0}
        self._frame = self.world_frame
        self._warn = WarnOnce(self)
        self._pub = self.create_publisher(ros_type(codec.POSE_STAMPED), output_topic, qos)
        self.create_subscription(ros_type(INPUT_TYPES[input_type]), self.input_topic,
                                 guarded(self, self._warn, self.input_topic, self._on_body), qos, raw=True)
        msgtype = STAMP_TYPES[stamp_type]
        self.create_subscription(ros_type(msgtype), self.stamp_topic,
                                 guarded(self, self._warn, self.stamp_topic, self._on_stamp(msgtype)), qos, raw=True)
        self.create_timer(log_period, self._report)

    def _on_body(self, raw: bytes) -> None:
        msg = decode(raw, INPUT_TYPES[self.input_type], self.input_topic)
        # Odometry's pose is a PoseWithCovariance, whose .pose reads like PoseStamped's.
        T = codec.decode_pose(msg.pose if self.input_type == "odometry" else msg)
        if T is None:
            raise InputError(f"{self.input_topic}: body pose at {codec.stamp_ns(msg)} ns has NaN/inf values; not used")
        self._frame = self.world_frame or msg.header.frame_id
        self._publish(self.relay.add_body(codec.stamp_ns(msg), T))

    def _on_stamp(self, msgtype: str):
        def take(raw: bytes) -> None:
            self._publish(self.relay.add_stamp(codec.stamp_ns(decode(raw, msgtype, self.stamp_topic))))
        return take

    def _publish(self, matches: list[Match]) -> None:
        for m in matches:
            if m.T_world_camera is None:
                self.counts["skipped"] += 1
                self._warn(self.stamp_topic, f"image at {m.stamp_ns} ns: no camera pose ({m.how}); frame not posed")
                continue
            self.counts[m.how] += 1
            self._pub.publish(encode(codec.encode_pose(m.T_world_camera, m.stamp_ns, self._frame)))

    def _report(self) -> None:
        self.get_logger().info("camera poses: " + ", ".join(f"{k} {v}" for k, v in self.counts.items()))

    def close(self) -> None:
        self._publish(self.relay.flush())
        self._report()


def main(args: list[str] | None = None) -> None:
    run(PoseRelayNode, args)


if __name__ == "__main__":
    main()
