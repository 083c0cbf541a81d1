"""Per-voxel vote margin and the confidence image rendered beside Y^MC (docs/MAPPING.md, "Confidence")."""

import numpy as np
import pytest
from mapping_scenes import DEFAULT_INTRINSICS

from uda_ros.mapping.config import MapConfig, RenderConfig
from uda_ros.mapping.label_renderer import LabelRenderer
from uda_ros.mapping.reference_renderer import ReferenceRenderer
from uda_ros.mapping.semantic_tsdf import SemanticTSDF
from uda_ros.mapping.voxel_confidence import vote_margin

K = DEFAULT_INTRINSICS


def at_wall(distance: float, x: float = 0.0) -> np.ndarray:
    """T_world_camera at (x, 0, 5 - distance) looking along +z at the wall z = 5."""
    pose = np.eye(4)
    pose[:3, 3] = (x, 0.0, 5.0 - distance)
    return pose


@pytest.fixture(scope="module")
def split_wall() -> SemanticTSDF:
    """A wall 2 m away: its left half called class 1 in all four views, its right half 1, 1, 1 and 2."""
    tsdf = SemanticTSDF(MapConfig(vote_weight="frame"))
    depth = np.full((K.height, K.width), 2.0, np.float32)
    for i in range(4):
        labels = np.ones(depth.shape, np.uint8)
        labels[:, K.width // 2:] = 2 if i == 3 else 1
        assert tsdf.integrate(depth, K, at_wall(2.0, 0.002 * i), labels)
    return tsdf


def test_vote_margin_is_first_minus_second_over_all_votes(split_wall):
    margin = vote_margin(split_wall)
    labels = split_wall.voxel_labels()
    assert np.all(margin[labels == 0] == 0)
    ev = split_wall.evidence().astype(np.float32)
    has = labels > 0
    top = np.sort(ev[has], 1)
    want = np.clip(np.rint(255 * (top[:, -1] - top[:, -2]) / ev[has].sum(1)), 1, 255)
    np.testing.assert_array_equal(margin[has], want)
    # One class only: certain; three votes against one: (3 - 1) / 4.
    assert set(np.unique(margin[has])) >= {255, 128}


def test_rendered_confidence_follows_the_votes_and_is_zero_without_information(split_wall):
    out = LabelRenderer(split_wall, RenderConfig(fill="none")).render(K, at_wall(2.0))
    assert out.confidence.dtype == np.uint8 and out.confidence.shape == out.labels.shape
    left, right = out.confidence[:, 20:K.width // 2 - 20], out.confidence[:, K.width // 2 + 20:-20]
    hit_left, hit_right = out.hit[:, 20:K.width // 2 - 20], out.hit[:, K.width // 2 + 20:-20]
    assert np.median(left[hit_left]) >= 250
    assert 118 <= np.median(right[hit_right]) <= 138
    assert np.all(out.confidence[~out.hit] == 0)


def test_filled_pixels_take_their_source_pixels_confidence(split_wall):
    # From 5 m the 2 m wall patch fills only the middle of the image; the fill reaches the borders.
    dense = LabelRenderer(split_wall).render(K, at_wall(4.0))
    assert 0.1 < dense.hit.mean() < 0.9
    filled = ~dense.hit
    far_left, far_right = filled[:, :10], filled[:, -10:]
    assert far_left.any() and far_right.any()
    assert np.all(dense.confidence[:, :10][far_left] >= 250)
    assert np.all(dense.confidence[:, -10:][far_right] <= 140)
    values = set(np.unique(dense.confidence[filled]))
    assert values <= set(np.unique(dense.confidence[dense.hit]))


def test_empty_map_and_reference_renderer():
    empty = LabelRenderer(SemanticTSDF()).render(K, at_wall(2.0))
    assert not empty.confidence.any()
    tsdf = SemanticTSDF()
    tsdf.integrate(np.full((K.height, K.width), 2.0, np.float32), K, at_wall(2.0), np.ones((K.height, K.width), np.uint8))
    assert ReferenceRenderer(tsdf).render(K, at_wall(2.0)).confidence is None


def test_confidence_is_recomputed_after_new_frames(split_wall):
    tsdf = SemanticTSDF(MapConfig(vote_weight="frame"))
    depth = np.full((K.height, K.width), 2.0, np.float32)
    renderer = LabelRenderer(tsdf, RenderConfig(fill="none"))
    tsdf.integrate(depth, K, at_wall(2.0), np.ones(depth.shape, np.uint8))
    before = np.median(renderer.render(K, at_wall(2.0)).confidence[40:-40, 40:-40])
    tsdf.integrate(depth, K, at_wall(2.0, 0.001), np.full(depth.shape, 2, np.uint8))
    after = np.median(renderer.render(K, at_wall(2.0)).confidence[40:-40, 40:-40])
    assert before >= 250 and after <= 5


def test_confident_labels_ignore_doubtful_pixels_of_every_pseudo_label_set_but_y_star():
    from uda_ros.errors import InputError
    from uda_ros.pipeline.config import AdaptConfig
    from uda_ros.pipeline.stages import confident_labels

    y = np.full((2, 3), 5, np.uint8)
    conf = np.array([[0, 127, 128], [200, 255, 1]], np.uint8)
    out = confident_labels({"pt": [y], "mc": [y], "ir_i": [y + 1]}, [conf], 0.5)
    np.testing.assert_array_equal(out["pt"][0], y)
    np.testing.assert_array_equal(out["mc"][0], [[0, 0, 5], [5, 5, 0]])
    np.testing.assert_array_equal(out["ir_i"][0], [[0, 0, 6], [6, 6, 0]])
    with pytest.raises(ValueError, match="keyframe 0 has no confidence"):
        confident_labels({"mc": [y]}, [conf[:1]], 0.5)
    with pytest.raises(InputError, match="pseudo weight"):
        AdaptConfig(pseudo_weight="entropy")
    assert AdaptConfig().pseudo_weight == "none"
