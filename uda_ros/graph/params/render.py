"""render_node's parameters."""

from __future__ import annotations

from dataclasses import dataclass

from uda_ros.constants import TOPIC_CAMERA_INFO, TOPIC_MULTIVIEW, TOPIC_POSE, TOPIC_REFINED_INSTANCE3D
from uda_ros.graph import TOPIC_REFINED_MASKS
from uda_ros.graph.params import RUN_DIR, FaultParams, StreamParams, param
from uda_ros.graph.rounds import KeyframeConfig, RoundConfig
from uda_ros.mapping.config import RenderConfig


@dataclass(frozen=True)
class RenderParams(StreamParams, FaultParams):
    """Keyframe selection, the adaptation rounds and Y^MC rendered from the map's snapshot."""

    pose_topic: str = param(TOPIC_POSE, "geometry_msgs/PoseStamped T_world_camera (optical frame)")
    camera_info_topic: str = param(TOPIC_CAMERA_INFO, "camera intrinsics (the latest is used)")
    multiview_topic: str = param(TOPIC_MULTIVIEW, "Y^MC mono8 per keyframe, stamped like the keyframe")
    run_dir: str = param(RUN_DIR, "run directory (state in RUN_DIR/render)")
    snapshot: str = param("", "map snapshot to render from when the mapper's snapshot service does not answer "
                              "(empty: RUN_DIR/mapping/map.npz)")
    mc_fill: str = param(RenderConfig.fill, "Y^MC pixels without a map hit: nearest (the class of the nearest pixel "
                                            "with a hit: dense, as the paper) or none (left 0)")
    mode: str = param(RoundConfig.mode, "end_of_sequence or every_n_keyframes (online rounds; run_graph.sh "
                                        "--rounds-every N)")
    every_n: int = param(RoundConfig.every_n, "every_n_keyframes: new keyframes per round")
    continual: str = param(RoundConfig.continual, "every_n_keyframes: previous (each round fine-tunes the round "
                                                  "before's models on its new keyframes + the replay memory) or "
                                                  "cumulative (the source model on every keyframe kept)")
    replay: int = param(RoundConfig.replay, "previous: earlier keyframes replayed per round, balanced over the rooms "
                                            "seen (0: none)")
    keyframe_cap: int = param(RoundConfig.keyframe_cap, "keyframes kept at most, the oldest not in the replay memory "
                                                        "dropped first (0: all)")
    keyframe_stride: int = param(KeyframeConfig.stride, "every n-th posed adapt frame is a keyframe candidate (1 and "
                                                        "no thresholds: every adapt frame, as `uda-ros adapt`)")
    min_translation_m: float = param(KeyframeConfig.min_translation_m, "candidate needs this much motion since the "
                                                                       "last keyframe (0: off)")
    min_rotation_deg: float = param(KeyframeConfig.min_rotation_deg, "... or this much rotation (0: off)")
    instance_layer: bool = param(False, "lift the refine node's masks of each round's keyframes into a 3D instance "
                                        "layer and publish Y^IR3D (strategies ir_3d, ir_g3d: uda-ros graph sets it)")
    masks_topic: str = param(TOPIC_REFINED_MASKS, "the refine node's mask images, with instance_layer")
    instance3d_topic: str = param(TOPIC_REFINED_INSTANCE3D, "Y^IR3D mono8 per keyframe, with instance_layer")
    masks_timeout_s: float = param(120.0, "with instance_layer: a round paints Y^IR3D once no mask image came for "
                                          "this long (a keyframe without masks keeps its Y^MC)")
    snapshot_timeout_s: float = param(60.0, "seconds to wait for the mapper's snapshot")
    handshake_timeout_s: float = param(30.0, "seconds to wait for the trainer to collect a round")
    round_wait_s: float = param(3600.0, "seconds a due round waits for the trainer's previous round")
    color_labels: bool = param(True, "also publish the labels in the NYU40 palette (rgb8) on <label topic>/color "
                                     "while subscribed")

    def check(self) -> None:
        self.render, self.rounds, self.keyframes  # noqa: B018 - the configs check their values
        if not self.masks_timeout_s > 0:
            raise ValueError(f"masks_timeout_s must be > 0, got {self.masks_timeout_s}")

    @property
    def render(self) -> RenderConfig:
        return RenderConfig(self.mc_fill)

    @property
    def rounds(self) -> RoundConfig:
        return RoundConfig(self.mode, self.every_n, self.continual, self.replay, self.keyframe_cap)

    @property
    def keyframes(self) -> KeyframeConfig:
        return KeyframeConfig(self.keyframe_stride, self.min_translation_m, self.min_rotation_deg)
