"""The colour input of the nodes that read the camera's colour stream, raw or compressed."""

from __future__ import annotations

from dataclasses import dataclass

from uda_ros.constants import TOPIC_COLOR, TOPIC_COLOR_COMPRESSED
from uda_ros.graph.params import NodeParams, param
from uda_ros.io import image_codec as codec

COLOR_TRANSPORTS = {"raw": codec.IMAGE, "compressed": codec.COMPRESSED_IMAGE}


@dataclass(frozen=True)
class ColorInputParams(NodeParams):
    """color_transport picks which of the two colour topics the node subscribes to."""

    color_transport: str = param("raw", "raw (sensor_msgs/Image) or compressed (sensor_msgs/CompressedImage)")
    color_topic: str = param(TOPIC_COLOR, "raw colour topic (rgb8 or bgr8)")
    color_compressed_topic: str = param(TOPIC_COLOR_COMPRESSED, "compressed colour topic (jpeg or png)")

    def check(self) -> None:
        if self.color_transport not in COLOR_TRANSPORTS:
            raise ValueError(f"color_transport must be raw or compressed, got {self.color_transport!r}")

    @property
    def color_input(self) -> tuple[str, str]:
        """(topic, message type) of the colour the node subscribes to."""
        raw = self.color_transport == "raw"
        return (self.color_topic if raw else self.color_compressed_topic), COLOR_TRANSPORTS[self.color_transport]
