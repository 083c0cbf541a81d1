"""segmentation_node's parameters."""

from __future__ import annotations

from dataclasses import dataclass

from uda_ros.constants import TOPIC_MODEL_UPDATE, TOPIC_PREDICTION
from uda_ros.graph import TOPIC_MODEL_CHUNKS
from uda_ros.graph.params import RUN_DIR, StreamParams, param
from uda_ros.graph.params.color import ColorInputParams
from uda_ros.pipeline.config import AdaptConfig


@dataclass(frozen=True)
class SegmentationParams(ColorInputParams, StreamParams):
    """Colour -> Y* on /uda/labels/prediction, the weights hot-swapped from the trainer's checkpoints."""

    model: str = param("", "source checkpoint to start with (empty: the committed default model, or the paper's: "
                           "docs/ADAPTATION.md)")
    run_dir: str = param(RUN_DIR, "run directory (progress in RUN_DIR/status); uda-ros graph sets it")
    device: str = param(AdaptConfig.device, "torch device: cpu or cuda")
    prediction_topic: str = param(TOPIC_PREDICTION, "mono8 NYU40 prediction, same header as the colour image")
    model_update_topic: str = param(TOPIC_MODEL_UPDATE, "std_msgs/String checkpoint paths to hot-swap")
    model_chunks_topic: str = param(TOPIC_MODEL_CHUNKS, "the checkpoints' bytes in chunks (std_msgs/UInt8MultiArray), "
                                                        "from a trainer on another host")
    model_transfer_max_mb: float = param(1024.0, "largest checkpoint accepted over model_chunks_topic (MiB)")
    model_transfer_timeout_s: float = param(30.0, "a checkpoint transfer that gets no chunk for this long is dropped "
                                                  "(the current model stays)")
    torch_threads: int = param(0, "torch intra-op threads (0: torch's default)")
    color_labels: bool = param(True, "also publish the labels in the NYU40 palette (rgb8) on <label topic>/color "
                                     "while subscribed")
