"""refine_node's parameters."""

from __future__ import annotations

from dataclasses import dataclass

from uda_ros.constants import (TOPIC_CAMERA_INFO, TOPIC_DEPTH, TOPIC_INSTANCE_GT, TOPIC_MULTIVIEW, TOPIC_REFINED_GRID,
                               TOPIC_REFINED_INFORMED)
from uda_ros.graph import TOPIC_REFINED_MASKS
from uda_ros.graph.params import RUN_DIR, FaultParams, StreamParams, param
from uda_ros.graph.params.color import ColorInputParams
from uda_ros.pipeline.config import REFINED_SETS, AdaptConfig
from uda_ros.refine.refine import RefineConfig


@dataclass(frozen=True)
class RefineParams(ColorInputParams, FaultParams, StreamParams):
    """Colour + Y^MC (+ depth and intrinsics for the geometric segmenter) -> Y^IR grid / informed."""

    depth_topic: str = param(TOPIC_DEPTH, "depth image registered to colour")
    camera_info_topic: str = param(TOPIC_CAMERA_INFO, "camera intrinsics (the latest is used)")
    instance_topic: str = param(TOPIC_INSTANCE_GT, "16UC1 instance ids (segmenter oracle only)")
    multiview_topic: str = param(TOPIC_MULTIVIEW, "Y^MC input")
    grid_topic: str = param(TOPIC_REFINED_GRID, "Y^IR from grid prompts")
    informed_topic: str = param(TOPIC_REFINED_INFORMED, "Y^IR from informed prompts")
    label_sets: tuple[str, ...] = param(tuple(REFINED_SETS), "refined sets to produce: ir_g (grid), ir_i (informed)")
    instance_masks: bool = param(False, "also publish the informed prompts' masks of every Y^MC on masks_topic, for "
                                        "the render node's 3D instance layer (strategies ir_3d, ir_g3d: uda-ros graph "
                                        "sets it)")
    masks_topic: str = param(TOPIC_REFINED_MASKS, "mono16 mask images (k = mask k, 0 = none) per keyframe")
    segmenter: str = param(AdaptConfig.segmenter, "promptable segmenter: geometric (no weights), sam "
                                                  "(sam_checkpoint) or oracle (instance ground truth)")
    sam_checkpoint: str = param("", "Ultralytics SAM checkpoint for segmenter sam")
    device: str = param(AdaptConfig.device, "torch device for segmenter sam")
    grid_spacing: int = param(RefineConfig.grid_spacing, "grid prompt spacing d in pixels")
    min_area_frac: float = param(RefineConfig.min_area_frac, "informed prompts: smallest Y^MC component a, fraction "
                                                             "of the image")
    run_dir: str = param(RUN_DIR, "run directory (keyframe cache in RUN_DIR/refine); uda-ros graph sets it")
    sync_capacity: int = param(30, "messages buffered per topic while waiting for the rest of a frame")
    queue_capacity: int = param(1000, "Y^MC images queued for refinement")
    color_labels: bool = param(True, "also publish the labels in the NYU40 palette (rgb8) on <label topic>/color "
                                     "while subscribed")

    def check(self) -> None:
        if self.segmenter == "sam" and not self.sam_checkpoint:
            raise ValueError("segmenter sam needs sam_checkpoint (no weights are downloaded)")
        if not set(self.label_sets) & set(REFINED_SETS):
            raise ValueError(f"label_sets {list(self.label_sets)}: none of {', '.join(REFINED_SETS)}")
