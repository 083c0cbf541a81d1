"""Simulated scans: frames of one configuration, and bags (plus optional ScanNet export) on disk."""

from __future__ import annotations

import collections
import json
import os
import shutil
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import NamedTuple

import numpy as np

from uda_ros.errors import InputError
from uda_ros.frames import Frame
from uda_ros.io import outputs
from uda_ros.io.atomic import atomic_path
from uda_ros.io.bag_writer import BagWriter
from uda_ros.io.sim_rooms import room_ranges
from uda_ros.sim import seeds
from uda_ros.sim.appearance import STYLES, DomainStyle, LightingStyle, MaterialSampler, MaterialTable, concat_tables
from uda_ros.sim.building import Building, build_building
from uda_ros.sim.config import SIM_VERSION, SimConfig
from uda_ros.sim.primitives import SceneMesh, SceneObject, geometry, merge
from uda_ros.sim.render import Clearance, Lights, Renderer
from uda_ros.sim.rooms import Room
from uda_ros.sim.sensor import depth_measurement, rgb_measurement, scan_camera
from uda_ros.sim.trajectory import building_path, camera_path, published_poses

_WORKERS = 2
PROVENANCE_FILE = "sim.json"  # beside metadata.yaml in every simulated bag directory


@dataclass
class SimScene:
    """One furnished, lit building (a single room unless cfg.rooms > 1) in one domain, ready to
    render at one image size."""

    cfg: SimConfig
    style: DomainStyle
    building: Building
    mesh: SceneMesh
    materials: MaterialTable
    renderer: Renderer

    @property
    def room(self) -> Room:
        """The first room: the only one of a single-room scan."""
        return self.building.rooms[0]


def _part_materials(objects: list[SceneObject], sampler: MaterialSampler, unlit_fixtures: set[int]) -> list[list[int]]:
    """A material per (object, role), the wall paint shared; the diffusers of unlit fixtures look switched off."""
    part_materials: list[list[int]] = []
    for k, obj in enumerate(objects):
        by_role: dict[str, int] = {}
        mats = []
        for part in obj.parts:
            role = "fixture" if k in unlit_fixtures and part.role == "diffuser" else part.role
            if role not in by_role:
                by_role[role] = sampler.wall_paint() if role == "paint" else sampler.sample(obj.cls, role)
            mats.append(by_role[role])
        part_materials.append(mats)
    return part_materials


class _Lamps(NamedTuple):
    """A room's ceiling lamps that are on (positions in the room's frame) and the light they give."""

    unlit_fixtures: set[int]  # object indices of the fixtures that are off
    position: np.ndarray  # (L, 3)
    rgb: np.ndarray  # (L, 3)
    ambient: np.ndarray  # (3,) float32
    emissive_level: float


def _lamps(room: Room, seed: int, cfg: SimConfig, ls: LightingStyle) -> _Lamps:
    rng = seeds.stream_rng(seed, cfg.domain_index, seeds.STREAM_LIGHTING)
    lo, hi = ls.n_lights
    n_lit = int(min(len(room.lights), rng.integers(lo, hi + 1)))
    lit = np.sort(rng.permutation(len(room.lights))[:n_lit])
    unlit = {room.fixture_index[k] for k in range(len(room.lights)) if k not in set(lit.tolist())}
    intensity = rng.uniform(*ls.intensity, n_lit)
    tint = np.asarray(ls.rgb) * (1.0 + rng.normal(0.0, 0.03, (n_lit, 3)))
    ref = float(np.mean(intensity)) / (4.0 + 0.3)  # irradiance of one light at 2 m
    ambient = (np.asarray(ls.rgb) * rng.uniform(*ls.ambient) * ref * max(1, n_lit)).astype(np.float32)
    return _Lamps(unlit, room.lights[lit], tint * intensity[:, None], ambient, ref)


def build_scene(cfg: SimConfig) -> SimScene:
    """The building of (cfg.seed, cfg.rooms, cfg.domain): layout from the seeds, proportions and looks
    from the domain. Each room's lights and materials come from its own seed's streams, as if alone."""
    style = STYLES[cfg.domain]
    building = build_building(cfg.seed, cfg.rooms, style.proportions)
    lamps = [_lamps(room, seed, cfg, style.lighting) for room, seed in zip(building.rooms, building.seeds, strict=True)]
    part_materials: list[list[int]] = []
    tex_seeds, tables = [], []
    ambient = [lamp.ambient for lamp in lamps]
    level = [lamp.emissive_level for lamp in lamps]
    for i, space in enumerate(building.spaces):
        if i < len(lamps):
            unlit = lamps[i].unlit_fixtures
            rng = seeds.stream_rng(building.seeds[i], cfg.domain_index, seeds.STREAM_APPEARANCE)
        else:  # a corridor, lit only through its doorways: half the ambient light of the rooms at its ends
            j = int(building.places[i])
            unlit = set()
            rng = seeds.stream_rng(cfg.seed, cfg.domain_index, seeds.STREAM_APPEARANCE, j + 1)
            ambient.append(0.25 * (ambient[j] + ambient[j + 1]))
            level.append(0.5 * (level[j] + level[j + 1]))
        sampler = MaterialSampler(style, space.room_type, rng)
        offset = sum(len(t.pattern) for t in tables)
        part_materials += [[m + offset for m in mats] for mats in _part_materials(space.objects, sampler, unlit)]
        tex_seeds.append(sampler.rng.integers(0, 2**20, sum(len(o.parts) for o in space.objects)))
        tables.append(sampler.table())
    objects, space_of = building.objects()
    mesh = merge(objects, part_materials, np.concatenate(tex_seeds))
    light_room = np.concatenate([np.full(len(lamp.position), k) for k, lamp in enumerate(lamps)])
    lights = Lights(
        position=np.concatenate([lamp.position + np.append(building.offsets[k], 0.0)
                                 for k, lamp in enumerate(lamps)]).astype(np.float32),
        rgb=np.concatenate([lamp.rgb for lamp in lamps]).astype(np.float32),
        ambient=np.stack(ambient).astype(np.float32),
        emissive_level=np.asarray(level, dtype=np.float32),
        # Through one doorway at most (shadow rays decide where they do reach), so that a light
        # costs shadow rays only for the pixels of its room and the spaces next to it.
        reaches=np.abs(np.asarray(building.places)[None, :] - light_room[:, None]) <= 1.0,
    )
    part_space = np.asarray(space_of, dtype=np.int32)[mesh.part_instance.astype(np.int64) - 1]
    boxes = np.asarray([building.box(i) for i in range(len(building.spaces))], dtype=np.float32)
    renderer = Renderer(mesh, concat_tables(tables), lights, cfg.intrinsics, part_space, boxes, shadows=cfg.shadows)
    return SimScene(cfg, style, building, mesh, renderer.materials, renderer)


def true_poses(cfg: SimConfig) -> np.ndarray:
    """The camera poses (frames, 4, 4) of a scan, before any published-pose corruption.

    The walk is planned in the seed's building at reference proportions (not the domain's), so both
    domains walk the same path and a frame index shows (nearly) the same view in both styles."""
    building = build_building(cfg.seed, cfg.rooms, {})
    clearance = Clearance(geometry(building.objects()[0]))
    walk_rng = seeds.stream_rng(cfg.seed, cfg.sequence, seeds.STREAM_TRAJECTORY)
    if cfg.rooms == 1:
        return camera_path(building.rooms[0], cfg, walk_rng, clearance)
    return building_path(building, cfg, walk_rng, clearance)


def _frames(cfg: SimConfig, scene: SimScene, poses: np.ndarray) -> Iterator[Frame]:
    """The frames of cfg's scan of the scene, rendered at its true poses (true_poses(cfg))."""
    keys = (cfg.seed, cfg.domain_index, cfg.sequence)
    published = published_poses(poses, cfg, seeds.stream_rng(*keys, seeds.STREAM_POSE_CORRUPTION))
    cam_style = scene.style.camera
    cam = scan_camera(cam_style, cfg.frames, cfg.frame_period_s, seeds.stream_rng(*keys, seeds.STREAM_SENSOR))
    period_ns = round(cfg.frame_period_s * 1e9)

    def make(i: int) -> Frame:
        out = scene.renderer.render(poses[i])
        rng = seeds.stream_rng(*keys, seeds.STREAM_SENSOR, i + 1)  # per frame: order-independent
        return Frame(
            stamp_ns=cfg.start_stamp_ns + i * period_ns,
            rgb=rgb_measurement(out.radiance, cam_style, cam, i, rng),
            depth=depth_measurement(out.depth, out.cos_incidence, out.transparent, cfg, rng),
            intrinsics=cfg.intrinsics,
            pose=published[i],
            semantic_gt=out.semantic,
            instance_gt=out.instance,
        )

    # Two frames in flight: numpy and Embree release the GIL, so the two cores overlap the numpy
    # shading of one frame with the casts of the next. Frames stay in order and deterministic.
    with ThreadPoolExecutor(max_workers=_WORKERS) as pool:
        pending: collections.deque = collections.deque()
        for i in range(cfg.frames):
            pending.append(pool.submit(make, i))
            if len(pending) > _WORKERS:
                yield pending.popleft().result()
        while pending:
            yield pending.popleft().result()


def iter_frames(cfg: SimConfig) -> Iterator[Frame]:
    """The frames of one scan, in stamp order. Deterministic: the same cfg gives identical arrays."""
    return _frames(cfg, build_scene(cfg), true_poses(cfg))


def _provenance(cfg: SimConfig, scannet_layout: bool) -> dict:
    config = asdict(cfg)
    if cfg.rooms == 1:
        del config["rooms"]  # as before buildings, so that those bags still match their PROVENANCE_FILE
    return {"sim_version": SIM_VERSION, "config": config, "scannet_layout": scannet_layout}


def _is_current(path: Path, provenance: dict) -> bool:
    try:
        stored = json.loads((path / PROVENANCE_FILE).read_text())
        stored.pop("rooms", None)  # follows from the config
        return stored == provenance
    except (OSError, ValueError, AttributeError):
        return False


def write_sim_bag(cfg: SimConfig, out_dir: str | os.PathLike, *, sequences: int = 1, scannet_layout: bool = False,
                  progress: bool = False, keep_current: bool = False, force: bool = False) -> list[Path]:
    """Write one bag per sequence and return their paths.

    sequences == 1: the bag is out_dir itself (trajectory cfg.sequence). sequences > 1: bags
    out_dir/seq0 .. out_dir/seq{N-1} (trajectories 0 .. N-1 of the same room or building), in a directory marked
    with outputs.SEQUENCES_MARKER; seq<k> bags beyond N left by an earlier run are removed. With
    scannet_layout, every bag directory also holds the frames in ScanNet's exported layout (see
    write_scannet_frame). Every bag directory gets a PROVENANCE_FILE (simulator version and config,
    and for a building the frames of each room: uda_ros.io.sim_rooms); with keep_current a bag whose
    file matches is kept as it is instead of being written again.

    out_dir is refused (InputError) before any work when it holds something else than a bag or
    sequences directory this project wrote, unless force (uda_ros.io.outputs).
    """
    if sequences < 1:
        raise InputError(f"sequences must be >= 1, got {sequences}")
    out_dir = Path(out_dir)
    kinds = (outputs.BAG, outputs.SEQUENCES)
    outputs.check_out(out_dir, kinds, force=force)
    # sequences > 1 into a bag, or (forced) into someone else's directory: the whole directory is replaced.
    in_place = sequences > 1 and outputs.owned(out_dir, outputs.SEQUENCES)
    if sequences == 1:
        jobs = [(cfg, out_dir)]
    else:
        jobs = [(replace(cfg, sequence=k), out_dir / f"seq{k}") for k in range(sequences)]
    jobs = [(c, p, _provenance(c, scannet_layout)) for c, p in jobs]
    can_keep = keep_current and (sequences == 1 or in_place)
    todo = [job for job in jobs if not (can_keep and _is_current(job[1], job[2]))]
    stale = []
    if in_place:
        for _, path, _ in todo:
            outputs.check_out(path, outputs.BAG, force=force)
        stale = [p for p in outputs.entries(out_dir)
                 if (k := outputs.sequence_index(p.name)) is not None and k >= sequences and outputs.is_bag(p)]
    if not todo and not stale:
        return [p for _, p, _ in jobs]
    scene = build_scene(cfg)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=cfg.frames * len(todo), unit="frame", desc=f"sim {cfg.domain} seed {cfg.seed}")
    try:
        if sequences == 1:
            _write_bag(*todo[0], scene, scannet_layout, bar, outputs.owned_by(kinds, force))
        elif in_place:
            out_dir.mkdir(parents=True, exist_ok=True)
            outputs.write_marker(out_dir, outputs.SEQUENCES_MARKER, kind="sequences")
            for job_cfg, path, provenance in todo:
                _write_bag(job_cfg, path, provenance, scene, scannet_layout, bar, outputs.owned_by(outputs.BAG, force))
            for path in stale:
                shutil.rmtree(path)
        else:
            with atomic_path(out_dir, owned=outputs.owned_by(kinds, force)) as tmp:
                tmp.mkdir()
                outputs.write_marker(tmp, outputs.SEQUENCES_MARKER, kind="sequences")
                for job_cfg, path, provenance in todo:
                    _write_bag(job_cfg, tmp / path.name, provenance, scene, scannet_layout, bar, None)
    finally:
        if bar is not None:
            bar.close()
    return [p for _, p, _ in jobs]


def _write_bag(job_cfg: SimConfig, path: Path, provenance: dict, scene: SimScene, scannet_layout: bool, bar,
               owned) -> None:
    poses = true_poses(job_cfg)
    with atomic_path(path, owned=owned) as tmp:
        export = tmp.parent / "scannet"
        with BagWriter(tmp) as writer:
            for i, frame in enumerate(_frames(job_cfg, scene, poses)):
                writer.write_frame(frame)
                if scannet_layout:
                    write_scannet_frame(export, i, frame)
                if bar is not None:
                    bar.update(1)
        if scannet_layout:
            for sub in sorted(export.iterdir()):
                os.replace(sub, tmp / sub.name)
        if job_cfg.rooms > 1:
            building = scene.building
            provenance = {**provenance, "rooms": room_ranges(building.room_at(poses[:, 0, 3]).tolist(), building.seeds,
                                                              [room.room_type for room in building.rooms])}
        (tmp / PROVENANCE_FILE).write_text(json.dumps(provenance, indent=1) + "\n")


def write_scannet_frame(root: Path, index: int, frame: Frame) -> None:
    """One frame in ScanNet's exported layout (SensReader + 2d-label-filt):

    color/{i}.jpg, depth/{i}.png (uint16 mm), pose/{i}.txt (4x4 camera-to-world, all -inf when the
    frame has no pose, as ScanNet marks lost tracking), intrinsic/intrinsic_{color,depth}.txt and
    extrinsic_{color,depth}.txt (4x4), label-filt/{i}.png and instance-filt/{i}.png (uint16).
    Unlike ScanNet's raw label ids, label-filt holds NYU40 ids directly (no label map needed).
    """
    import cv2

    if index == 0:
        for sub in ("color", "depth", "pose", "intrinsic", "label-filt", "instance-filt"):
            (root / sub).mkdir(parents=True, exist_ok=True)
        K = np.eye(4)
        K[:3, :3] = frame.intrinsics.K
        for name in ("intrinsic_color", "intrinsic_depth"):
            np.savetxt(root / "intrinsic" / f"{name}.txt", K, fmt="%.6f")
        for name in ("extrinsic_color", "extrinsic_depth"):
            np.savetxt(root / "intrinsic" / f"{name}.txt", np.eye(4), fmt="%.6f")
    cv2.imwrite(str(root / "color" / f"{index}.jpg"), frame.rgb[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, 95])
    depth_mm = np.round(frame.depth * 1000.0).astype(np.uint16)
    cv2.imwrite(str(root / "depth" / f"{index}.png"), depth_mm)
    pose = frame.pose if frame.pose is not None else np.full((4, 4), -np.inf)
    np.savetxt(root / "pose" / f"{index}.txt", pose, fmt="%.8f")
    cv2.imwrite(str(root / "label-filt" / f"{index}.png"), frame.semantic_gt.astype(np.uint16))
    cv2.imwrite(str(root / "instance-filt" / f"{index}.png"), frame.instance_gt)
