"""Instance-aware refinement: prompts, mask voting/ordering, disjointness, geometric and oracle segmenters."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from uda_ros.errors import InputError
from uda_ros.eval.metrics import miou
from uda_ros.frames import CameraIntrinsics
from uda_ros.refine.prompts import Prompts, grid_prompts, informed_prompts
from uda_ros.refine.refine import RefineConfig, disjoint_masks, refine_grid, refine_informed, refine_labels
from uda_ros.refine.segmenters import make_segmenter

INTRINSICS = CameraIntrinsics(320, 240, 288.0, 288.0, 159.5, 119.5)
WALL, FLOOR, CABINET, TABLE, PICTURE = 1, 2, 3, 7, 11
PLAIN = RefineConfig(min_majority=0.0, min_labelled=0.0)  # the paper's rule, no confidence filter


def box_scene(depth_noise: bool = True, seed: int = 0, intr: CameraIntrinsics = INTRINSICS):
    """Ray-cast RGB-D frame: a wall with a picture on it, a floor, two boxes standing on the floor.

    The camera stands 1.4 m above the floor, looking 20 degrees down at the wall 3.5 m ahead.
    Returns rgb, depth (m), semantic GT, instance GT (wall 1, floor 2, box A 3, box B 4, picture 5).
    Depth noise follows the Kinect model std = 1.2 mm + 1.9 mm * (z - 0.4)^2; shading is Lambertian.
    """
    rng = np.random.default_rng(seed)
    h, w = intr.height, intr.width
    uu, vv = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    ray_cam = np.stack([(uu - intr.cx) / intr.fx, (vv - intr.cy) / intr.fy, np.ones_like(uu)], -1)
    tilt = np.deg2rad(20.0)  # world axes = an untilted camera's (y down); depth = ray parameter t
    rot = np.array([[1, 0, 0], [0, np.cos(tilt), np.sin(tilt)], [0, -np.sin(tilt), np.cos(tilt)]])
    ray = ray_cam @ rot.T
    t = np.full((h, w), np.inf)
    sem = np.zeros((h, w), np.uint8)
    inst = np.zeros((h, w), np.uint16)
    normal = np.zeros((h, w, 3))
    albedo = np.zeros((h, w, 3))

    def put(tt, cls, iid, nrm, colour):
        nearer = tt < t
        t[nearer], sem[nearer], inst[nearer] = tt[nearer], cls, iid
        normal[nearer] = nrm[nearer] if np.ndim(nrm) == 3 else nrm
        albedo[nearer] = colour

    def plane(axis, offset):
        with np.errstate(divide="ignore", invalid="ignore"):
            tt = offset / ray[..., axis]
        return np.where(tt > 0, tt, np.inf)

    put(plane(2, 3.5), WALL, 1, (0.0, 0.0, -1.0), (200, 190, 170))
    tp = plane(2, 3.495)
    x, y = ray[..., 0] * tp, ray[..., 1] * tp
    tp[~((x > -0.3) & (x < 0.5) & (y > 0.0) & (y < 0.6))] = np.inf
    put(tp, PICTURE, 5, (0.0, 0.0, -1.0), (60, 90, 160))
    put(plane(1, 1.4), FLOOR, 2, (0.0, -1.0, 0.0), (120, 100, 80))
    boxes = [((-1.1, 0.6, 2.0), (-0.3, 1.4, 2.6), CABINET, 3, (150, 60, 50)),
             ((0.2, 0.5, 2.4), (0.9, 1.4, 3.0), TABLE, 4, (70, 140, 70))]
    rows, cols = np.arange(h)[:, None], np.arange(w)[None, :]
    for lo, hi, cls, iid, colour in boxes:
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = np.asarray(lo) / ray, np.asarray(hi) / ray
        tmin = np.minimum(t1, t2)
        t_in, t_out = tmin.max(-1), np.maximum(t1, t2).min(-1)
        axis = tmin.argmax(-1)
        nrm = np.zeros((h, w, 3))
        nrm[rows, cols, axis] = -np.sign(ray[rows, cols, axis])
        put(np.where((t_in <= t_out) & (t_in > 0), t_in, np.inf), cls, iid, nrm, colour)
    light = np.array([0.3, -1.0, -0.5]) / np.linalg.norm([0.3, -1.0, -0.5])
    shade = 0.55 + 0.45 * np.clip(-(normal @ light), 0.0, 1.0)
    rgb = np.clip(albedo * shade[..., None] + rng.normal(0.0, 3.0, albedo.shape), 0, 255).astype(np.uint8)
    depth = t.astype(np.float32)
    if depth_noise:
        depth += (rng.normal(0.0, 1.0, t.shape) * (0.0012 + 0.0019 * (t - 0.4) ** 2)).astype(np.float32)
    return rgb, depth, sem, inst


def bleed(sem: np.ndarray, px: int = 4) -> np.ndarray:
    """Y^MC-like corruption: every object's border band takes the class of whatever lies next to it."""
    out = sem.copy()
    for cls in (CABINET, TABLE, PICTURE):
        obj = sem == cls
        band = obj & ~ndimage.binary_erosion(obj, iterations=px)
        _, (iv, iu) = ndimage.distance_transform_edt(obj, return_indices=True)  # nearest non-object pixel
        out[band] = sem[iv[band], iu[band]]
    return out


# ---------------------------------------------------------------------------------------------- prompts


def test_grid_prompts_every_d_pixels_from_half_d():
    p = grid_prompts(100, 70, spacing=32)
    assert p.boxes is None
    assert sorted(map(tuple, p.points.tolist())) == sorted((u, v) for u in (16, 48) for v in (16, 48, 80))
    q = grid_prompts(240, 320, spacing=10)
    assert len(q) == 24 * 32
    assert q.points[:, 0].min() == 5 and q.points[:, 0].max() == 315


def test_informed_prompts_keep_components_above_the_area_threshold():
    y = np.zeros((100, 100), np.uint8)
    y[10:16, 10:20] = 3  # 60 px
    y[40:44, 40:45] = 5  # 20 px
    y[70:78, 10:18] = 3  # 64 px, a second component of class 3
    y[78:80, 18:20] = 3  # touches the previous one only diagonally: 8-connectivity joins it
    p = informed_prompts(y, min_area_frac=0.005)  # 50 px
    assert len(p) == 2
    assert sorted(p.classes.tolist()) == [3, 3]
    boxes = sorted(map(tuple, p.boxes.tolist()))
    assert boxes == [(10, 10, 19, 15), (10, 70, 19, 79)]
    for pt, cid in zip(p.points, p.component_ids, strict=True):
        u, v = np.rint(pt).astype(int)
        assert p.components[v, u] == cid
    # Components under the threshold are absent from the component image.
    assert not p.components[40:44, 40:45].any()
    assert len(informed_prompts(y, min_area_frac=0.001)) == 3


@pytest.mark.parametrize("shape", ["ring", "u"])
def test_informed_point_lies_inside_a_component_whose_centroid_does_not(shape):
    y = np.zeros((80, 80), np.uint8)
    vv, uu = np.mgrid[:80, :80]
    if shape == "ring":
        r = np.hypot(vv - 40, uu - 40)
        y[(r > 15) & (r < 25)] = 4
    else:
        y[10:70, 10:22] = 4
        y[10:70, 58:70] = 4
        y[58:70, 10:70] = 4
    p = informed_prompts(y, min_area_frac=0.001)
    assert len(p) == 1
    centroid = (uu[y == 4].mean(), vv[y == 4].mean())
    assert y[int(round(centroid[1])), int(round(centroid[0]))] == 0  # the case under test
    u, v = np.rint(p.points[0]).astype(int)
    assert y[v, u] == 4
    inner = ndimage.distance_transform_edt(y == 4)
    assert inner[v, u] >= 0.5 * inner.max()  # well inside, not on the rim


def test_informed_prompts_of_an_empty_label_image():
    p = informed_prompts(np.zeros((20, 30), np.uint8))
    assert len(p) == 0 and p.boxes.shape == (0, 4)


# ------------------------------------------------------------------------------------- voting and order


def test_large_masks_are_painted_first_and_small_ones_survive():
    y = np.ones((40, 40), np.uint8)
    y[:, 30:] = 2  # the whole image votes 1
    y[5:10, 32:37] = 6  # a small object of class 6 inside the class-2 strip
    big = np.ones((40, 40), bool)
    small = np.zeros((40, 40), bool)
    small[4:11, 31:38] = True  # slightly larger than the object: majority 6 (25 of 49 px)
    out = refine_labels(y, np.stack([small, big]), order="area_desc")
    assert (out[small] == 6).all() and (out[~small] == 1).all()
    given = refine_labels(y, np.stack([small, big]), order="given")  # the big mask wins when applied last
    assert (given == 1).all()


def test_majority_ignores_unlabelled_pixels_and_empty_votes_change_nothing():
    y = np.zeros((20, 20), np.uint8)
    y[0, :3] = 5  # a mask that is mostly unlabelled takes 5
    y[10:, 10:] = 8
    m1 = np.zeros((20, 20), bool)
    m1[:8, :8] = True
    m2 = np.zeros((20, 20), bool)
    m2[12:18, 0:6] = True  # only class-0 pixels: no vote
    out = refine_labels(y, np.stack([m1, m2]))
    assert (out[m1] == 5).all()
    assert (out[m2] == 0).all()
    assert (out[10:, 10:] == 8).all()


def test_confidence_filter_skips_split_and_mostly_unlabelled_masks():
    y = np.zeros((10, 10), np.uint8)
    y[:, :6] = 1
    y[:, 6:] = 2
    m = np.ones((1, 10, 10), bool)
    assert (refine_labels(y, m) == 1).all()
    assert np.array_equal(refine_labels(y, m, min_majority=0.7), y)
    assert (refine_labels(y, m, min_majority=0.6) == 1).all()
    holey = y.copy()
    holey[:7] = 0  # 30 of 100 pixels labelled
    assert (refine_labels(holey, m, min_labelled=0.25) == 1).all()
    assert np.array_equal(refine_labels(holey, m, min_labelled=0.35), holey)


def test_disjoint_masks_prefer_the_prompts_own_component_then_the_smaller_mask():
    comp = np.zeros((10, 10), np.int32)
    comp[:, :5] = 1
    comp[:, 5:8] = 2  # columns 8, 9 belong to no prompt's component
    a = np.zeros((10, 10), bool)
    a[:, :7] = True  # prompt 0's mask leaks into component 2
    b = np.zeros((10, 10), bool)
    b[:, 3:] = True  # prompt 1's mask leaks into component 1
    c = np.zeros((10, 10), bool)
    c[8:, 8:] = True  # a small third mask (its component, 3, is not in the image)
    p = Prompts(points=np.zeros((3, 2)), boxes=np.zeros((3, 4)), component_ids=np.array([1, 2, 3]), components=comp)
    d = disjoint_masks(np.stack([a, b, c]), p)
    assert (d.sum(axis=0) <= 1).all()
    assert np.array_equal(d.any(axis=0), a | b | c)
    assert np.array_equal(d[0], comp == 1)
    assert np.array_equal(d[2], c)  # outside the own components the smaller mask wins
    assert np.array_equal(d[1], b & ~d[0] & ~c)


# ------------------------------------------------------------------------------------------- segmenters


@pytest.fixture(scope="module")
def scene():
    return box_scene()


def test_geometric_point_on_a_box_covers_the_box_and_not_the_wall(scene):
    rgb, depth, sem, inst = scene
    seg = make_segmenter("geometric")
    box_a = inst == 3
    v, u = np.unravel_index(np.argmax(ndimage.distance_transform_edt(box_a)), box_a.shape)  # front face
    m = seg.segment(rgb, Prompts(points=np.array([[u, v]], float)), depth=depth, intrinsics=INTRINSICS)[0]
    assert m.shape == sem.shape and m.dtype == bool
    assert (m & box_a).sum() >= 0.98 * m.sum()  # does not leak
    assert m.sum() >= 0.4 * box_a.sum()  # at least the face it was pointed at
    assert not (m & (inst == 1)).any()


def test_geometric_box_prompt_covers_the_whole_instance(scene):
    rgb, depth, sem, inst = scene
    seg = make_segmenter("geometric")
    prompts = informed_prompts(inst.astype(np.uint8), 0.001)  # instance ids as labels: one prompt each
    masks = seg.segment(rgb, prompts, depth=depth, intrinsics=INTRINSICS)
    assert masks.shape == (len(prompts),) + sem.shape
    for cid, mask in zip(prompts.classes, masks, strict=True):
        truth = inst == cid
        precision = (mask & truth).sum() / max(mask.sum(), 1)
        recall = (mask & truth).sum() / truth.sum()
        assert precision >= 0.97, (cid, precision)
        if cid in (3, 4, 5):  # the boxes (several faces) and the picture (colour edges only)
            assert recall >= 0.9, (cid, recall)


def test_geometric_keeps_a_striped_rug_whole_whose_light_stripes_match_the_floor(scene):
    rgb, depth, sem, inst = scene
    rug = np.zeros(sem.shape, bool)
    rug[205:236, 100:220] = True  # on the floor, nearer than both boxes; flat, so no depth edge
    assert (sem[rug] == FLOOR).all()
    striped = rgb.copy()
    dark = rug & ((np.arange(sem.shape[1]) // 5) % 2 == 0)[None, :]  # 5 px dark, 5 px floor-coloured
    striped[dark] = (10, 20, 35)
    point = Prompts(points=np.array([[158.0, 220.0]]))  # on a floor-coloured stripe
    assert rug[220, 158] and not dark[220, 158]

    def mask(**cfg):
        return make_segmenter("geometric", **cfg).segment(striped, point, depth=depth, intrinsics=INTRINSICS)[0]

    m = mask()
    assert (m & rug).sum() >= 0.8 * rug.sum()
    assert (m & ~rug).sum() <= 0.2 * m.sum()  # the density window blurs the rug's outline by a few px
    without = mask(texture_window=0)  # colour edges only: the light stripe is grown into the floor
    assert (without & ~rug).sum() >= 0.5 * without.sum()


def test_geometric_caches_the_oversegmentation_per_image(scene):
    rgb, depth, _, _ = scene
    seg = make_segmenter("geometric")
    a = seg.regions(rgb, depth, INTRINSICS)
    assert seg.regions(rgb, depth, INTRINSICS) is a
    assert seg.regions(rgb, depth * 1.01, INTRINSICS) is not a


def test_geometric_without_depth_still_answers_every_prompt(scene):
    rgb = scene[0]
    seg = make_segmenter("geometric")
    masks = seg.segment(rgb, grid_prompts(240, 320, 64))
    assert masks.shape == (20, 240, 320)
    assert masks.any(axis=(1, 2)).all()


def test_oracle_points_and_boxes(scene):
    _, _, _, inst = scene
    seg = make_segmenter("oracle")
    v, u = np.argwhere(inst == 4)[0]
    m = seg.segment(None, Prompts(points=np.array([[u, v]], float)), instance_gt=inst)
    assert np.array_equal(m[0], inst == 4)
    holey = inst.copy()
    holey[100:140, 20:60] = 0  # the point lands on "no instance": the box decides
    box = np.array([[20, 100, 100, 239]], float)
    m = seg.segment(None, Prompts(points=np.array([[40.0, 120.0]]), boxes=box), instance_gt=holey)
    counts = np.bincount(holey[100:240, 20:101].ravel())
    counts[0] = 0
    assert np.array_equal(m[0], holey == counts.argmax())
    with pytest.raises(InputError, match="instance ground truth"):
        seg.segment(None, Prompts(points=np.array([[1.0, 1.0]])))


def test_make_segmenter_rejects_bad_names_and_missing_checkpoints(tmp_path):
    with pytest.raises(InputError, match="unknown segmenter"):
        make_segmenter("deeplab")
    with pytest.raises(InputError, match="sam-checkpoint"):
        make_segmenter("sam")
    with pytest.raises(InputError, match="not found"):
        make_segmenter("sam", checkpoint=tmp_path / "sam2_t.pt")


# ------------------------------------------------------------------------------------------- refinement


def test_oracle_masks_repair_a_corrupted_y_mc(scene):
    rgb, depth, sem, inst = scene
    y_mc = sem.copy()
    box_a = np.argwhere(inst == 3)
    part = box_a[box_a[:, 1] < np.percentile(box_a[:, 1], 35)]  # the left 35% of box A
    y_mc[part[:, 0], part[:, 1]] = WALL
    y_mc[200:, :40] = 0  # a hole in the map
    seg = make_segmenter("oracle")
    for fn in (refine_grid, refine_informed):
        y_ir = fn(rgb, y_mc, seg, PLAIN, instance_gt=inst)
        assert (y_ir[inst == 3] == CABINET).all(), fn.__name__
        assert miou([y_ir], [sem]) > miou([y_mc], [sem]) + 5
    y_ir = refine_grid(rgb, y_mc, seg, PLAIN, instance_gt=inst)
    assert (y_ir[200:, :40] == sem[200:, :40]).mean() > 0.9  # the hole takes its instances' class
    # The default confidence filter leaves a 65 : 35 split instance alone.
    y_ir = refine_grid(rgb, y_mc, seg, RefineConfig(min_majority=0.8), instance_gt=inst)
    assert np.array_equal(y_ir[inst == 3], y_mc[inst == 3])


@pytest.mark.parametrize("strategy", ["grid", "informed"])
def test_geometric_masks_repair_boundary_bleeding(scene, strategy):
    rgb, depth, sem, inst = scene
    y_mc = bleed(sem)
    fn = refine_grid if strategy == "grid" else refine_informed
    y_ir = fn(rgb, y_mc, make_segmenter("geometric"), RefineConfig(), depth=depth, intrinsics=INTRINSICS)
    assert y_ir.dtype == y_mc.dtype and y_ir.shape == y_mc.shape
    before, after = miou([y_mc], [sem]), miou([y_ir], [sem])
    assert after > before + 3, (before, after)
