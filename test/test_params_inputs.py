"""The value checks the segmentation, refine and bridge nodes did by hand, now in their parameter dataclasses."""

from __future__ import annotations

import pytest

from uda_ros.graph.params.foxglove_bridge import FoxgloveBridgeParams
from uda_ros.graph.params.refine import RefineParams
from uda_ros.graph.params.segmentation import SegmentationParams
from uda_ros.io import image_codec as codec


def test_color_transport_picks_the_topic_and_refuses_other_values():
    assert SegmentationParams().color_input == ("/camera/color/image_raw", codec.IMAGE)
    assert FoxgloveBridgeParams(color_transport="compressed", color_compressed_topic="/c").color_input == \
        ("/c", codec.COMPRESSED_IMAGE)
    with pytest.raises(ValueError, match="^color_transport must be raw or compressed, got 'theora'$"):
        RefineParams(color_transport="theora")


def test_refine_needs_a_sam_checkpoint_and_a_refined_set():
    with pytest.raises(ValueError, match="^segmenter sam needs sam_checkpoint"):
        RefineParams(segmenter="sam")
    assert RefineParams(segmenter="sam", sam_checkpoint="sam_b.pt").sam_checkpoint == "sam_b.pt"
    with pytest.raises(ValueError, match=r"^label_sets \['mc'\]: none of ir_g, ir_i$"):
        RefineParams(label_sets=("mc",))
