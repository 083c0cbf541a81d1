"""Semantic TSDF: Open3D VoxelBlockGrid geometry + per-voxel NYU40 class evidence (Kimera-Semantics rule).

Geometry is integrated natively by Open3D (VoxelBlockGrid.integrate). The class evidence is a
custom attribute of the same grid that this module updates itself, vectorised in numpy on
zero-copy views of Open3D's buffers.

Which pixels update which voxels (voxel-projective association, the one Open3D's TSDF
integrator uses): every voxel of the frame's active blocks (compute_unique_block_coordinates,
i.e. blocks within the truncation distance of a back-projected depth point) is transformed into
the camera, projected with the pinhole model and associated with pixel
(int(u), int(v)) -- Open3D's truncation, which with the project's "pixel u has coordinate u"
convention is a bias below half a pixel. The voxel is updated with that pixel's label when the
pixel has valid depth d, the voxel is in front of the camera and in the truncation band
|d - z_voxel| < truncation, and the label is not 0 (unlabeled never updates). So each voxel
takes at most one observation per frame (Kimera's "fast" integrator instead bundles rays per
voxel and keeps the most frequent label: also one update per voxel per frame). MapConfig.vote_weight
"rays" (the default) weighs it by the pixels the voxel covers, as Kimera's simple integrator's one
update per ray does; "frame" counts it once.

Update rules (MapConfig.update_rule):
* "log_likelihood" (Kimera-Semantics): add log p to the observed class and log((1-p)/(C-1)) to
  the other C-1 classes. Adding the same constant to all C channels of a voxel changes neither
  the argmax nor the softmax, so the map stores the equivalent increment
  log p - log((1-p)/(C-1)) on the observed class only (5.05 for p = 0.8, C = 40): one write
  instead of 40 per observation.
* "count": add 1 to the observed class.
With a constant p the two rules differ only by that factor: they give the same argmax.

Because only the observed class grows, the argmax of a voxel after an update is either its old
argmax or the observed class; a per-voxel "label" attribute (argmax + 1, 0 = no evidence) is
kept up to date that way in O(1) per voxel and is what the renderer reads.

Evidence values are kept in a safe numeric range: when the observed class of a voxel exceeds
EVIDENCE_CAP, the whole evidence row of that voxel is halved (argmax unchanged).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import open3d as o3d
import open3d.core as o3c

from uda_ros.errors import InputError
from uda_ros.frames import CameraIntrinsics, Frame
from uda_ros.io.npz_file import read_npz, write_npz
from uda_ros.mapping.config import MAX_RAY_WEIGHT, MapConfig

#: Evidence value at which a voxel's row is halved: float16 stays exact for +1 steps below 2048.
EVIDENCE_CAP = {"float16": 1024.0, "float32": float(2**20)}
#: Per-block bookkeeping of Open3D's CPU hash map besides the attribute buffers: the 12-byte key
#: slot plus ~92 bytes measured per activated key (TBB hash node, buffer index), rounded up.
HASH_OVERHEAD_BYTES = 112
SNAPSHOT_FORMAT = 1
ATTRIBUTES = ("tsdf", "weight", "evidence", "label")
#: Working memory of integrating one frame, per voxel block the frame touches (Open3D's integration
#: buffers and the evidence update's per-voxel arrays): 28 KB measured (10,233 blocks at 2 mm voxels,
#: 320x240), rounded up. It is allocated on top of the storage while the frame is integrated.
FRAME_WORK_BYTES_PER_BLOCK = 40 * 1024
#: Blocks copied at a time while the map grows (a 40 MB temporary at the default 45,680 bytes a block).
COPY_CHUNK_BLOCKS = 1024
#: Smallest ray-cast fragment buffer reserved (24 bytes each); see SemanticTSDF.ensure_range_fragments.
MIN_RANGE_FRAGMENTS = 16384
DEFAULT_CONFIG = MapConfig()  # frozen, so one shared default instance is safe


class MapMemoryError(RuntimeError):
    """The map needs more memory than MapConfig.memory_budget_mb allows (see SemanticTSDF.peak_bytes)."""


def valid_pose(pose: np.ndarray | None) -> bool:
    """A usable T_world_camera: 4x4, finite, rigid (orthonormal rotation, det +1, last row 0 0 0 1)."""
    if pose is None:
        return False
    pose = np.asarray(pose, dtype=np.float64)
    if pose.shape != (4, 4) or not np.all(np.isfinite(pose)):
        return False
    rot = pose[:3, :3]
    return (
        np.allclose(pose[3], [0.0, 0.0, 0.0, 1.0])
        and np.allclose(rot.T @ rot, np.eye(3), atol=1e-3)
        and np.linalg.det(rot) > 0
    )


def rigid_inverse(pose: np.ndarray) -> np.ndarray:
    """T_camera_world from T_world_camera (Open3D's "extrinsic")."""
    inv = np.eye(4)
    rot = pose[:3, :3]
    inv[:3, :3] = rot.T
    inv[:3, 3] = -rot.T @ pose[:3, 3]
    return inv


class SemanticTSDF:
    """TSDF + class-evidence voxel map; see the module docstring for the exact update."""

    def __init__(self, cfg: MapConfig = DEFAULT_CONFIG) -> None:
        self.cfg = cfg
        res = cfg.block_resolution
        self._voxels_per_block = res**3
        ev_bytes = 2 if cfg.evidence_dtype == "float16" else 4
        # tsdf float32 + weight float32 + evidence C channels + cached label uint8, per voxel.
        self.bytes_per_block = self._voxels_per_block * (4 + 4 + cfg.num_classes * ev_bytes + 1) + HASH_OVERHEAD_BYTES
        self.max_blocks = int(cfg.memory_budget_mb * 2**20 // self.bytes_per_block)
        if self.max_blocks < 1:
            raise MapMemoryError(
                f"memory budget {cfg.memory_budget_mb} MB is smaller than one voxel block ({self.bytes_per_block} bytes)"
            )
        initial = max(1, min(self.max_blocks, int(cfg.initial_memory_mb * 2**20 // self.bytes_per_block)))
        self._vbg = self._new_grid(initial)
        # Voxel offsets inside a block in Open3D's buffer order (x fastest, then y, then z), metres.
        z, y, x = np.meshgrid(*(np.arange(res),) * 3, indexing="ij")
        self._offsets = (np.stack([x.ravel(), y.ravel(), z.ravel()], 1) * cfg.voxel_size).astype(np.float32)
        delta = (
            math.log(cfg.label_confidence) - math.log((1.0 - cfg.label_confidence) / (cfg.num_classes - 1))
            if cfg.update_rule == "log_likelihood"
            else 1.0
        )
        self.evidence_increment = float(np.dtype(cfg.evidence_dtype).type(delta))
        self._cap = EVIDENCE_CAP[cfg.evidence_dtype]
        self.frames_integrated = 0
        #: Incremented whenever the Open3D grid object is replaced (growth), for caches tied to it.
        self.grid_generation = 0
        self._range_fragments = 0  # Open3D ray-cast fragment buffer of the current grid (0 = not allocated yet)

    # ------------------------------------------------------------------ storage

    def _new_grid(self, block_count: int) -> o3d.t.geometry.VoxelBlockGrid:
        ev_dtype = o3c.uint16 if self.cfg.evidence_dtype == "float16" else o3c.float32
        return o3d.t.geometry.VoxelBlockGrid(
            list(ATTRIBUTES),
            [o3c.float32, o3c.float32, ev_dtype, o3c.uint8],
            [[1], [1], [self.cfg.num_classes], [1]],
            self.cfg.voxel_size,
            self.cfg.block_resolution,
            block_count,
            o3c.Device("CPU:0"),
        )

    @property
    def vbg(self) -> o3d.t.geometry.VoxelBlockGrid:
        """The underlying Open3D grid (attributes tsdf, weight, evidence, label)."""
        return self._vbg

    @property
    def num_blocks(self) -> int:
        return int(self._vbg.hashmap().size())

    @property
    def capacity_blocks(self) -> int:
        return int(self._vbg.hashmap().capacity())

    @property
    def memory_bytes(self) -> int:
        """Bytes of the allocated block storage (capacity, not only the used blocks)."""
        return self.capacity_blocks * self.bytes_per_block

    def evidence(self) -> np.ndarray:
        """Zero-copy (capacity * voxels_per_block, C) view of the class evidence (float16 or float32)."""
        ev = self._vbg.attribute("evidence").numpy()
        if self.cfg.evidence_dtype == "float16":
            ev = ev.view(np.float16)
        return ev.reshape(-1, self.cfg.num_classes)

    def voxel_labels(self) -> np.ndarray:
        """Zero-copy (capacity * voxels_per_block,) view of the per-voxel argmax label (0 = no evidence)."""
        return self._vbg.attribute("label").numpy().reshape(-1)

    def active_block_coords(self) -> o3c.Tensor:
        """(N, 3) int32 block coordinates of all allocated blocks."""
        hm = self._vbg.hashmap()
        return hm.key_tensor()[hm.active_buf_indices().to(o3c.int64)]

    def peak_bytes(self, capacity: int, frame_blocks: int, *, growing_from: int = 0) -> int:
        """The map's peak memory in the process: what memory_budget_mb bounds.

        The block storage (capacity x bytes_per_block); while it grows, the old storage beside the new
        one (growing_from blocks); and then the working memory of integrating a frame that touches
        frame_blocks blocks. Not covered: the process's libraries and the callers' own data (images).
        """
        return max((capacity + growing_from) * self.bytes_per_block,
                   capacity * self.bytes_per_block + frame_blocks * FRAME_WORK_BYTES_PER_BLOCK)

    def frame_blocks(self, frame: Frame) -> int:
        """Voxel blocks that integrating `frame` touches (0 without a valid pose or depth); the map is unchanged."""
        if not valid_pose(frame.pose):
            return 0
        depth = self._clean_depth(frame.depth, frame.intrinsics)
        if not depth.any():
            return 0
        coords = self._vbg.compute_unique_block_coordinates(
            o3d.t.geometry.Image(o3c.Tensor.from_numpy(depth)), o3c.Tensor(frame.intrinsics.K),
            o3c.Tensor(rigid_inverse(np.asarray(frame.pose, dtype=np.float64))), 1.0, self.cfg.depth_max,
            self.cfg.truncation_voxels)
        return int(coords.shape[0])

    def check_frame_fits(self, frame: Frame) -> int:
        """MapMemoryError when even an empty map could not integrate `frame` within the budget; its block count."""
        n = self.frame_blocks(frame)
        if self.peak_bytes(n, n) > self.cfg.memory_budget_mb * 2**20:
            raise MapMemoryError(
                f"one frame alone covers {n} voxel blocks at voxel size {self.cfg.voxel_size:g} m, whose storage and "
                f"integration need {self.peak_bytes(n, n) / 2**20:.0f} MB > memory_budget_mb="
                f"{self.cfg.memory_budget_mb:g}; a larger voxel size or budget is needed"
            )
        return n

    def _budget_error(self, in_use: int, frame_blocks: int, needed: int) -> MapMemoryError:
        return MapMemoryError(
            f"semantic map memory budget exhausted: {in_use} voxel blocks in use + {frame_blocks} for this frame "
            f"= {needed} blocks, whose storage, growth copy and integration need "
            f"{self.peak_bytes(needed, frame_blocks, growing_from=self.capacity_blocks) / 2**20:.0f} MB > memory_budget_mb="
            f"{self.cfg.memory_budget_mb:g} ({self.bytes_per_block} bytes a block at voxel size "
            f"{self.cfg.voxel_size:g} m; a larger voxel size or budget helps)"
        )

    def _reserve(self, block_coords: o3c.Tensor) -> None:
        """Make room for the frame's blocks before Open3D activates them, within the memory budget.

        Open3D's HashMap.activate rehashes (unbounded, and slowly) whenever size + number of keys
        passed exceeds the capacity, even when most keys already exist; so the map keeps room for
        all the frame's blocks, and the budget check is on size + frame blocks. The budget bounds
        peak_bytes: the storage doubles while a further doubling would still fit beside it, then takes
        the largest step whose old and new storage fit together (3/4 of the budget, at most); raises MapMemoryError (map unchanged) when nothing fits.
        """
        hm = self._vbg.hashmap()
        frame = int(block_coords.shape[0])
        needed = hm.size() + frame
        budget = int(self.cfg.memory_budget_mb * 2**20)
        capacity = hm.capacity()
        if needed <= capacity:
            if self.peak_bytes(capacity, frame) > budget:
                raise self._budget_error(hm.size(), frame, needed)
            return
        # Largest new capacity whose storage fits beside the old one and leaves room for the frame's work.
        most = min((budget // self.bytes_per_block) - capacity,
                   (budget - frame * FRAME_WORK_BYTES_PER_BLOCK) // self.bytes_per_block, self.max_blocks)
        if most < needed:
            raise self._budget_error(hm.size(), frame, needed)
        target = max(needed, 2 * capacity)
        if 3 * target > budget // self.bytes_per_block:  # no doubling could follow: take the last step now
            target = most
        self._grow(min(most, target))

    def _grow(self, block_count: int) -> None:
        """Move the map into a grid of block_count blocks.

        HashMap.reserve would do the same but copies the values element by element (~0.7 s for
        100 MB); activating the keys in a new grid and copying the attribute rows with numpy is
        ~6x faster. Old and new storage coexist during the copy.
        """
        old = self._vbg
        old_buf = old.hashmap().active_buf_indices().to(o3c.int64)
        new = self._new_grid(block_count)
        new_buf = new.hashmap().activate(old.hashmap().key_tensor()[old_buf])[0].numpy().astype(np.int64)
        old_buf = old_buf.numpy()
        for name in ATTRIBUTES:
            _copy_block_rows(new.attribute(name).numpy(), new_buf, old.attribute(name).numpy(), old_buf)
        self._vbg = new
        self.grid_generation += 1
        self._range_fragments = 0

    def ensure_range_fragments(self, needed: int) -> None:
        """Make Open3D's ray-cast range-map buffer hold `needed` fragments before a ray_cast.

        Open3D 0.20 (EstimateRange) allocates that buffer, per grid, on the grid's first ray cast as
        floor((h/down) * (w/down) / 256) / voxel_size fragments. A later cast that needs more
        writes and reads past it (observed: segfaults, or pixels silently left unrendered) before
        reallocating. So: size it with a throw-away first cast of a large enough image (down
        factor 1, one block behind the camera: no fragments, no ray work), and when a map outgrows
        it, move to a fresh grid (same capacity) to size it again.
        """
        if needed + 2 < self._range_fragments:  # Open3D uses one entry less than it allocates
            return
        if self._range_fragments:
            self._grow(self.capacity_blocks)
        target = max(2 * needed, MIN_RANGE_FRAGMENTS)
        side = math.isqrt(math.ceil(target * self.cfg.voxel_size) * 256) + 16
        while (side * side // 256) / self.cfg.voxel_size < target:
            side += 16
        behind = o3c.Tensor(np.array([[0, 0, -4]], np.int32))
        K = o3c.Tensor(np.array([[side, 0.0, side / 2], [0.0, side, side / 2], [0.0, 0.0, 1.0]]))
        self._vbg.ray_cast(behind, K, o3c.Tensor(np.eye(4)), side, side, ["depth"], 1.0, 0.1, 1.0, 1.0, 1.0, 1)
        self._range_fragments = int((side * side // 256) / self.cfg.voxel_size)

    # ------------------------------------------------------------------ integration

    def _clean_depth(self, depth: np.ndarray, intrinsics: CameraIntrinsics) -> np.ndarray:
        depth = np.asarray(depth)
        if depth.shape != (intrinsics.height, intrinsics.width):
            raise ValueError(f"depth {depth.shape} does not match intrinsics {intrinsics.height}x{intrinsics.width}")
        depth = depth.astype(np.float32, copy=True)
        bad = ~np.isfinite(depth) | (depth < self.cfg.depth_min) | (depth > self.cfg.depth_max)
        depth[bad] = 0.0
        return depth

    def integrate(
        self,
        depth: np.ndarray,
        intrinsics: CameraIntrinsics,
        pose: np.ndarray | None,
        labels: np.ndarray | None,
    ) -> bool:
        """Fuse one frame. depth (H, W) metres (0/NaN/inf/out of range = none); pose T_world_camera;
        labels (H, W) NYU40 ids or None (geometry only).

        Returns False (map unchanged) when the pose is missing/invalid or no depth pixel is valid,
        True when the frame was integrated. Raises MapMemoryError (map unchanged) when the frame's
        new blocks do not fit in the memory budget.
        """
        if not valid_pose(pose):
            return False
        depth = self._clean_depth(depth, intrinsics)
        if labels is not None and np.shape(labels) != depth.shape:
            raise ValueError(f"labels {np.shape(labels)} do not match depth {depth.shape}")
        if not depth.any():
            return False
        cfg = self.cfg
        extrinsic = rigid_inverse(np.asarray(pose, dtype=np.float64))
        K = o3c.Tensor(intrinsics.K)
        image = o3d.t.geometry.Image(o3c.Tensor.from_numpy(depth))
        ext_t = o3c.Tensor(extrinsic)
        coords = self._vbg.compute_unique_block_coordinates(
            image, K, ext_t, 1.0, cfg.depth_max, cfg.truncation_voxels
        )
        if coords.shape[0] == 0:
            return False
        self._reserve(coords)
        self._vbg.integrate(coords, image, K, ext_t, 1.0, cfg.depth_max, cfg.truncation_voxels)
        if labels is not None:
            self._update_evidence(coords, depth, intrinsics, extrinsic, np.asarray(labels))
        self.frames_integrated += 1
        return True

    def integrate_frame(self, frame: Frame, labels: np.ndarray | None) -> bool:
        """integrate() with a Frame's depth, intrinsics and pose."""
        return self.integrate(frame.depth, frame.intrinsics, frame.pose, labels)

    def _update_evidence(
        self,
        block_coords: o3c.Tensor,
        depth: np.ndarray,
        intrinsics: CameraIntrinsics,
        extrinsic: np.ndarray,
        labels: np.ndarray,
    ) -> None:
        hm = self._vbg.hashmap()
        buf = hm.find(block_coords)[0].numpy().astype(np.int64)
        rot = extrinsic[:3, :3].astype(np.float32)
        block_size = self.cfg.voxel_size * self.cfg.block_resolution
        keys = hm.key_tensor().numpy()[buf]
        # Camera coordinates = block origin (per block) + voxel offset (per voxel), both rotated once;
        # in-place float32 arithmetic on (blocks, voxels) arrays: allocation is a good part of the cost here.
        origin = (keys * np.float32(block_size)) @ rot.T + extrinsic[:3, 3].astype(np.float32)
        offset = self._offsets @ rot.T
        zc = origin[:, 2:3] + offset[:, 2]
        inv_z = np.maximum(zc, np.float32(1e-6))
        np.reciprocal(inv_z, out=inv_z)
        inside = zc > 0
        ui = _project_axis(origin[:, 0:1], offset[:, 0], inv_z, intrinsics.fx, intrinsics.cx, intrinsics.width, inside)
        pix = _project_axis(origin[:, 1:2], offset[:, 1], inv_z, intrinsics.fy, intrinsics.cy, intrinsics.height, inside)
        pix *= intrinsics.width
        pix += ui
        # Pixels without depth or label can never update: fold both into one label lookup.
        lab_img = np.where((depth > 0) & (labels > 0) & (labels <= self.cfg.num_classes), labels, 0).astype(np.uint8).ravel()
        lab = lab_img[pix]
        sdf = depth.ravel()[pix]
        sdf -= zc
        np.abs(sdf, out=sdf)
        inside &= lab > 0
        inside &= sdf < np.float32(self.cfg.label_band)
        sel = np.flatnonzero(inside)
        if sel.size == 0:
            return
        vpb = self._voxels_per_block
        voxel = buf[sel // vpb] * vpb + sel % vpb
        cls = lab.ravel()[sel].astype(np.int64) - 1
        weight = None
        if self.cfg.vote_weight == "rays":
            weight = np.minimum(np.square(np.float32(self.cfg.depth_max) / zc.ravel()[sel]), np.float32(MAX_RAY_WEIGHT))
        self._add_evidence(voxel, cls, weight)

    def _add_evidence(self, voxel: np.ndarray, cls: np.ndarray, weight: np.ndarray | None = None) -> None:
        """Add the increment (times weight, per voxel) to class cls of each (distinct) voxel and keep the
        cached argmax right."""
        ev = self.evidence()
        cache = self.voxel_labels()
        c = self.cfg.num_classes
        flat = ev.reshape(-1)
        lin = voxel * c + cls
        step = self.evidence_increment if weight is None else weight * np.float32(self.evidence_increment)
        new = flat[lin] + np.asarray(step).astype(ev.dtype)
        flat[lin] = new
        current = cache[voxel].astype(np.int64)
        best = flat[voxel * c + np.maximum(current - 1, 0)]
        cache[voxel] = np.where((current == 0) | (new > best), cls + 1, current).astype(np.uint8)
        over = voxel[new > self._cap]
        if over.size:
            ev[over] *= ev.dtype.type(0.5)

    # ------------------------------------------------------------------ snapshots

    def labeled_mesh(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(vertices (V, 3) float32, triangles (T, 3) int64, vertex labels (V,) uint8) of the map surface.

        Marching cubes over voxels observed at least min_weight times; each vertex takes the argmax
        label of the voxel nearest to it (0 = no evidence). Empty arrays for an empty map.
        """
        empty = np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int64), np.zeros(0, np.uint8)
        if self.num_blocks == 0:
            return empty
        try:
            # extract_triangle_mesh keeps weight > threshold; weights count observations, so this keeps
            # weight >= min_weight like the volumetric ray cast.
            mesh = self._vbg.extract_triangle_mesh(weight_threshold=self.cfg.min_weight - 0.5)
        except RuntimeError:  # Open3D raises instead of returning an empty mesh
            return empty
        vertices = mesh.vertex.positions.numpy().astype(np.float32)
        triangles = mesh.triangle.indices.numpy().astype(np.int64)
        if len(triangles) == 0:
            return empty
        flat, found = self.voxel_rows(np.round(vertices / self.cfg.voxel_size).astype(np.int64))
        labels = np.zeros(len(vertices), np.uint8)
        labels[found] = self.voxel_labels()[flat[found]]
        return vertices, triangles, labels

    def voxel_rows(self, voxels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rows of the per-voxel arrays (evidence(), voxel_labels()) of (N, 3) integer voxel coordinates
        (voxel (i, j, k) sits at (i, j, k) * voxel_size), and whether each voxel's block is allocated."""
        res = self.cfg.block_resolution
        if len(voxels) == 0:  # open3d's hash map refuses an empty query
            return np.zeros(0, np.int64), np.zeros(0, bool)
        block = np.floor_divide(voxels, res)
        local = voxels - block * res
        buf, found = self._vbg.hashmap().find(o3c.Tensor(np.ascontiguousarray(block, dtype=np.int32)))
        buf, found = buf.numpy().astype(np.int64), found.numpy().astype(bool)
        return buf * res**3 + (local[:, 2] * res + local[:, 1]) * res + local[:, 0], found

    def save(self, path: str | Path) -> Path:
        """Write the allocated blocks and the config to one .npz file, atomically."""
        hm = self._vbg.hashmap()
        buf = hm.active_buf_indices().numpy().astype(np.int64)
        arrays = {"keys": hm.key_tensor().numpy()[buf],
                  **{name: self._vbg.attribute(name).numpy()[buf] for name in ATTRIBUTES}}
        meta = {"format": SNAPSHOT_FORMAT, "config": self.cfg.to_dict(), "frames_integrated": self.frames_integrated}
        return write_npz(path, meta, arrays)

    @classmethod
    def load(cls, path: str | Path) -> SemanticTSDF:
        """Read a snapshot written by save(). Raises InputError (one line) for a missing, truncated or foreign file."""
        def check(meta: dict) -> None:
            if meta.get("format") != SNAPSHOT_FORMAT:
                raise ValueError(f"unsupported snapshot format {meta.get('format')!r}")

        path = Path(path)
        meta, arrays = read_npz(path, ("keys", *ATTRIBUTES), "semantic map snapshot", check)
        try:
            tsdf = cls(MapConfig(**meta["config"]))
        except (TypeError, ValueError) as e:
            raise InputError(f"{path}: semantic map snapshot has an invalid config ({e})") from None
        tsdf.frames_integrated = int(meta.get("frames_integrated", 0))
        n = len(arrays["keys"])
        for name, arr in arrays.items():
            want = (3,) if name == "keys" else tuple(tsdf._vbg.attribute(name).shape)[1:]
            dtype = np.int32 if name == "keys" else tsdf._vbg.attribute(name).numpy().dtype
            if arr.shape != (n, *want) or arr.dtype != dtype:
                raise InputError(f"{path}: semantic map snapshot array {name} is {arr.dtype}{arr.shape}, expected {np.dtype(dtype)}{(n, *want)}")
        if n == 0:
            return tsdf
        if n > tsdf.max_blocks:
            raise MapMemoryError(f"{path}: snapshot has {n} blocks but its memory budget holds {tsdf.max_blocks}")
        if n > tsdf.capacity_blocks:
            tsdf._grow(n)
        buf = tsdf._vbg.hashmap().activate(o3c.Tensor(np.ascontiguousarray(arrays["keys"])))[0].numpy().astype(np.int64)
        for name in ATTRIBUTES:
            _copy_block_rows(tsdf._vbg.attribute(name).numpy(), buf, arrays[name], np.arange(n))
        return tsdf


def _project_axis(
    origin: np.ndarray, offset: np.ndarray, inv_z: np.ndarray, f: float, c: float, size: int, inside: np.ndarray
) -> np.ndarray:
    """Integer pixel coordinate int(f * (origin + offset) / z + c) along one image axis, as Open3D's
    integrator computes it; clears `inside` where the coordinate leaves [0, size - 1]."""
    coord = origin + offset
    coord *= inv_z
    coord *= np.float32(f)
    coord += np.float32(c)
    inside &= coord >= 0
    inside &= coord <= size - 1
    np.clip(coord, 0, size - 1, out=coord)  # keeps masked-out values castable
    return coord.astype(np.int32)


def _copy_block_rows(dst: np.ndarray, dst_rows: np.ndarray, src: np.ndarray, src_rows: np.ndarray) -> None:
    """dst[dst_rows] = src[src_rows] for whole voxel blocks, as 8-byte words (~2x faster than per element).

    In chunks of COPY_CHUNK_BLOCKS rows: src[src_rows] is a temporary copy, which must not double the
    old storage while the map grows (the memory budget counts old + new storage only).
    """
    d = dst.reshape(dst.shape[0], -1).view(np.uint64)
    s = src.reshape(src.shape[0], -1).view(np.uint64)
    for i in range(0, len(src_rows), COPY_CHUNK_BLOCKS):
        d[dst_rows[i:i + COPY_CHUNK_BLOCKS]] = s[src_rows[i:i + COPY_CHUNK_BLOCKS]]
