"""Tests of the procedural ScanNet-like simulator (uda_ros.sim) and `uda-ros sim`."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections import Counter

import numpy as np
import pytest

from uda_ros.constants import NYU40_ID
from uda_ros.errors import InputError
from uda_ros.sim import seeds
from uda_ros.sim.config import SIM_VERSION, SimConfig
from uda_ros.sim.generate import PROVENANCE_FILE, build_scene, iter_frames, true_poses, write_sim_bag
from uda_ros.sim.rooms import ROOM_TYPES, room_type_of
from uda_ros.sim.sensor import depth_measurement

SMALL = {"width": 160, "height": 120}


def _digest(frames) -> str:
    h = hashlib.sha256()
    for f in frames:
        for a in (f.rgb, f.depth, f.semantic_gt, f.instance_gt):
            h.update(np.ascontiguousarray(a).tobytes())
        h.update(b"none" if f.pose is None else f.pose.tobytes())
        h.update(str(f.stamp_ns).encode())
    return h.hexdigest()


@pytest.fixture(scope="module")
def target_frames():
    return list(iter_frames(SimConfig(domain="target", seed=1, frames=6, **SMALL)))


def _spread_views(cfg: SimConfig, every: int = 25):
    """Renderer outputs at poses spread over a whole 300-frame walk (cheap: no sensor models)."""
    scene = build_scene(cfg)
    return scene, [scene.renderer.render(T) for T in true_poses(cfg)[::every]]


def test_same_config_gives_identical_frames(target_frames):
    again = list(iter_frames(SimConfig(domain="target", seed=1, frames=6, **SMALL)))
    assert _digest(again) == _digest(target_frames)
    other = list(iter_frames(SimConfig(domain="target", seed=2, frames=6, **SMALL)))
    assert _digest(other) != _digest(target_frames)


# What a tiny scan (3 frames, 64x48) of each room type in each domain shows: a change to scene generation
# shows here first; when it is meant, bump SIM_VERSION (stale bags are then rewritten) and replace these.
# Not byte digests: ray casting (Embree) and numpy's vectorised maths differ in the last bits between CPUs
# (AVX2 against AVX-512), which moves a few edge pixels and the rounding of a few colours.
_PINNED_SCANS = {
    ("bedroom", "source"): {"labels": {"1": 3697, "2": 3583, "9": 985, "19": 110, "32": 37, "38": 804}, "instances": 7, "rgb": [133.22, 107.94, 88.52], "depth": 1.9149, "t": [3.1058, 1.9795, 1.586]},
    ("bedroom", "target"): {"labels": {"1": 3793, "2": 3549, "9": 985, "32": 85, "38": 804}, "instances": 6, "rgb": [88.77, 81.74, 79.86], "depth": 1.9133, "t": [3.1058, 1.9795, 1.586]},
    ("living_room", "source"): {"labels": {"1": 712, "2": 3586, "3": 2121, "8": 1221, "25": 1576}, "instances": 6, "rgb": [117.27, 83.02, 47.0], "depth": 1.8587, "t": [1.3269, 1.8959, 1.4231]},
    ("living_room", "target"): {"labels": {"1": 3093, "2": 4054, "8": 1221, "10": 208, "23": 555, "29": 85}, "instances": 48, "rgb": [85.23, 71.67, 64.52], "depth": 1.9674, "t": [1.3269, 1.8959, 1.4231]},
    ("kitchen", "source"): {"labels": {"1": 3756, "2": 1835, "3": 1342, "9": 751, "12": 627, "16": 813, "40": 92}, "instances": 9, "rgb": [116.63, 105.21, 86.83], "depth": 1.6268, "t": [3.2037, 2.3432, 1.4996]},
    ("kitchen", "target"): {"labels": {"1": 3858, "2": 1835, "3": 1185, "9": 751, "12": 682, "16": 813, "40": 92}, "instances": 9, "rgb": [88.08, 89.03, 79.29], "depth": 1.6348, "t": [3.2037, 2.3432, 1.4996]},
    ("bathroom", "source"): {"labels": {"1": 7570, "2": 1443, "39": 203}, "instances": 4, "rgb": [127.28, 115.04, 99.6], "depth": 1.4521, "t": [1.3447, 1.1699, 1.3489]},
    ("bathroom", "target"): {"labels": {"1": 6987, "2": 1407, "3": 457, "12": 365}, "instances": 5, "rgb": [86.0, 83.62, 83.87], "depth": 1.4361, "t": [1.3447, 1.1699, 1.3489]},
    ("office", "source"): {"labels": {"1": 3667, "5": 404, "9": 5136, "14": 9}, "instances": 4, "rgb": [108.51, 112.72, 118.96], "depth": 1.4942, "t": [3.3358, 2.2906, 1.5675]},
    ("office", "target"): {"labels": {"1": 3840, "5": 210, "9": 5136, "14": 30}, "instances": 4, "rgb": [83.53, 83.4, 82.04], "depth": 1.5206, "t": [3.3358, 2.2906, 1.5675]},
}


def _scan_summary(frames) -> dict:
    hist = np.zeros(41, np.int64)
    for f in frames:
        hist += np.bincount(f.semantic_gt.ravel(), minlength=41)
    return {"labels": {str(c): int(n) for c, n in enumerate(hist) if n},
            "instances": len(np.unique(np.concatenate([f.instance_gt.ravel() for f in frames]))),
            "rgb": [float(np.mean([f.rgb[..., c].mean() for f in frames])) for c in range(3)],
            "depth": float(np.mean([f.depth[f.depth > 0].mean() for f in frames])), "t": frames[-1].pose[:3, 3]}


@pytest.mark.parametrize("room_type, domain", list(_PINNED_SCANS))
def test_scenes_match_pinned_scans(room_type, domain):
    frames = list(iter_frames(SimConfig(domain=domain, seed=ROOM_TYPES.index(room_type), frames=3, width=64, height=48)))
    got, want = _scan_summary(frames), _PINNED_SCANS[room_type, domain]
    classes = set(got["labels"]) | set(want["labels"])
    moved = sum(abs(got["labels"].get(c, 0) - want["labels"].get(c, 0)) for c in classes)
    assert moved <= 0.005 * 3 * 64 * 48, (got["labels"], want["labels"])  # an object moved, or a class changed
    assert abs(got["instances"] - want["instances"]) <= 1
    np.testing.assert_allclose(got["rgb"], want["rgb"], atol=0.3)
    assert got["depth"] == pytest.approx(want["depth"], abs=2e-3)
    np.testing.assert_allclose(got["t"], want["t"], atol=1e-3)


def test_frame_contents(target_frames):
    cfg = SimConfig(domain="target", seed=1, frames=6, **SMALL)
    stamps = [f.stamp_ns for f in target_frames]
    assert np.all(np.diff(stamps) == 100_000_000)
    for f in target_frames:
        assert f.rgb.shape == (120, 160, 3) and f.rgb.dtype == np.uint8
        assert f.depth.shape == (120, 160) and f.depth.dtype == np.float32
        assert f.semantic_gt.dtype == np.uint8 and f.instance_gt.dtype == np.uint16
        assert f.intrinsics == cfg.intrinsics
        assert f.intrinsics.fx == pytest.approx(144.0) and f.intrinsics.cx == pytest.approx(79.5)
        assert (f.semantic_gt > 0).all()  # closed rooms: every pixel sees something labelled
        assert f.rgb.std() > 5  # not a blank image


def test_default_intrinsics_are_scannet_like():
    k = SimConfig().intrinsics
    assert (k.width, k.height, k.fx, k.fy, k.cx, k.cy) == (320, 240, 288.0, 288.0, 159.5, 119.5)


def test_room_types_cover_many_classes_and_one_class_per_instance():
    seen: set[int] = set()
    for seed in range(5):
        cfg = SimConfig(domain="source", seed=seed, width=80, height=60)
        scene, views = _spread_views(cfg)
        assert scene.room.room_type == ROOM_TYPES[seed]
        mesh = scene.mesh
        # Instance -> exactly one class, in the mesh and in the rendered labels.
        pairs = set(zip(mesh.part_instance.tolist(), mesh.part_class.tolist(), strict=True))
        assert len(pairs) == len(set(mesh.part_instance.tolist()))
        walls = {i for i, c in pairs if c == NYU40_ID["wall"]}
        assert len(walls) == 4  # every wall its own instance
        for out in views:
            inst, sem = out.instance.ravel(), out.semantic.ravel()
            combos = np.unique(inst.astype(np.int64) * 256 + sem)
            assert len(combos) == len(np.unique(inst))
            seen |= set(np.unique(sem).tolist())
    seen.discard(0)
    assert len(seen) >= 15, sorted(seen)


def test_room_type_follows_seed():
    assert [room_type_of(s) for s in seeds.TARGET_EVAL_SEEDS] == list(ROOM_TYPES) * 2
    assert set(seeds.SOURCE_TRAIN_SEEDS).isdisjoint(seeds.TARGET_EVAL_SEEDS)
    assert set(seeds.TARGET_DEV_SEEDS).isdisjoint(seeds.TARGET_EVAL_SEEDS)
    assert set(seeds.SOURCE_EVAL_SEEDS).isdisjoint(seeds.SOURCE_TRAIN_SEEDS)


def test_evaluation_sets_are_fresh_and_nothing_scores_on_them_by_default():
    from uda_ros.train.config import PretrainConfig

    evaluation = set(seeds.TARGET_EVAL_SEEDS) | set(seeds.BUILDING_EVAL_SEEDS)
    assert len(seeds.TARGET_EVAL_SEEDS) == 10 and len(seeds.BUILDING_EVAL_SEEDS) == 3
    assert max(evaluation) < 1000
    # The rooms and buildings of the earlier tables are development sets now, each seed once.
    assert set(range(100, 125)) == set(seeds.TARGET_DEV_SEEDS) and len(seeds.TARGET_DEV_SEEDS) == 25
    assert set(range(200, 205)) | set(range(210, 220)) == set(seeds.BUILDING_DEV_SEEDS)
    used = set().union(seeds.SOURCE_TRAIN_SEEDS, seeds.SOURCE_EVAL_SEEDS, seeds.TARGET_DEV_SEEDS,
                       seeds.BUILDING_DEV_SEEDS, *(seeds.building_room_seeds(b, 20) for b in seeds.BUILDING_DEV_SEEDS))
    assert evaluation.isdisjoint(used)
    assert set(seeds.TARGET_GAP_SEEDS) <= set(seeds.TARGET_DEV_SEEDS)
    assert set(PretrainConfig().eval_target_seeds) <= set(seeds.TARGET_DEV_SEEDS)


def test_window_panes_return_no_depth_but_their_frames_do():
    cfg = SimConfig(domain="target", seed=101, **SMALL)  # a living room: 1-3 windows
    _, views = _spread_views(cfg, every=10)
    rng = np.random.default_rng(0)
    pane = frame = 0
    for out in views:
        window = out.semantic == NYU40_ID["window"]
        assert not (out.transparent & ~window).any()
        depth = depth_measurement(out.depth, out.cos_incidence, out.transparent, cfg, rng)
        assert np.all(depth[out.transparent] == 0)
        pane += int(out.transparent.sum())
        frame += int((depth[window & ~out.transparent] > 0).sum())
    assert pane > 1000 and frame > 100  # both seen; the frames give the map a window surface


def test_depth_range_and_quantisation(target_frames):
    for f in target_frames:
        assert f.depth.max() <= 5.0
        mm = f.depth * 1000
        assert np.allclose(mm, np.round(mm), atol=2e-3)  # quantised to millimetres
        assert 0.003 < np.mean(f.depth == 0) < 0.6  # dropouts, edges, windows, grazing


def test_depth_noise_grows_with_distance_and_grazing_holes():
    cfg = SimConfig()
    rng = np.random.default_rng(0)
    wall = np.zeros((200, 200), dtype=bool)  # nothing transparent
    facing = np.ones((200, 200), dtype=np.float32)
    stds = []
    for z in (1.0, 2.5, 4.0):
        d = depth_measurement(np.full((200, 200), z, np.float32), facing, wall, cfg, rng)
        stds.append(np.std(d[d > 0] - z))
    assert stds[0] < stds[1] < stds[2]
    expected = cfg.depth_noise_a_m + cfg.depth_noise_b * (4.0 - 0.4) ** 2
    assert stds[2] == pytest.approx(expected, rel=0.15)
    far = depth_measurement(np.full((50, 50), 5.5, np.float32), facing[:50, :50], wall[:50, :50], cfg, rng)
    assert np.all(far == 0)
    grazing = np.full((50, 50), np.cos(np.deg2rad(80)), np.float32)
    assert np.all(depth_measurement(np.full((50, 50), 2.0, np.float32), grazing, wall[:50, :50], cfg, rng) == 0)
    pane = np.ones((50, 50), dtype=bool)
    assert np.all(depth_measurement(np.full((50, 50), 2.0, np.float32), facing[:50, :50], pane, cfg, rng) == 0)


def test_pose_dropout_fraction():
    frames = list(iter_frames(SimConfig(domain="source", seed=0, frames=10, width=32, height=24, pose_dropout=0.3)))
    assert sum(f.pose is None for f in frames) == 3


def test_pose_noise_moves_published_poses_only():
    base = SimConfig(domain="source", seed=0, frames=3, width=32, height=24)
    clean = list(iter_frames(base))
    noisy = list(iter_frames(SimConfig(domain="source", seed=0, frames=3, width=32, height=24,
                                       pose_noise_m=0.05, pose_noise_deg=2.0)))
    for a, b in zip(clean, noisy, strict=True):
        assert np.array_equal(a.semantic_gt, b.semantic_gt)  # rendered from the true pose
        assert 0 < np.linalg.norm(a.pose[:3, 3] - b.pose[:3, 3]) < 0.5
        R = b.pose[:3, :3]
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-6)


def test_trajectory_is_a_plausible_handheld_scan():
    for seed in (0, 3):
        for sequence in (0, 1):
            cfg = SimConfig(domain="target", seed=seed, sequence=sequence)
            scene = build_scene(cfg)
            poses = true_poses(cfg)
            R, t = poses[:, :3, :3], poses[:, :3, 3]
            assert np.allclose(np.einsum("nji,njk->nik", R, R), np.eye(3), atol=1e-6)
            assert np.allclose(np.linalg.det(R), 1.0, atol=1e-6)
            assert np.all((t[:, 2] >= 1.2) & (t[:, 2] <= 1.7))
            room = scene.room
            assert np.all((t[:, 0] > 0.2) & (t[:, 0] < room.width - 0.2) & (t[:, 1] > 0.2) & (t[:, 1] < room.depth - 0.2))
            speed = np.linalg.norm(np.diff(t, axis=0), axis=1) / cfg.frame_period_s
            assert 0.15 < speed.mean() < 0.5 and speed.max() < 1.0
            forward = R[:, :, 2]
            assert np.mean(forward[:, 2] < 0) > 0.9  # looking down at furniture, not at the ceiling
            if sequence == 0:
                first = t
            else:
                assert np.mean(np.linalg.norm(first - t, axis=1)) > 0.2  # another walk


def test_reprojection_lands_on_consistent_labels(target_frames):
    """Back-project frame i with its depth and pose into frame j: the labels must mostly agree."""
    a, b = target_frames[0], target_frames[5]
    K = a.intrinsics
    v, u = np.nonzero(a.depth > 0)
    z = a.depth[v, u]
    pts_cam = np.stack([(u - K.cx) / K.fx * z, (v - K.cy) / K.fy * z, z], axis=1)
    pts_world = pts_cam @ a.pose[:3, :3].T + a.pose[:3, 3]
    T_cw = np.linalg.inv(b.pose)
    pb = pts_world @ T_cw[:3, :3].T + T_cw[:3, 3]
    front = pb[:, 2] > 0.1
    ub = np.round(pb[front, 0] / pb[front, 2] * K.fx + K.cx).astype(int)
    vb = np.round(pb[front, 1] / pb[front, 2] * K.fy + K.cy).astype(int)
    inside = (ub >= 0) & (ub < K.width) & (vb >= 0) & (vb < K.height)
    ub, vb, zb = ub[inside], vb[inside], pb[front][inside, 2]
    db = b.depth[vb, ub]
    visible = (db > 0) & (np.abs(db - zb) < 0.05 + 0.02 * zb)
    assert visible.sum() > 0.2 * len(u)
    labels_a = a.semantic_gt[v, u][front][inside][visible]
    labels_b = b.semantic_gt[vb[visible], ub[visible]]
    assert np.mean(labels_a == labels_b) > 0.9


def test_domains_differ_in_appearance_but_not_in_layout():
    src = build_scene(SimConfig(domain="source", seed=4))
    tgt = build_scene(SimConfig(domain="target", seed=4))

    def count(scene):
        return Counter(o.cls for o in scene.room.objects if o.cls != NYU40_ID["books"])

    cs, ct = count(src), count(tgt)
    shared = sum((cs & ct).values())
    assert shared / max(sum(cs.values()), sum(ct.values())) > 0.8
    np.testing.assert_array_equal(true_poses(SimConfig(domain="source", seed=4)),
                                  true_poses(SimConfig(domain="target", seed=4)))  # the same walk
    a = next(iter_frames(SimConfig(domain="source", seed=4, frames=1, **SMALL)))
    b = next(iter_frames(SimConfig(domain="target", seed=4, frames=1, **SMALL)))
    assert np.mean(a.semantic_gt == b.semantic_gt) > 0.5  # the same walk sees the same room...
    assert np.abs(a.rgb.astype(float) - b.rgb).mean() > 15  # ...in another style


def _wall_like_fraction(scene) -> float:
    """Fraction of cabinet parts whose albedo is within 20% of the wall paint's."""
    mesh, mats = scene.mesh, scene.materials
    wall = mats.color[:, mesh.part_material[mesh.part_class == NYU40_ID["wall"]][0]]
    cab = mats.color[:, mesh.part_material[mesh.part_class == NYU40_ID["cabinet"]]]
    return float(np.mean(np.linalg.norm(cab - wall[:, None], axis=0) < 0.2 * np.linalg.norm(wall)))


def test_target_cabinets_look_like_walls():
    """The built-in, view-persistent confusion of the target domain (docs/SIM.md)."""
    for seed in (2, 4):
        assert _wall_like_fraction(build_scene(SimConfig(domain="target", seed=seed))) > 0.2
        assert _wall_like_fraction(build_scene(SimConfig(domain="source", seed=seed))) < 0.05


def test_config_rejects_bad_input():
    with pytest.raises(InputError):
        SimConfig(domain="mars")
    with pytest.raises(InputError):
        SimConfig(pose_dropout=1.0)
    with pytest.raises(InputError):
        SimConfig(width=8)


def test_cli_writes_readable_deterministic_bags(tmp_path):
    from uda_ros.cli.main import main
    from uda_ros.io.bag_reader import BagReader

    args = ["sim", "--domain", "target", "--seed", "2", "--frames", "4", "--sequences", "2", "--size", "64x48",
            "--pose-dropout", "0.25", "--scannet-layout"]
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    assert main([*args, "--out", str(tmp_path / "b")]) == 0
    for seq in ("seq0", "seq1"):
        fa = list(BagReader(tmp_path / "a" / seq))
        fb = list(BagReader(tmp_path / "b" / seq))
        assert len(fa) == 4 and sum(f.pose is None for f in fa) == 1
        assert _digest(fa) == _digest(fb)
        assert fa[0].semantic_gt is not None and fa[0].instance_gt is not None
        root = tmp_path / "a" / seq
        for sub in ("color/0.jpg", "depth/0.png", "pose/0.txt", "label-filt/0.png", "intrinsic/intrinsic_depth.txt"):
            assert (root / sub).is_file()
        poses = [np.loadtxt(root / "pose" / f"{i}.txt") for i in range(4)]
        assert sum(np.isinf(p).all() for p in poses) == 1
    direct = list(iter_frames(SimConfig(domain="target", seed=2, frames=4, sequence=1, width=64, height=48,
                                        pose_dropout=0.25)))
    np.testing.assert_array_equal(direct[3].semantic_gt, list(BagReader(tmp_path / "a" / "seq1"))[3].semantic_gt)


def test_cli_frame_period_spreads_the_frames_over_more_of_the_walk(tmp_path):
    from uda_ros.cli.main import main
    from uda_ros.io.bag_reader import BagReader

    args = ["sim", "--domain", "source", "--seed", "0", "--frames", "3", "--size", "32x24"]
    assert main([*args, "--frame-period", "1.0", "--out", str(tmp_path / "slow")]) == 0
    assert main([*args, "--out", str(tmp_path / "fast")]) == 0
    slow, fast = list(BagReader(tmp_path / "slow")), list(BagReader(tmp_path / "fast"))
    assert np.diff([f.stamp_ns for f in slow]).tolist() == [10**9, 10**9]
    assert json.loads((tmp_path / "slow" / PROVENANCE_FILE).read_text())["config"]["frame_period_s"] == 1.0
    # The same 3 frames cover ten times the walk (at ~0.3 m/s: ~0.6 m against ~0.06 m).
    walked = [np.linalg.norm(b[-1].pose[:3, 3] - b[0].pose[:3, 3]) for b in (slow, fast)]
    assert 0.3 < walked[0] < 1.0 and walked[1] < 0.1, walked
    with pytest.raises(SystemExit) as bad:
        main([*args, "--frame-period", "0", "--out", str(tmp_path / "bad")])
    assert bad.value.code == 2 and not (tmp_path / "bad").exists()


def test_single_sequence_writes_out_dir_itself(tmp_path):
    paths = write_sim_bag(SimConfig(domain="source", seed=0, frames=2, width=32, height=24), tmp_path / "bag")
    assert paths == [tmp_path / "bag"] and (tmp_path / "bag" / "metadata.yaml").is_file()


def test_keep_current_keeps_a_bag_of_this_simulator_and_rewrites_a_stale_one(tmp_path):
    cfg = SimConfig(domain="source", seed=0, frames=2, width=32, height=24)
    (bag,) = write_sim_bag(cfg, tmp_path / "bag")
    provenance = json.loads((bag / PROVENANCE_FILE).read_text())
    assert provenance["sim_version"] == SIM_VERSION and provenance["config"]["seed"] == 0
    mcap = next(bag.glob("*.mcap"))
    written = mcap.stat().st_mtime_ns
    assert write_sim_bag(cfg, bag, keep_current=True) == [bag]
    assert mcap.stat().st_mtime_ns == written
    provenance["sim_version"] -= 1  # a bag of an older simulator
    (bag / PROVENANCE_FILE).write_text(json.dumps(provenance))
    write_sim_bag(cfg, bag, keep_current=True)
    assert json.loads((bag / PROVENANCE_FILE).read_text())["sim_version"] == SIM_VERSION
    write_sim_bag(dataclasses.replace(cfg, frames=3), bag, keep_current=True)  # other settings: rewritten
    assert json.loads((bag / PROVENANCE_FILE).read_text())["config"]["frames"] == 3
