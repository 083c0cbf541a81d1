"""The instance layer's file (save/load), its point lookup and the instance-coloured map mesh."""

import copy

import numpy as np
import pytest
from mapping_scenes import DEFAULT_INTRINSICS, SyntheticRoom, look_pose
from test_instance_layer import CABINETS, FLOOR, VIEWS, render

from uda_ros.constants import NO_INSTANCE_RGB, NYU40_PALETTE, instance_colors
from uda_ros.errors import InputError
from uda_ros.graph.params.mapping import MappingParams
from uda_ros.mapping.config import MapConfig
from uda_ros.mapping.instance_file import InstanceFile
from uda_ros.mapping.instance_layer import InstanceConfig, InstanceLayer, mask_image
from uda_ros.mapping.mesh_preview import mesh_preview
from uda_ros.mapping.semantic_tsdf import SemanticTSDF

K = DEFAULT_INTRINSICS
#: A pose that lifted nothing, looking at both cabinets.
ASIDE = look_pose(np.array([3.3, 0.5, 1.45]), 1.7, -0.55)


def masks_of(which: np.ndarray) -> np.ndarray:
    return mask_image(np.stack([which == 1, which == 2, which == 0]))


@pytest.fixture(scope="module")
def scene():
    """(room, instance layer and semantic map of the floor and two cabinets from VIEWS[:2])."""
    room = SyntheticRoom([FLOOR, *CABINETS])
    layer, tsdf = InstanceLayer(InstanceConfig(merge_overlap=0.9)), SemanticTSDF(MapConfig(vote_weight="frame"))
    for pose in VIEWS[:2]:
        depth, labels, which = render(room, pose)
        layer.lift(masks_of(which), depth, K, pose)
        tsdf.integrate(depth, K, pose, labels)
    return room, layer, tsdf


def surface_points(room: SyntheticRoom, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(world points (N, 3) of the pixels that see a box, the box of each)."""
    depth, which = room.render_boxes(K, pose)
    v, u = np.nonzero(which >= 0)
    z = depth[v, u].astype(np.float64)
    cam = np.stack([(u - K.cx) / K.fx * z, (v - K.cy) / K.fy * z, z], 1)
    return cam @ pose[:3, :3].T + pose[:3, 3], which[v, u]


def test_a_saved_layer_loads_as_the_same_layer_and_goes_on_lifting_the_same(scene, tmp_path):
    room, layer, _ = scene
    path = layer.save(tmp_path / "render" / "instances.npz")
    loaded = InstanceLayer.load(path)
    assert loaded.cfg == layer.cfg and loaded.keyframes == layer.keyframes == 2
    assert loaded.num_blocks == layer.num_blocks and loaded.instance_voxels() == layer.instance_voxels()
    np.testing.assert_array_equal(loaded.roots(), layer.roots())
    classes = np.arange(len(layer.roots()), dtype=np.uint8) % 40 + 1
    classes[0] = 0
    depth, labels, _ = render(room, ASIDE)
    for a, b in zip(layer.render(depth, K, ASIDE, classes, labels), loaded.render(depth, K, ASIDE, classes, labels),
                    strict=True):
        np.testing.assert_array_equal(a, b)
    points, _ = surface_points(room, ASIDE)
    np.testing.assert_array_equal(loaded.instances_at(points), layer.instances_at(points))
    # The file holds the whole state: a third keyframe lifts into both the same way.
    depth, _, which = render(room, VIEWS[2])
    kept, fresh = copy.deepcopy(layer), InstanceLayer.load(path)
    np.testing.assert_array_equal(fresh.lift(masks_of(which), depth, K, VIEWS[2]),
                                  kept.lift(masks_of(which), depth, K, VIEWS[2]))
    assert fresh.instance_voxels() == kept.instance_voxels()
    again = InstanceLayer.load(fresh.save(tmp_path / "again.npz"))
    assert again.instance_voxels() == fresh.instance_voxels() and again.keyframes == 3
    empty = InstanceLayer.load(InstanceLayer().save(tmp_path / "empty.npz"))
    assert empty.num_blocks == 0 and empty.instance_voxels() == {} and not empty.instances_at(points).any()


def test_a_missing_truncated_or_foreign_file_is_one_line_naming_it(scene, tmp_path):
    _, layer, tsdf = scene
    good = layer.save(tmp_path / "good.npz").read_bytes()
    (tmp_path / "truncated.npz").write_bytes(good[: len(good) // 2])
    (tmp_path / "text.npz").write_text("not an instance layer\n")
    tsdf.save(tmp_path / "map.npz")  # a semantic map snapshot: an .npz with a meta record, of another kind
    meta = np.load(tmp_path / "good.npz")["meta"]

    def forged(name: str, blocks: int, owner: int, parent: list[int]) -> None:
        np.savez(tmp_path / name, meta=meta, coords=np.arange(3 * blocks, dtype=np.int32).reshape(-1, 3),
                 owner=np.full(512 * blocks, owner, np.int32), count=np.ones(512 * blocks, np.uint16),
                 parent=np.array(parent, np.int32))

    forged("cycle.npz", 0, 0, [0, 2, 3, 1])  # 1 -> 2 -> 3 -> 1
    forged("pair.npz", 0, 0, [0, 2, 1])  # 1 -> 2 -> 1: doubled, the identity
    forged("owner.npz", 1, 7, [0])
    for name, why in (("absent.npz", "not found"), ("truncated.npz", "not a valid instance layer file"),
                      ("text.npz", "not a valid"), ("map.npz", "kind None"), ("cycle.npz", "cycle"),
                      ("pair.npz", "cycle"), ("owner.npz", "instance ids outside 0..0")):
        with pytest.raises(InputError) as err:
            InstanceLayer.load(tmp_path / name)
        line = str(err.value)
        assert line.startswith(f"{tmp_path / name}: ") and why in line and "\n" not in line, line


def test_instances_at_gives_each_surface_point_its_voxels_instance(scene):
    room, layer, _ = scene
    points, box = surface_points(room, ASIDE)
    ids = layer.instances_at(points)
    assert ids.dtype == np.int32 and ids.shape == (len(points),)
    left, right = ids[box == 1], ids[box == 2]
    a, b = np.bincount(left).argmax(), np.bincount(right).argmax()
    assert a > 0 and b > 0 and a != b
    assert np.mean(left == a) > 0.9 and np.mean(right == b) > 0.9
    assert set(np.unique(ids).tolist()) <= {0, *layer.instance_voxels()}
    assert layer.instances_at(np.array([[50.0, 50.0, 50.0], [-3.0, 2.0, 9.0]])).tolist() == [0, 0]  # no voxel there
    assert InstanceLayer().instances_at(points).tolist() == [0] * len(points)
    assert layer.instances_at(np.zeros((0, 3))).shape == (0,)


def test_instance_palette_is_fixed_grey_for_none_and_not_the_class_palette():
    ids = np.arange(5000)
    colours = instance_colors(ids)
    assert colours.dtype == np.uint8 and colours.shape == (5000, 3)
    np.testing.assert_array_equal(colours, instance_colors(ids[::-1])[::-1])  # by id alone
    assert tuple(colours[0]) == NO_INSTANCE_RGB
    classes = {tuple(c) for c in NYU40_PALETTE.tolist()}
    assert not any(tuple(c) in classes or tuple(c) == NO_INSTANCE_RGB for c in colours[1:].tolist())
    assert all(np.abs(colours[i].astype(int) - colours[i + 1]).sum() > 60 for i in range(1, 4999))  # neighbours differ


def test_mesh_preview_by_instance_gives_each_vertex_its_instance(scene, monkeypatch):
    _, layer, tsdf = scene
    mesh = tsdf.labeled_mesh()
    monkeypatch.setattr(tsdf, "labeled_mesh", lambda: mesh)  # Open3D orders each extraction its own way
    vertices, labels = mesh_preview(tsdf, 10**6)
    same, ids = mesh_preview(tsdf, 10**6, layer)
    np.testing.assert_array_equal(same, vertices)
    assert ids.dtype == np.int32 and ids.shape == labels.shape
    np.testing.assert_array_equal(ids, layer.instances_at(vertices))
    assert np.mean(ids > 0) > 0.5 and len(set(ids.tolist()) - {0}) >= 3  # floor and both cabinets
    few, few_ids = mesh_preview(tsdf, 100, layer)  # thinned as by class
    np.testing.assert_array_equal(few, mesh_preview(tsdf, 100)[0])
    np.testing.assert_array_equal(few_ids, layer.instances_at(few))


def test_the_mesh_marker_takes_instance_colours():
    from uda_ros.graph import foxglove_view as fv
    from uda_ros.nodes.messages import mesh_marker

    ids = np.array([0, 1, 2, 3, 7, 41, 1000, 0, 5], np.int32)
    mesh = fv.marker_arrays(mesh_marker(np.zeros((9, 3)), ids, 1, "map", by_instance=True))
    np.testing.assert_allclose(mesh.colors[:, :3], instance_colors(ids) / 255.0, atol=1e-6)


def test_the_instance_file_is_loaded_when_it_changes_and_reported_once_when_missing_or_bad(scene, tmp_path):
    _, layer, _ = scene
    lines = []
    path = tmp_path / "render" / "instances.npz"
    source = InstanceFile(path, lambda line: lines.append(("info", line)), lambda line: lines.append(("warn", line)))
    assert source.poll() is None and source.poll() is None
    assert lines == [("info", f"{path}: no instance layer yet (no adaptation round); mesh coloured by class")]
    layer.save(path)
    first = source.poll()
    assert first is not None and first.instance_voxels() == layer.instance_voxels()
    assert source.poll() is first  # unchanged: not read again
    layer.save(path)  # the next round's file
    second = source.poll()
    assert second is not None and second is not first
    path.write_bytes(b"garbage")
    assert source.poll() is None and source.poll() is None
    assert len(lines) == 2 and lines[1][0] == "warn" and lines[1][1].startswith(f"{path}: not a valid instance layer")
    assert lines[1][1].endswith("; mesh coloured by class") and "\n" not in lines[1][1]


def test_mesh_color_is_class_or_instance():
    assert MappingParams().mesh_color == "class" and MappingParams().instances_file == ""
    assert MappingParams(mesh_color="instance").mesh_color == "instance"
    with pytest.raises(ValueError, match="mesh_color must be class or instance, got 'rainbow'"):
        MappingParams(mesh_color="rainbow")
