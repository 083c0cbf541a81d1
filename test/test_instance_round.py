"""The render node's side of Y^IR3D (graph/instance_round.py): a round's views, their masks as they come, Y^IR3D."""

import numpy as np
import pytest
from test_instance_layer import FLOOR, TABLE, VIEWS, K, render, split_mask

from uda_ros.constants import NYU40_ID
from uda_ros.errors import InputError
from uda_ros.graph.instance_round import InstanceRound
from uda_ros.mapping.config import MapConfig
from uda_ros.mapping.instance_layer import InstanceConfig
from uda_ros.mapping.semantic_tsdf import SemanticTSDF
from mapping_scenes import SyntheticRoom


def _round(cfg: InstanceConfig | None = None):
    """A map of a table whose pixels are 30 % mislabelled chair in every view, and a round over three views."""
    room = SyntheticRoom([FLOOR, TABLE])
    tsdf = SemanticTSDF(MapConfig(vote_weight="frame"))
    rng = np.random.default_rng(0)
    views = []
    for pose in VIEWS:
        depth, labels, which = render(room, pose)
        noisy = labels.copy()
        noisy[(which == 1) & (rng.random(labels.shape) < 0.3)] = NYU40_ID["chair"]
        tsdf.integrate(depth, K, pose, noisy)
        views.append((depth, noisy, which))
    rnd = InstanceRound(tsdf, cfg)
    for stamp, (pose, (depth, noisy, _)) in enumerate(zip(VIEWS, views, strict=True)):
        rnd.view(stamp, K, pose, depth, noisy)
    return rnd, views


def test_masks_split_differently_per_view_give_one_instance_and_one_class_in_every_keyframe():
    rnd, views = _round()
    assert rnd.waiting == 3
    for stamp, parts in ((0, 2), (1, 1)):  # the table cut in two in one view, whole in the next
        rnd.lift(stamp, split_mask(views[stamp][2], 1, parts))
    assert rnd.waiting == 1 and not rnd.expects(0) and rnd.expects(2)
    painted = {p.stamp: p for p in rnd.paint()}
    assert list(painted) == [0, 1, 2]  # every keyframe of the round, in its order
    for stamp in (0, 1):
        which = views[stamp][2]
        assert np.all(painted[stamp].labels[which == 1] == NYU40_ID["table"])  # the chair votes lost, in 3D
        assert painted[stamp].hit[which == 1].all()
    # Keyframe 2 sent no masks: its Y^IR3D is its Y^MC, nothing painted.
    np.testing.assert_array_equal(painted[2].labels, views[2][1])
    assert not painted[2].hit.any()
    assert rnd.layer.num_instances == 2  # the table and the floor


def test_masks_of_another_round_twice_or_of_the_wrong_size_are_refused_and_change_nothing():
    rnd, views = _round()
    masks = split_mask(views[0][2], 1, 2)
    with pytest.raises(ValueError, match="not a keyframe of this round"):
        rnd.lift(99, masks)
    with pytest.raises(ValueError, match="are \\(2, 2\\)"):
        rnd.lift(0, np.zeros((2, 2), np.uint16))
    rnd.lift(0, masks)
    with pytest.raises(ValueError, match="lifted already"):
        rnd.lift(0, masks)
    assert rnd.waiting == 2


def test_a_layer_past_its_memory_budget_is_one_line_and_the_keyframe_keeps_its_y_mc():
    rnd, views = _round(InstanceConfig(memory_budget_mb=0.01))
    with pytest.raises(InputError, match="masks at 0 ns: .*keeps its Y\\^MC") as err:
        rnd.lift(0, split_mask(views[0][2], 1, 2))
    assert "\n" not in str(err.value)
    assert rnd.expects(0)
    np.testing.assert_array_equal(next(rnd.paint()).labels, views[0][1])
