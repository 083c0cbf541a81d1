"""Topic names of a sensor bag; the defaults are the contract topics (docs/CONTRACT.md section 1)."""

from __future__ import annotations

from dataclasses import dataclass

from uda_ros.constants import (
    TOPIC_CAMERA_INFO,
    TOPIC_COLOR,
    TOPIC_COLOR_COMPRESSED,
    TOPIC_DEPTH,
    TOPIC_INSTANCE_GT,
    TOPIC_POSE,
    TOPIC_SEMANTIC_GT,
)


@dataclass(frozen=True)
class BagTopics:
    """Where each part of a camera frame lives in a bag (overridable from the CLI and config/*.yaml)."""

    color: str = TOPIC_COLOR  # sensor_msgs/Image rgb8 or bgr8
    color_compressed: str = TOPIC_COLOR_COMPRESSED  # sensor_msgs/CompressedImage, used when `color` is absent
    depth: str = TOPIC_DEPTH  # sensor_msgs/Image 16UC1 mm or 32FC1 m
    camera_info: str = TOPIC_CAMERA_INFO  # sensor_msgs/CameraInfo
    pose: str = TOPIC_POSE  # geometry_msgs/PoseStamped, T_world_camera in `map`
    semantic_gt: str = TOPIC_SEMANTIC_GT  # optional mono8 NYU40 ids
    instance_gt: str = TOPIC_INSTANCE_GT  # optional 16UC1 instance ids
