"""3D instance layer (mapping/instance_layer.py): matching, merging, class vote, memory cap, Y^IR3D."""

import numpy as np
import pytest
from mapping_scenes import DEFAULT_INTRINSICS, Box, SyntheticRoom, look_pose

from uda_ros.constants import NYU40_ID
from uda_ros.mapping.config import MapConfig
from uda_ros.mapping.instance_layer import InstanceConfig, InstanceLayer, InstanceMemoryError, mask_image
from uda_ros.mapping.semantic_tsdf import SemanticTSDF

K = DEFAULT_INTRINSICS
FLOOR = Box((-1.0, -1.0, -0.1), (7.0, 7.0, 0.0), NYU40_ID["floor"])
TABLE = Box((2.4, 2.0, 0.0), (3.6, 2.8, 0.75), NYU40_ID["table"])
#: Two cabinets side by side, touching along x = 3.0.
CABINETS = [Box((2.2, 2.2, 0.0), (3.0, 2.8, 0.9), NYU40_ID["cabinet"]),
            Box((3.0, 2.2, 0.0), (3.8, 2.8, 0.9), NYU40_ID["cabinet"])]
VIEWS = [look_pose(np.array([3.0, 0.4, 1.5]), np.pi / 2, -0.55), look_pose(np.array([1.8, 0.7, 1.4]), 1.1, -0.5),
         look_pose(np.array([4.2, 0.6, 1.6]), 2.0, -0.6)]


def render(room: SyntheticRoom, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(depth, labels, index of the box each pixel sees, -1 = none)."""
    depth, box = room.render_boxes(K, pose)
    return depth, room.render(K, pose)[1], box


def owners_of(layer: InstanceLayer, room: SyntheticRoom, box: int) -> np.ndarray:
    """The instances the layer holds on the voxels that `box` covers, from every view."""
    found = []
    for pose in VIEWS:
        depth, _, which = render(room, pose)
        _, _, vox = layer._lift(depth, K, pose, which == box)
        found.append(layer._owners(vox))
    owners = np.concatenate(found)
    return owners[owners > 0]


def split_mask(which: np.ndarray, box: int, parts: int) -> np.ndarray:
    """The box's pixels cut into `parts` masks by image column, and the floor as one more mask."""
    cols = np.nonzero((which == box).any(0))[0]
    edges = np.linspace(cols.min(), cols.max() + 1, parts + 1).astype(int)
    masks = [(which == box) & (np.arange(K.width) >= a) & (np.arange(K.width) < b)
             for a, b in zip(edges[:-1], edges[1:], strict=True)]
    return mask_image(np.stack([*masks, which == 0]))


@pytest.mark.parametrize("order", [(2, 1), (1, 2)])
def test_two_views_of_one_object_split_differently_end_as_one_instance(order):
    room = SyntheticRoom([FLOOR, TABLE])
    layer = InstanceLayer()
    table_ids = []
    for parts, pose in zip(order, VIEWS[:2], strict=True):
        depth, _, which = render(room, pose)
        ids = layer.lift(split_mask(which, 1, parts), depth, K, pose)
        assert np.all(ids[1:] > 0)
        table_ids += ids[1:parts + 1].tolist()
    # Every table mask of both views is now one instance (what paint() gives each keyframe's masks) ...
    assert len(set(layer.roots()[table_ids].tolist())) == 1
    # ... and so is (nearly) every voxel of the table.
    table = owners_of(layer, room, 1)
    assert len(table) > 200
    values, counts = np.unique(table, return_counts=True)
    assert counts.max() / counts.sum() > 0.97, dict(zip(values, counts, strict=True))
    floor = owners_of(layer, room, 0)
    assert np.bincount(floor).argmax() != values[counts.argmax()]


def test_two_objects_side_by_side_stay_two():
    room = SyntheticRoom([FLOOR, *CABINETS])
    layer = InstanceLayer()
    for pose in VIEWS:
        depth, _, which = render(room, pose)
        layer.lift(mask_image(np.stack([which == 1, which == 2, which == 0])), depth, K, pose)
    left, right = owners_of(layer, room, 1), owners_of(layer, room, 2)
    a, b = np.bincount(left).argmax(), np.bincount(right).argmax()
    assert a != b
    assert np.mean(left == a) > 0.9 and np.mean(right == b) > 0.9


def test_one_view_that_joins_two_pieces_merges_them_and_keeps_them_merged():
    room = SyntheticRoom([FLOOR, *CABINETS])
    layer = InstanceLayer()
    depth, _, which = render(room, VIEWS[0])
    first = layer.lift(mask_image(np.stack([which == 1, which == 2])), depth, K, VIEWS[0])
    assert first[1] != first[2]
    depth, _, which = render(room, VIEWS[1])
    layer.lift(mask_image(np.stack([(which == 1) | (which == 2)])), depth, K, VIEWS[1])
    assert layer.roots()[first[1]] == layer.roots()[first[2]]
    both = np.concatenate([owners_of(layer, room, 1), owners_of(layer, room, 2)])
    assert np.mean(both == np.bincount(both).argmax()) > 0.97


def test_instance_class_is_the_majority_of_the_maps_votes_and_paints_every_mask_pixel():
    room = SyntheticRoom([FLOOR, TABLE])
    tsdf = SemanticTSDF(MapConfig(vote_weight="frame"))
    layer = InstanceLayer()
    rng = np.random.default_rng(0)
    lifted = []
    for pose in VIEWS:
        depth, labels, which = render(room, pose)
        noisy = labels.copy()
        flip = (which == 1) & (rng.random(labels.shape) < 0.3)
        noisy[flip] = NYU40_ID["chair"]  # 30 % of the table's pixels called chair in every view
        tsdf.integrate(depth, K, pose, noisy)
        masks = split_mask(which, 1, 2)
        lifted.append((masks, layer.lift(masks, depth, K, pose), noisy, which))
    classes = layer.instance_classes(tsdf)
    assert classes.dtype == np.uint8 and classes[0] == 0
    for masks, ids, noisy, which in lifted:
        y, painted = layer.paint(masks, ids, classes, noisy)
        assert np.all(y[which == 1] == NYU40_ID["table"])
        assert np.all(y[which == 0] == NYU40_ID["floor"])
        assert painted[which >= 0].mean() > 0.99 and not painted[masks == 0].any()
    # Rendered from a pose that lifted nothing, each pixel takes its voxel's instance's class.
    pose = look_pose(np.array([3.3, 0.5, 1.45]), 1.7, -0.55)
    depth, labels, which = render(room, pose)
    y, painted = layer.render(depth, K, pose, classes, np.zeros_like(labels))
    assert painted[which == 1].mean() > 0.9
    # The rest is where the table meets the floor: the voxels at z = 0 hold floor.
    assert np.mean(y[painted & (which == 1)] == NYU40_ID["table"]) > 0.97


def test_memory_cap_raises_one_line_and_leaves_the_layer_unchanged():
    room = SyntheticRoom([FLOOR, TABLE])
    depth, _, which = render(room, VIEWS[0])
    layer = InstanceLayer(InstanceConfig(memory_budget_mb=0.02))
    with pytest.raises(InstanceMemoryError) as err:
        layer.lift(mask_image(np.stack([which == 1, which == 0])), depth, K, VIEWS[0])
    assert "\n" not in str(err.value) and "memory_budget_mb=0.02" in str(err.value)
    assert layer.num_blocks == 0 and layer.num_instances == 0 and len(layer.roots()) == 1  # no instance made
    big = InstanceLayer()
    big.lift(mask_image(np.stack([which == 1, which == 0])), depth, K, VIEWS[0])
    assert 0 < big.memory_bytes <= big.cfg.memory_budget_mb * 2**20
    assert big.num_instances == 2


def test_invalid_pose_small_masks_and_bad_config():
    room = SyntheticRoom([FLOOR, TABLE])
    depth, _, which = render(room, VIEWS[0])
    layer = InstanceLayer()
    assert not layer.lift(mask_image(np.stack([which == 1])), depth, K, None).any()
    speck = np.zeros(which.shape, bool)
    speck[120, 160] = True
    assert layer.lift(mask_image(np.stack([speck, which == 1])), depth, K, VIEWS[0]).tolist()[1] == 0
    with pytest.raises(ValueError, match="merge_overlap"):
        InstanceConfig(merge_overlap=0.0)
    with pytest.raises(ValueError, match="does not match the map"):
        layer.instance_classes(SemanticTSDF(MapConfig(voxel_size=0.03)))
