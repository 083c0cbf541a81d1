"""Semantic TSDF + Y^MC renderers on the synthetic box room (test/mapping_scenes.py)."""

from __future__ import annotations

import dataclasses
import hashlib

import numpy as np
import open3d.core as o3c
import pytest
from scipy import ndimage
from mapping_scenes import DEFAULT_INTRINSICS, SyntheticRoom

from uda_ros.errors import InputError
from uda_ros.eval.metrics import ConfusionMatrix
from uda_ros.frames import CameraIntrinsics
from uda_ros.mapping.config import MapConfig, RenderConfig
from uda_ros.mapping.label_renderer import LabelRenderer, range_map_down_factor, trilinear_vote
from uda_ros.mapping.mesh_preview import mesh_preview
from uda_ros.mapping.reference_renderer import ReferenceRenderer
from uda_ros.mapping.semantic_tsdf import MapMemoryError, SemanticTSDF

N_FRAMES = 40
VOXEL = 0.05


@pytest.fixture(scope="module")
def room() -> SyntheticRoom:
    return SyntheticRoom()


@pytest.fixture(scope="module")
def frames(room):
    return list(room.frames(N_FRAMES))


def build(frames, labels=None, **cfg) -> SemanticTSDF:
    tsdf = SemanticTSDF(MapConfig(**cfg))
    for i, f in enumerate(frames):
        tsdf.integrate_frame(f, f.semantic_gt if labels is None else labels[i])
    return tsdf


@pytest.fixture(scope="module")
def oracle_map(frames) -> SemanticTSDF:
    return build(frames)


def render_miou(renderer, frames) -> float:
    cm = ConfusionMatrix()
    for f in frames:
        cm.update(renderer.render(f.intrinsics, f.pose).labels, f.semantic_gt)
    return cm.miou()


def by_block_key(tsdf: SemanticTSDF, per_voxel: np.ndarray) -> np.ndarray:
    """Rows of a per-voxel array for the allocated blocks in block-key order (buffer order is arbitrary)."""
    hm = tsdf.vbg.hashmap()
    buf = hm.active_buf_indices().numpy().astype(np.int64)
    keys = hm.key_tensor().numpy()[buf]
    order = np.lexsort(keys.T[::-1])
    blocks = per_voxel.reshape(hm.capacity(), tsdf.cfg.block_resolution**3, *per_voxel.shape[1:])
    return blocks[buf[order]]


def depth_error(rendered: np.ndarray, measured: np.ndarray, depth_max: float = 5.0) -> float:
    """Median |rendered - measured| over measured pixels in range; a rendered miss counts as 0 m."""
    valid = (measured > 0) & (measured <= depth_max)
    return float(np.median(np.abs(rendered - measured)[valid]))


# ------------------------------------------------------------------ geometry conventions


def test_rerendered_depth_matches_measured_depth(oracle_map, frames):
    renderer = LabelRenderer(oracle_map)
    for f in frames[::8]:
        assert depth_error(renderer.render(f.intrinsics, f.pose).depth, f.depth) < VOXEL


def test_wrong_rotation_convention_is_caught(oracle_map, frames):
    renderer = LabelRenderer(oracle_map)
    errors = []
    for f in frames[::8]:
        wrong = f.pose.copy()
        wrong[:3, :3] = f.pose[:3, :3].T  # T_camera_world's rotation instead of T_world_camera's
        errors.append(depth_error(renderer.render(f.intrinsics, wrong).depth, f.depth))
    assert np.median(errors) > 5 * VOXEL


def test_wrong_intrinsics_convention_is_caught(oracle_map, frames):
    renderer = LabelRenderer(oracle_map)
    k = DEFAULT_INTRINSICS
    swapped = CameraIntrinsics(k.width, k.height, k.fy, k.fx, k.cy, k.cx)  # u/v (row/column) mix-up
    errors = [depth_error(renderer.render(swapped, f.pose).depth, f.depth) for f in frames[::8]]
    assert np.median(errors) > 2 * VOXEL


def test_map_surface_lies_on_the_scene_in_world_frame(oracle_map, room):
    points = oracle_map.vbg.extract_point_cloud(weight_threshold=1.5).point.positions
    distance = room.scene.compute_distance(points.to(o3c.float32)).numpy()
    assert len(distance) > 1000
    assert np.median(distance) < VOXEL / 2


def test_mesh_preview_is_the_labelled_surface_evenly_thinned(oracle_map, monkeypatch):
    vertices, triangles, labels = mesh = oracle_map.labeled_mesh()
    assert len(triangles) > 300 and len(np.unique(labels)) > 3  # the room's classes, not just unlabeled
    monkeypatch.setattr(oracle_map, "labeled_mesh", lambda: mesh)  # Open3D orders each extraction its own way
    soup, soup_labels = mesh_preview(oracle_map, len(triangles))
    np.testing.assert_array_equal(soup, vertices[triangles.reshape(-1)])
    np.testing.assert_array_equal(soup_labels, labels[triangles.reshape(-1)])
    few, few_labels = mesh_preview(oracle_map, 100)
    every = -(-len(triangles) // 100)
    assert len(few) <= 3 * 100 and len(few_labels) == len(few)
    np.testing.assert_array_equal(few, vertices[triangles[::every].reshape(-1)])
    np.testing.assert_array_equal(few_labels, labels[triangles[::every].reshape(-1)])
    empty, empty_labels = mesh_preview(SemanticTSDF(MapConfig()), 100)
    assert empty.shape == (0, 3) and empty_labels.shape == (0,)


def test_held_out_pose_renders_true_depth(oracle_map, room, frames):
    # Halfway between two integrated poses: catches errors that are self-consistent between integration and rendering.
    a, b = frames[10].pose, frames[11].pose
    pose = a.copy()
    pose[:3, 3] = (a[:3, 3] + b[:3, 3]) / 2
    truth, _ = room.render(DEFAULT_INTRINSICS, pose)
    assert depth_error(LabelRenderer(oracle_map).render(DEFAULT_INTRINSICS, pose).depth, truth) < VOXEL


def test_evidence_band_is_the_native_integrators_band(frames):
    """One frame: the voxels given class evidence are the voxels Open3D gave |tsdf| < 1 (same pixel association)."""
    tsdf = build(frames[:1])
    weight = tsdf.vbg.attribute("weight").numpy().reshape(-1)
    band = (weight > 0) & (np.abs(tsdf.vbg.attribute("tsdf").numpy().reshape(-1)) < 1.0)
    labelled = tsdf.voxel_labels() > 0
    assert band.sum() > 1000
    assert (band != labelled).sum() <= 0.002 * band.sum()


def test_a_narrower_label_band_labels_only_the_voxels_near_the_surface(frames):
    wide, narrow = build(frames[:1]), build(frames[:1], label_band_voxels=1.0)
    near = (np.abs(narrow.vbg.attribute("tsdf").numpy().reshape(-1)) < 1.0 / narrow.cfg.truncation_voxels)
    near &= narrow.vbg.attribute("weight").numpy().reshape(-1) > 0
    labelled = narrow.voxel_labels() > 0
    assert near.sum() > 500 and (near != labelled).sum() <= 0.01 * near.sum()
    assert labelled.sum() < 0.5 * (wide.voxel_labels() > 0).sum()
    with pytest.raises(ValueError, match="label_band_voxels"):
        MapConfig(label_band_voxels=5.0)


# ------------------------------------------------------------------ semantics


def test_oracle_labels_render_back(oracle_map, frames):
    assert render_miou(LabelRenderer(oracle_map), frames) >= 85.0


def test_random_label_noise_is_mostly_removed(frames):
    rng = np.random.default_rng(0)
    noisy, cm = [], ConfusionMatrix()
    for f in frames:
        lab = f.semantic_gt.copy()
        flip = rng.random(lab.shape) < 0.3
        lab[flip] = rng.integers(1, 41, int(flip.sum()))
        noisy.append(lab)
        cm.update(lab, f.semantic_gt)
    assert cm.miou() < 65.0
    assert render_miou(LabelRenderer(build(frames, noisy)), frames) >= 85.0


def test_update_rules_store_their_increments_and_agree_on_argmax(frames):
    rng = np.random.default_rng(1)
    labels = [np.where(rng.random(f.semantic_gt.shape) < 0.3, rng.integers(1, 41, f.semantic_gt.shape), f.semantic_gt) for f in frames[:12]]
    log_map = build(frames[:12], labels, update_rule="log_likelihood", evidence_dtype="float32", vote_weight="frame")
    count_map = build(frames[:12], labels, update_rule="count", evidence_dtype="float32", vote_weight="frame")
    p, c = 0.8, 40
    delta = np.log(p) - np.log((1 - p) / (c - 1))
    assert log_map.evidence_increment == pytest.approx(delta, rel=1e-6)
    assert count_map.evidence_increment == 1.0
    counts = count_map.evidence()
    assert counts.max() >= 2 and np.all(counts == np.round(counts))
    # Kimera's posterior adds log p to the observed class and log((1-p)/(C-1)) to the others;
    # for n observations of which k_j of class j: k_j log p + (n - k_j) log((1-p)/(C-1)) =
    # k_j * delta + const(voxel). The map stores k_j * delta.
    assert np.allclose(by_block_key(log_map, log_map.evidence()), by_block_key(count_map, counts) * delta, rtol=1e-5)
    np.testing.assert_array_equal(by_block_key(log_map, log_map.voxel_labels()), by_block_key(count_map, count_map.voxel_labels()))
    k = DEFAULT_INTRINSICS
    for f in frames[:12:4]:
        np.testing.assert_array_equal(LabelRenderer(log_map).render(k, f.pose).labels, LabelRenderer(count_map).render(k, f.pose).labels)


def test_cached_labels_are_the_evidence_argmax(frames):
    rng = np.random.default_rng(2)
    labels = [rng.integers(0, 41, f.semantic_gt.shape) for f in frames[:6]]
    tsdf = build(frames[:6], labels)
    ev = tsdf.evidence().astype(np.float32)
    cache = tsdf.voxel_labels()
    has = ev.max(1) > 0
    assert np.all(cache[~has] == 0)
    # Ties may resolve to any of the tied classes: check the cached class holds the maximum.
    assert np.all(ev[has, cache[has].astype(np.int64) - 1] == ev[has].max(1))


def _looking_at_a_wall(distance: float, x: float = 0.0) -> np.ndarray:
    """T_world_camera of a camera at (x, 0, 5 - distance) looking along +z at the wall z = 5."""
    pose = np.eye(4)
    pose[:3, 3] = (x, 0.0, 5.0 - distance)
    return pose


@pytest.mark.parametrize("vote_weight, wins", [("frame", 2), ("rays", 1)])
def test_vote_weight_frame_counts_views_and_rays_counts_pixels(vote_weight, wins):
    # A wall seen from 1 m as class 1 and from 4 m, twice, as class 2: two frames outvote one, but the near
    # frame's (5 / 1)^2 = 25 rays a voxel outweigh the far ones' 2 x (5 / 4)^2.
    k = DEFAULT_INTRINSICS
    tsdf = SemanticTSDF(MapConfig(vote_weight=vote_weight))
    for distance, x, label in ((1.0, 0.0, 1), (4.0, -0.1, 2), (4.0, 0.1, 2)):
        depth = np.full((k.height, k.width), distance, np.float32)
        assert tsdf.integrate(depth, k, _looking_at_a_wall(distance, x), np.full(depth.shape, label, np.uint8))
    labels = LabelRenderer(tsdf).render(k, _looking_at_a_wall(1.0)).labels
    assert np.mean(labels == wins) > 0.95
    with pytest.raises(ValueError, match="vote_weight"):
        MapConfig(vote_weight="pixels")


def test_ray_weighted_votes_stay_finite_in_float16():
    k = DEFAULT_INTRINSICS
    tsdf = SemanticTSDF(MapConfig(vote_weight="rays"))
    depth = np.full((k.height, k.width), 0.2, np.float32)  # nearer than depth_max / 10: the largest weight
    for i in range(20):
        tsdf.integrate(depth, k, _looking_at_a_wall(0.2, 0.001 * i), np.full(depth.shape, 1 + i % 2, np.uint8))
    ev = tsdf.evidence().astype(np.float32)
    assert np.isfinite(ev).all() and 0 < ev.max() <= 2 * 1024


def test_unlabeled_never_updates(frames):
    zeros = [np.zeros_like(f.semantic_gt) for f in frames[:3]]
    tsdf = build(frames[:3], zeros)
    assert not np.any(tsdf.evidence().astype(np.float32))
    out = LabelRenderer(tsdf).render(DEFAULT_INTRINSICS, frames[0].pose)
    assert np.all(out.labels == 0) and np.mean(out.depth > 0) > 0.9


def test_trilinear_vote_weights_classes():
    labels = np.array([[3, 3, 5, 5, 5, 0, 0, 0], [0] * 8, [7, 7, 7, 7, 7, 7, 7, 7]], np.uint8)
    weights = np.array([[0.4, 0.3, 0.1, 0.1, 0.05, 0.05, 0, 0], [0.5] * 8, [0.125] * 8], np.float32)
    np.testing.assert_array_equal(trilinear_vote(labels, weights), [3, 0, 7])


def test_trilinear_vote_matches_brute_force_histogram():
    rng = np.random.default_rng(3)
    n = 5000
    labels = np.where(rng.random((n, 8)) < 0.5, rng.integers(0, 4, (n, 8)), rng.integers(0, 41, (n, 8))).astype(np.uint8)
    weights = rng.random((n, 8)).astype(np.float32) * (rng.random((n, 8)) > 0.2)
    score = np.zeros((n, 41))
    np.add.at(score, (np.repeat(np.arange(n), 8), labels.ravel()), np.where(labels > 0, weights, 0).ravel())
    want = np.where(score[:, 1:].max(1) > 0, score[:, 1:].argmax(1) + 1, 0)
    np.testing.assert_array_equal(trilinear_vote(labels, weights), want)


def test_evidence_is_rescaled_before_float16_saturates(frames):
    tsdf = build(frames[:1], update_rule="count")
    for _ in range(1100):  # beyond the 1024 cap without integrating 1100 frames
        voxel = np.flatnonzero(tsdf.voxel_labels())[:50]
        tsdf._add_evidence(voxel, tsdf.voxel_labels()[voxel].astype(np.int64) - 1)
    assert np.isfinite(tsdf.evidence().astype(np.float32)).all()
    assert tsdf.evidence().astype(np.float32).max() <= 1025


# ------------------------------------------------------------------ memory


def test_memory_budget_exhaustion_raises_one_line_error(frames):
    tsdf = SemanticTSDF(MapConfig(memory_budget_mb=8.0, initial_memory_mb=1.0))
    with pytest.raises(MapMemoryError) as err:
        for f in frames:
            before = (tsdf.num_blocks, tsdf.frames_integrated)
            tsdf.integrate_frame(f, f.semantic_gt)
    message = str(err.value)
    assert "\n" not in message and "memory_budget_mb=8" in message and "blocks" in message
    assert isinstance(err.value, RuntimeError)
    # The failing frame left the map as it was, and the map stays usable.
    assert (tsdf.num_blocks, tsdf.frames_integrated) == before and tsdf.frames_integrated >= 1
    assert tsdf.capacity_blocks <= tsdf.max_blocks and tsdf.memory_bytes <= 8 * 2**20
    assert LabelRenderer(tsdf).render(DEFAULT_INTRINSICS, frames[0].pose).labels.any()


def assert_same_renders(a: SemanticTSDF, b: SemanticTSDF, frames) -> None:
    """Y^MC labels and depth of the two maps are identical at every frame's pose."""
    ra, rb = LabelRenderer(a), LabelRenderer(b)
    for f in frames:
        x, y = ra.render(f.intrinsics, f.pose), rb.render(f.intrinsics, f.pose)
        np.testing.assert_array_equal(x.labels, y.labels)
        np.testing.assert_array_equal(x.depth, y.depth)


def test_map_grows_beyond_initial_block_count(frames, oracle_map):
    small = build(frames, initial_memory_mb=1.0)
    assert small.capacity_blocks > SemanticTSDF(MapConfig(initial_memory_mb=1.0)).capacity_blocks
    assert small.num_blocks == oracle_map.num_blocks
    assert_same_renders(small, oracle_map, frames[::10])


def test_memory_accounting(oracle_map):
    cfg = oracle_map.cfg
    per_voxel = 4 + 4 + 2 * cfg.num_classes + 1
    assert oracle_map.bytes_per_block >= cfg.block_resolution**3 * per_voxel
    assert oracle_map.memory_bytes == oracle_map.capacity_blocks * oracle_map.bytes_per_block
    assert oracle_map.max_blocks * oracle_map.bytes_per_block <= cfg.memory_budget_mb * 2**20


def test_range_fragment_buffer_is_resized_by_moving_to_a_fresh_grid(frames, oracle_map, monkeypatch):
    # A tiny reservation forces the "map outgrew the ray-cast buffer" path on the first renders.
    import uda_ros.mapping.semantic_tsdf as st

    reference = [LabelRenderer(oracle_map).render(f.intrinsics, f.pose) for f in frames[::10]]
    monkeypatch.setattr(st, "MIN_RANGE_FRAGMENTS", 1)
    tsdf = build(frames)
    renderer = LabelRenderer(tsdf)
    tsdf.ensure_range_fragments(1)
    generation = tsdf.grid_generation
    for f, want in zip(frames[::10], reference, strict=True):
        got = renderer.render(f.intrinsics, f.pose)
        np.testing.assert_array_equal(got.labels, want.labels)
        np.testing.assert_array_equal(got.depth, want.depth)
    assert tsdf.grid_generation > generation


# ------------------------------------------------------------------ snapshots


def test_save_load_round_trip(tmp_path, oracle_map, frames):
    path = oracle_map.save(tmp_path / "map.npz")
    loaded = SemanticTSDF.load(path)
    assert loaded.cfg == oracle_map.cfg and loaded.num_blocks == oracle_map.num_blocks
    assert loaded.frames_integrated == oracle_map.frames_integrated
    assert_same_renders(oracle_map, loaded, frames[::10])
    # The loaded map keeps integrating.
    assert loaded.integrate_frame(frames[0], frames[0].semantic_gt)


def test_truncated_or_foreign_snapshot_gives_clear_error(tmp_path, oracle_map):
    data = oracle_map.save(tmp_path / "map.npz").read_bytes()
    for name, content in [("truncated.npz", data[: len(data) // 2]), ("tiny.npz", data[:10]), ("junk.npz", b"not a map")]:
        (tmp_path / name).write_bytes(content)
        with pytest.raises(InputError, match="not a complete semantic map snapshot") as err:
            SemanticTSDF.load(tmp_path / name)
        assert "\n" not in str(err.value)
    with pytest.raises(InputError, match="not found"):
        SemanticTSDF.load(tmp_path / "missing.npz")
    np.savez(tmp_path / "foreign.npz", x=np.zeros(3))
    with pytest.raises(InputError, match="not a complete semantic map snapshot"):
        SemanticTSDF.load(tmp_path / "foreign.npz")


def test_snapshot_with_wrong_array_shapes_is_rejected(tmp_path, oracle_map):
    with np.load(oracle_map.save(tmp_path / "map.npz")) as data:
        arrays = dict(data)
    arrays["evidence"] = arrays["evidence"][:, :, :, :, :20]
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(InputError, match="array evidence"):
        SemanticTSDF.load(tmp_path / "bad.npz")


def test_save_is_atomic_and_leaves_no_partial_files(tmp_path, oracle_map):
    oracle_map.save(tmp_path / "map.npz")
    oracle_map.save(tmp_path / "map.npz")  # overwrite
    assert sorted(p.name for p in tmp_path.iterdir()) == ["map.npz"]


def test_empty_map_round_trip(tmp_path):
    loaded = SemanticTSDF.load(SemanticTSDF().save(tmp_path / "empty.npz"))
    assert loaded.num_blocks == 0


# ------------------------------------------------------------------ invalid input


@pytest.mark.parametrize(
    "pose",
    [None, np.full((4, 4), np.nan), np.diag([1.0, 1.0, 1.0, np.inf]), np.diag([2.0, 1.0, 1.0, 1.0]), np.eye(3)],
    ids=["none", "nan", "inf", "not-rigid", "3x3"],
)
def test_frames_without_a_valid_pose_are_not_integrated(frames, pose):
    tsdf = SemanticTSDF()
    f = frames[0]
    assert tsdf.integrate(f.depth, f.intrinsics, pose, f.semantic_gt) is False
    assert tsdf.num_blocks == 0 and tsdf.frames_integrated == 0


def test_nan_and_inf_depth_are_no_measurement(frames):
    f = frames[3]
    corrupt = f.depth.copy()
    corrupt[:60] = np.nan
    corrupt[60:100, :100] = np.inf
    corrupt[100:120] = -1.0
    cleaned = corrupt.copy()
    cleaned[~np.isfinite(cleaned) | (cleaned < 0)] = 0.0
    a, b = SemanticTSDF(), SemanticTSDF()
    assert a.integrate(corrupt, f.intrinsics, f.pose, f.semantic_gt)
    assert b.integrate(cleaned, f.intrinsics, f.pose, f.semantic_gt)
    ra = LabelRenderer(a).render(f.intrinsics, f.pose)
    rb = LabelRenderer(b).render(f.intrinsics, f.pose)
    np.testing.assert_array_equal(ra.labels, rb.labels)
    np.testing.assert_array_equal(ra.depth, rb.depth)


def test_all_zero_or_out_of_range_depth_integrates_nothing(frames):
    f = frames[0]
    tsdf = SemanticTSDF()
    assert tsdf.integrate(np.zeros_like(f.depth), f.intrinsics, f.pose, f.semantic_gt) is False
    assert tsdf.integrate(np.full_like(f.depth, 50.0), f.intrinsics, f.pose, f.semantic_gt) is False
    assert tsdf.integrate(np.full_like(f.depth, np.nan), f.intrinsics, f.pose, None) is False
    assert tsdf.num_blocks == 0


def test_geometry_only_frames_integrate_without_labels(frames):
    tsdf = SemanticTSDF()
    assert tsdf.integrate_frame(frames[0], None)
    assert tsdf.num_blocks > 0 and not np.any(tsdf.voxel_labels())


def test_mismatched_shapes_are_rejected(frames):
    f = frames[0]
    with pytest.raises(ValueError, match="labels"):
        SemanticTSDF().integrate(f.depth, f.intrinsics, f.pose, f.semantic_gt[:, :10])
    with pytest.raises(ValueError, match="depth"):
        SemanticTSDF().integrate(f.depth[:10], f.intrinsics, f.pose, None)


@pytest.mark.parametrize("renderer_cls", [LabelRenderer, ReferenceRenderer])
def test_empty_map_and_invalid_pose_render_zeros(renderer_cls, oracle_map, frames):
    for tsdf, pose in [(SemanticTSDF(), frames[0].pose), (oracle_map, None), (oracle_map, np.full((4, 4), np.nan))]:
        out = renderer_cls(tsdf).render(DEFAULT_INTRINSICS, pose)
        assert out.labels.shape == (240, 320) and out.labels.dtype == np.uint8 and not out.labels.any()
        assert out.depth.shape == (240, 320) and out.depth.dtype == np.float32 and not out.depth.any()


def test_config_validation():
    with pytest.raises(ValueError, match="block_resolution"):
        MapConfig(block_resolution=5)
    with pytest.raises(ValueError, match="label_confidence"):
        MapConfig(label_confidence=1.0)
    assert dataclasses.replace(MapConfig(), voxel_size=0.03).sdf_trunc == pytest.approx(0.12)


# ------------------------------------------------------------------ reference renderer


def test_reference_renderer_fills_from_every_4th_pixel(oracle_map, frames):
    ref = ReferenceRenderer(oracle_map)
    out = ref.render(DEFAULT_INTRINSICS, frames[5].pose)
    rows = np.minimum((np.arange(240) + 2) // 4, 59) * 4
    cols = np.minimum((np.arange(320) + 2) // 4, 79) * 4
    np.testing.assert_array_equal(out.labels, out.labels[np.ix_(rows, cols)])
    assert depth_error(out.depth, frames[5].depth) < VOXEL
    assert render_miou(ref, frames[::4]) >= 70.0


def test_reference_renderer_rebuilds_after_new_frames(frames):
    tsdf = build(frames[:1])
    ref = ReferenceRenderer(tsdf)
    first = ref.render(DEFAULT_INTRINSICS, frames[20].pose)
    for f in frames[1:25]:
        tsdf.integrate_frame(f, f.semantic_gt)
    second = ref.render(DEFAULT_INTRINSICS, frames[20].pose)
    assert (second.depth > 0).mean() > (first.depth > 0).mean()


# ------------------------------------------------------------------ Y^MC fill


@pytest.fixture(scope="module")
def partial_map(frames) -> SemanticTSDF:
    """A map of the first 6 frames: later views see its edge, so Y^MC has holes to fill. Votes by frame, the
    map that test_fill_none_is_the_unfilled_renderer_exactly's digest was taken of."""
    return build(frames[:6], vote_weight="frame")


def test_fill_none_is_the_unfilled_renderer_exactly(partial_map, frames):
    # Digest of the labels that the renderer gave before the fill existed (commit 1107441), on the same views.
    digest = hashlib.sha256()
    for f in frames[::4]:
        digest.update(LabelRenderer(partial_map, RenderConfig(fill="none")).render(f.intrinsics, f.pose).labels.tobytes())
    assert digest.hexdigest() == "bd05ce817eda112dfe5e0ec736693f8b1e498402348a13a7d33ea36083fb10e2"


def test_fill_nearest_labels_every_pixel_from_its_nearest_hit(partial_map, frames):
    holes_seen = 0
    for f in frames[::4]:
        plain = LabelRenderer(partial_map, RenderConfig(fill="none")).render(f.intrinsics, f.pose)
        dense = LabelRenderer(partial_map).render(f.intrinsics, f.pose)
        np.testing.assert_array_equal(dense.hit, plain.labels > 0)
        np.testing.assert_array_equal(plain.hit, dense.hit)
        if not dense.hit.any():
            assert not dense.labels.any()  # nothing in view: nothing to fill from
            continue
        np.testing.assert_array_equal(dense.labels[dense.hit], plain.labels[dense.hit])
        assert dense.labels.all()
        holes = ~dense.hit
        holes_seen += int(holes.sum())
        # Each filled pixel took the label of a hit whose distance is within a chamfer step of the nearest hit's.
        dist, (iy, ix) = ndimage.distance_transform_edt(holes, return_indices=True)
        same = dense.labels[holes] == plain.labels[iy[holes], ix[holes]]
        assert same.mean() > 0.95  # the rest lie where two classes' hits are about equally near
        ys, xs = np.nonzero(holes & (dense.labels != plain.labels[iy, ix]))
        for y, x in zip(ys[::20], xs[::20], strict=True):
            cand = np.argwhere(dense.hit & (plain.labels == dense.labels[y, x]))
            assert np.min(np.hypot(cand[:, 0] - y, cand[:, 1] - x)) <= dist[y, x] * 1.09 + 1.0
    assert holes_seen > 10_000


def test_fill_nearest_raises_oracle_render_miou_over_holes(partial_map, frames):
    views = frames[8:24:4]
    plain = render_miou(LabelRenderer(partial_map, RenderConfig(fill="none")), views)
    assert render_miou(LabelRenderer(partial_map), views) > plain


@pytest.mark.timeout(60)
def test_range_map_cells_tile_the_image_so_small_images_render(oracle_map, frames):
    assert [range_map_down_factor(*wh) for wh in ((320, 240), (640, 480), (80, 60), (112, 84), (81, 61))] == [8, 8, 4, 4, 1]
    # With factor 8 the rows past the last whole range-map cell were marched through uninitialised memory:
    # this render hung in Open3D's ray_cast (pytest-timeout turns a hang into a failure).
    k = frames[0].intrinsics
    s = 112 / k.width
    small = CameraIntrinsics(112, 84, k.fx * s, k.fy * s, k.cx * s, k.cy * s)
    out = LabelRenderer(oracle_map).render(small, frames[0].pose)
    assert out.hit.mean() > 0.5
