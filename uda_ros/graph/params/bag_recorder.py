"""bag_recorder_node's parameters."""

from __future__ import annotations

from dataclasses import dataclass

from uda_ros.constants import (TOPIC_MODEL_UPDATE, TOPIC_MULTIVIEW, TOPIC_MULTIVIEW_CONFIDENCE, TOPIC_POSE,
                               TOPIC_PREDICTION, TOPIC_REFINED_GRID, TOPIC_REFINED_INFORMED, TOPIC_REFINED_INSTANCE3D)
from uda_ros.graph import TOPIC_DIAGNOSTICS, TOPIC_ROUND_STATUS, color_topic
from uda_ros.graph.params import NodeParams, param
from uda_ros.io.bag_writer import COMPRESSIONS

LABEL_TOPICS = (TOPIC_PREDICTION, TOPIC_MULTIVIEW, TOPIC_REFINED_GRID, TOPIC_REFINED_INFORMED, TOPIC_REFINED_INSTANCE3D)
DEFAULT_TOPICS = (*LABEL_TOPICS, TOPIC_MULTIVIEW_CONFIDENCE, TOPIC_MODEL_UPDATE, *map(color_topic, LABEL_TOPICS),
                  TOPIC_POSE, TOPIC_ROUND_STATUS, TOPIC_DIAGNOSTICS)


@dataclass(frozen=True)
class BagRecorderParams(NodeParams):
    """Chosen topics into an MCAP rosbag2 directory, renamed into place when the node shuts down cleanly."""

    output: str = param("", "rosbag2 directory to write (must not exist yet); uda-ros graph sets it")
    topics: tuple[str, ...] = param(DEFAULT_TOPICS, "topics to record; the palette images, /camera/pose, "
                                                    "/uda/round/status and /diagnostics too, so that "
                                                    "config/foxglove_layout.json shows the recording. The colour "
                                                    "image is in the input bag (open both in Foxglove); add "
                                                    "/uda/map/mesh to record the mesh, which makes the mapper build "
                                                    "one every mesh_period_s (CPU it otherwise spends on mapping)")
    qos_depth: int = param(1000, "subscription queue depth (recording should not lose messages)")
    compression: str = param("none", f"MCAP chunk compression: {' or '.join(COMPRESSIONS)} (run_graph.sh "
                                     "--record-compression zstd)")
