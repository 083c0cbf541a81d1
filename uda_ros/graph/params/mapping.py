"""mapping_node's parameters."""

from __future__ import annotations

from dataclasses import dataclass

from uda_ros.constants import MESH_COLORS, TOPIC_CAMERA_INFO, TOPIC_DEPTH, TOPIC_POSE, TOPIC_PREDICTION
from uda_ros.graph.params import RUN_DIR, FaultParams, StreamParams, param
from uda_ros.mapping.config import MapConfig


@dataclass(frozen=True)
class MappingParams(FaultParams, StreamParams):
    """Depth + pose + Y* (exact stamps) -> the semantic TSDF, its snapshots and the RViz mesh."""

    depth_topic: str = param(TOPIC_DEPTH, "depth image (16UC1 mm or 32FC1 m), registered to colour")
    pose_topic: str = param(TOPIC_POSE, "geometry_msgs/PoseStamped T_world_camera (optical frame)")
    prediction_topic: str = param(TOPIC_PREDICTION, "Y* mono8 labels to fuse")
    camera_info_topic: str = param(TOPIC_CAMERA_INFO, "camera intrinsics (the latest is used)")
    run_dir: str = param(RUN_DIR, "run directory (snapshot default: RUN_DIR/mapping/map.npz); uda-ros graph "
                                       "sets it")
    snapshot: str = param("", "map snapshot file (empty: RUN_DIR/mapping/map.npz), read by the render node, which "
                              "runs on this host")
    voxel_size: float = param(MapConfig.voxel_size, "voxel size in metres (a restored snapshot keeps its own)")
    memory_budget_mb: float = param(MapConfig.memory_budget_mb, "hard cap on the map's voxel storage")
    restore: bool = param(True, "resume from the snapshot file when it exists (a restarted mapper goes on where it "
                                "was)")
    snapshot_every: int = param(50, "integrated frames between periodic snapshots (0: only on request and shutdown)")
    mesh_period_s: float = param(5.0, "seconds between mesh markers (visualization_msgs/Marker on /uda/map/mesh; 0: "
                                      "off)")
    mesh_max_triangles: int = param(30000, "triangles per mesh marker at most")
    mesh_color: str = param("class", "mesh vertex colours: class (NYU40 palette) or instance (a colour per 3D instance "
                                     "of the render node's instance layer; by class until its first round)")
    instances_file: str = param("", "instance layer file for mesh_color instance (empty: "
                                    "RUN_DIR/render/instances.npz), written by the render node after every round")
    sync_capacity: int = param(30, "messages buffered per topic while waiting for the rest of a frame")

    def check(self) -> None:
        if self.mesh_color not in MESH_COLORS:
            raise ValueError(f"mesh_color must be class or instance, got {self.mesh_color!r}")
