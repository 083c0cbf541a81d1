"""pose_relay_node's parameters."""

from __future__ import annotations

from dataclasses import dataclass

from uda_ros.constants import TOPIC_CAMERA_INFO, TOPIC_POSE
from uda_ros.graph.params import StreamParams, param
from uda_ros.graph.pose_relay import BODY_TO_OPTICAL_XYZW

INPUT_TYPES = ("odometry", "pose_stamped")
STAMP_TYPES = ("camera_info", "image", "compressed_image")


@dataclass(frozen=True)
class PoseRelayParams(StreamParams):
    """run_graph.sh --pose-relay, or on a robot: body poses -> /camera/pose (docs/ROBOT.md)."""

    input_topic: str = param("/odom", "body poses of the robot (odometry or SLAM)")
    input_type: str = param("odometry", "odometry (nav_msgs/Odometry) or pose_stamped (geometry_msgs/PoseStamped)")
    stamp_topic: str = param(TOPIC_CAMERA_INFO, "topic whose stamps the camera poses get")
    stamp_type: str = param("camera_info", "camera_info, image or compressed_image")
    output_topic: str = param(TOPIC_POSE, "geometry_msgs/PoseStamped T_world_camera (optical frame)")
    extrinsic_translation: tuple[float, ...] = param((0.0, 0.0, 0.0), "camera optical frame origin in the body "
                                                     "frame (m)")
    extrinsic_rotation: tuple[float, ...] = param(tuple(BODY_TO_OPTICAL_XYZW), "body -> camera optical frame "
                                                  "rotation, quaternion x, y, z, w (default: the REP-103 body -> "
                                                  "optical rotation, no offset)")
    tolerance_s: float = param(0.05, "a body pose farther than this from an image stamp is not used")
    wait_s: float = param(1.0, "an image stamp waits this long (in image time) for a body pose after it")
    world_frame: str = param("", "frame_id of the published poses (empty: the body poses' own)")
    qos_depth: int = param(100, "subscription and publisher queue depth")

    def check(self) -> None:
        if self.input_type not in INPUT_TYPES:
            raise ValueError(f"input_type must be one of {', '.join(INPUT_TYPES)}, got {self.input_type!r}")
        if self.stamp_type not in STAMP_TYPES:
            raise ValueError(f"stamp_type must be one of {', '.join(STAMP_TYPES)}, got {self.stamp_type!r}")
