"""bag_player_node's parameters."""

from __future__ import annotations

from dataclasses import dataclass

from uda_ros.constants import TOPIC_PREDICTION
from uda_ros.graph import TOPIC_MAP_INTEGRATED
from uda_ros.graph.params import RUN_DIR, TimeJumpParams, param
from uda_ros.io import image_codec as codec
from uda_ros.pipeline.config import AdaptConfig


@dataclass(frozen=True)
class BagPlayerParams(TimeJumpParams):
    """Plays a contract bag frame by frame (`bag` is required), marks its test split, starts the final round."""

    bag: str = param("", "contract bag to play (rosbag2 directory or .mcap)")
    rate: float = param(0.0, "real-time factor (0: as fast as flow control allows)")
    test_rate: float = param(-1.0, "real-time factor of the test frames, which are only evaluated (-1: rate; 0: as "
                                   "fast as flow control allows)")
    flow_control: bool = param(True, "wait for the graph's acknowledgements of each frame")
    pause_for_rounds: bool = param(False, "pause while a round announced on /uda/round is not done (an experiment's "
                                          "lockstep: no round is coalesced)")
    ack_timeout_s: float = param(30.0, "seconds to wait for one frame's acknowledgements")
    resend_attempts: int = param(3, "times an unacknowledged frame is sent again (flow control), e.g. to a node "
                                    "restarted mid-run")
    wait_for: tuple[str, ...] = param((TOPIC_PREDICTION,), "topics that must echo every frame's stamp")
    wait_for_posed: tuple[str, ...] = param((TOPIC_MAP_INTEGRATED,), "topics that must echo the stamp of frames "
                                                                     "with a pose")
    wait_for_nodes: tuple[str, ...] = param((), "node names whose subscriptions must be up before playing "
                                                "(run_graph.sh passes the nodes it started)")
    startup_timeout_s: float = param(300.0, "seconds to wait for those nodes")
    start_delay_s: float = param(1.0, "pause after they are up, for DDS matching")
    adapt_fraction: float = param(AdaptConfig.adapt_fraction, "leading fraction of the frames that adapt; the rest "
                                                              "test")
    test_bag: str = param("", "second sequence to test on, played after the bag (then every frame of bag adapts), "
                              "as `uda-ros adapt --test-bag` (run_graph.sh --test-bag)")
    color_format: str = param("rgb8", "colour encoding: rgb8, bgr8, jpeg or png (lossy jpeg changes Y* against "
                                      "uda-ros adapt)")
    depth_encoding: str = param("32FC1", "depth encoding: 32FC1 (lossless) or 16UC1")
    adapt_at_end: bool = param(True, "call /uda/adapt after the last frame")
    settle_s: float = param(2.0, "seconds between the last frame and /uda/adapt")
    adapt_timeout_s: float = param(60.0, "seconds to wait for the /uda/adapt service")
    run_dir: str = param(RUN_DIR, "run directory (progress in RUN_DIR/player)")
    resume: bool = param(True, "skip the frames a previous run of this player already sent")
    qos_depth: int = param(10, "publisher queue depth")
    passes: int = param(1, "times the bag is played in a row; each pass after the first goes back in time, which "
                           "the nodes handle as on_time_jump says (a resumed player resumes the first)")

    def check(self) -> None:
        if self.color_format not in codec.COLOR_FORMATS or self.depth_encoding not in codec.DEPTH_ENCODINGS:
            raise ValueError(f"color_format {self.color_format!r} / depth_encoding {self.depth_encoding!r} unknown")
        if self.passes < 1:
            raise ValueError(f"passes must be >= 1, got {self.passes}")
        if not 0.0 < self.adapt_fraction <= 1.0:
            raise ValueError(f"adapt_fraction must be in (0, 1], got {self.adapt_fraction}")
