"""foxglove_bridge_node's parameters."""

from __future__ import annotations

from dataclasses import dataclass

from uda_ros.constants import FRAME_ID_CAMERA, TOPIC_POSE
from uda_ros.graph import TOPIC_MAP_MESH, TOPIC_ROUND_STATUS
from uda_ros.graph.foxglove_view import LABEL_COLOR_TOPICS
from uda_ros.graph.params import RUN_DIR, StreamParams, param
from uda_ros.graph.params.color import ColorInputParams


@dataclass(frozen=True)
class FoxgloveBridgeParams(ColorInputParams, StreamParams):
    """The graph live in Foxglove over WebSocket: run_graph.sh --foxglove [PORT]; layout: config/foxglove_layout.json."""

    host: str = param("127.0.0.1", "address to serve on (127.0.0.1: this host only)")
    port: int = param(8765, "WebSocket port (0: any free port, logged)")
    run_dir: str = param(RUN_DIR, "run directory whose RUN_DIR/status is served on /uda/progress; uda-ros graph "
                                       "sets it")
    label_color_topics: tuple[str, ...] = param(tuple(LABEL_COLOR_TOPICS.values()), "rgb8 NYU40-palette label "
                                                "topics (<label topic>/color) to serve")
    pose_topic: str = param(TOPIC_POSE, "geometry_msgs/PoseStamped T_world_camera")
    camera_frame: str = param(FRAME_ID_CAMERA, "child frame of the camera transform on /tf")
    mesh_topic: str = param(TOPIC_MAP_MESH, "visualization_msgs/Marker TRIANGLE_LIST of the semantic map")
    round_status_topic: str = param(TOPIC_ROUND_STATUS, "the trainer's std_msgs/String JSON round status")
    progress_period_s: float = param(2.0, "seconds between /uda/progress messages (0: off)")
    qos_depth: int = param(2, "image and pose subscription queue depth")
    qos_reliability: str = param("best_effort", "best_effort (a slow viewer never holds a publisher up) or reliable")
