"""3D instance layer: the refined masks of every keyframe lifted into one block-sparse voxel layer.

Each mask of a keyframe (whatever segmenter made it) is lifted through depth and pose into the voxels
its pixels fall in (voxel (i, j, k) at (i, j, k) * voxel_size, the semantic TSDF's grid, so the two
layers share voxels). It is matched to the existing 3D instance it overlaps most, if that overlap is at
least `match_overlap` of the smaller of the two (the mask's voxels, the instance's), or else starts a new
instance. Every other instance that the mask overlaps by at least `merge_overlap` of the smaller is merged
into the matched one: a view that sees whole what earlier views split joins the pieces. The masks of one
keyframe are matched against the layer as it was before that keyframe, so they never match each other.

Each voxel keeps one instance and a counter (a streaming majority vote: a view agreeing with the
voxel's instance raises the counter, a disagreeing one lowers it and takes the voxel when it reaches 0),
6 bytes a voxel. Merged instances are resolved through a union-find table at read time.

An instance's class is the majority of the semantic map's class votes (each voxel's argmax) over its
voxels (instance_classes). Y^IR3D of a keyframe paints each of its masks with its instance's class
(paint); from any other pose, each pixel lifted through a rendered depth takes the class of its voxel's
instance (render). Pixels without an instance keep the base labels (Y^MC), as refinement does.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from uda_ros.constants import NUM_CLASSES
from uda_ros.errors import InputError, check_all
from uda_ros.frames import CameraIntrinsics
from uda_ros.io.npz_file import read_npz, write_npz
from uda_ros.mapping.config import MapConfig
from uda_ros.mapping.semantic_tsdf import SemanticTSDF, valid_pose

#: Block coordinates are packed into one int64 key, 21 bits an axis (+- 2^20 blocks: 400 km at 5 cm).
_KEY_BITS = 21
_KEY_OFFSET = 1 << (_KEY_BITS - 1)
#: Per block: the sorted key and its slot (8 + 8 bytes) and the block's coordinates (12 bytes).
_BLOCK_OVERHEAD_BYTES = 28
_COUNT_MAX = np.iinfo(np.uint16).max
#: What save() writes in its meta record; load() refuses any other (a semantic map snapshot included).
_FILE_KIND, _FILE_FORMAT = "instance_layer", 1


@dataclass(frozen=True)
class InstanceConfig:
    """Instance layer parameters (docs/MAPPING.md, "3D instance layer")."""

    #: Voxel edge length in metres: the semantic map's, so that instances read its class votes voxel by voxel.
    voxel_size: float = MapConfig.voxel_size
    block_resolution: int = MapConfig.block_resolution
    depth_min: float = MapConfig.depth_min
    depth_max: float = MapConfig.depth_max
    #: A mask joins the instance it overlaps most when the overlap is this share of the smaller of the two
    #: (0.3: on development room 110, 0.15 and 0.5 gave 1.9 and 0.4 points less Y^IR3D mIoU).
    match_overlap: float = 0.3
    #: Other instances that a mask overlaps by this share of the smaller are merged into its instance. 0.8:
    #: on development rooms 110 and 111 0.5 merged across objects (Y^IR3D 49.3 and 33.4 mIoU against 54.7
    #: and 37.6 at 0.8; 0.9 and 1.0 the same as 0.8), docs/results/ablations/instance_layer_dev_rooms.
    merge_overlap: float = 0.8
    #: Masks lifting into fewer voxels are ignored (specks at depth edges).
    min_voxels: int = 4
    #: Hard cap on the layer's storage; exceeding it raises InstanceMemoryError.
    memory_budget_mb: float = 256.0

    def __post_init__(self) -> None:
        check_all({
            "voxel_size must be > 0": self.voxel_size > 0,
            "block_resolution must be 8 or 16": self.block_resolution in (8, 16),
            "need 0 <= depth_min < depth_max": 0 <= self.depth_min < self.depth_max,
            "need 0 < match_overlap <= 1": 0 < self.match_overlap <= 1,
            "need 0 < merge_overlap <= 1": 0 < self.merge_overlap <= 1,
            "min_voxels must be >= 1": self.min_voxels >= 1,
            "memory_budget_mb must be > 0": self.memory_budget_mb > 0,
        }, ValueError, "InstanceConfig: ")

    def to_dict(self) -> dict:
        return asdict(self)


class InstanceMemoryError(RuntimeError):
    """The instance layer needs more blocks than InstanceConfig.memory_budget_mb holds."""


def mask_image(masks: np.ndarray) -> np.ndarray:
    """(H, W) uint16 from (N, H, W) disjoint bool masks: k + 1 where mask k holds the pixel, 0 where none does."""
    masks = np.asarray(masks, dtype=bool)
    if masks.shape[0] >= _COUNT_MAX:
        raise ValueError(f"{masks.shape[0]} masks do not fit a uint16 mask image")
    out = np.zeros(masks.shape[1:], np.uint16)
    for k in range(masks.shape[0]):
        out[masks[k]] = k + 1
    return out


def _pack(coords: np.ndarray) -> np.ndarray:
    c = coords.astype(np.int64) + _KEY_OFFSET
    return (c[:, 0] << (2 * _KEY_BITS)) | (c[:, 1] << _KEY_BITS) | c[:, 2]


def _flatten(parent: np.ndarray) -> np.ndarray:
    """Union-find table -> every id's root, by pointer doubling. A tree of n ids is flat after log2(n) + 1
    doublings; a table with a cycle (only a foreign file has one) is not then, or stops on ids that are not
    roots (a 2-cycle doubled is the identity): ValueError."""
    flat = parent
    for _ in range(len(parent).bit_length() + 1):
        up = flat[flat]
        if np.array_equal(up, flat):
            if np.array_equal(parent[flat], flat):
                return flat
            break
        flat = up
    raise ValueError("union-find table has a cycle")


class InstanceLayer:
    """Block-sparse voxel layer of 3D instances; see the module docstring for the rules."""

    def __init__(self, cfg: InstanceConfig = InstanceConfig()) -> None:
        self.cfg = cfg
        res = cfg.block_resolution
        self._vpb = res**3
        self.bytes_per_block = self._vpb * (4 + 2) + _BLOCK_OVERHEAD_BYTES
        self.max_blocks = int(cfg.memory_budget_mb * 2**20 // self.bytes_per_block)
        if self.max_blocks < 1:
            raise InstanceMemoryError(f"instance layer memory budget {cfg.memory_budget_mb:g} MB is smaller than one "
                                      f"voxel block ({self.bytes_per_block} bytes)")
        self._keys = np.zeros(0, np.int64)  # sorted block keys
        self._key_slot = np.zeros(0, np.int64)  # slot of each sorted key
        self._capacity = 0
        self._coords = np.zeros((0, 3), np.int32)  # block coordinates per slot
        self._owner = np.zeros(0, np.int32)  # instance id per voxel (0 = none), unresolved
        self._count = np.zeros(0, np.uint16)
        self._parent = np.zeros(1, np.int32)  # union-find over instance ids; id 0 = none
        self.num_blocks = 0
        self.keyframes = 0
        z, y, x = np.meshgrid(*(np.arange(res),) * 3, indexing="ij")
        self._local = np.stack([x.ravel(), y.ravel(), z.ravel()], 1)  # voxel offsets in a block, row order

    # ------------------------------------------------------------------ storage

    @property
    def memory_bytes(self) -> int:
        """Bytes of the allocated storage (capacity, not only the used blocks)."""
        return self._capacity * self.bytes_per_block

    def roots(self) -> np.ndarray:
        """Instance id -> the id it was merged into (itself when not merged); roots()[0] == 0."""
        self._parent = _flatten(self._parent)
        return self._parent

    def _find(self, i: int) -> int:
        while self._parent[i] != i:
            self._parent[i] = self._parent[self._parent[i]]
            i = int(self._parent[i])
        return i

    def _new_instance(self) -> int:
        self._parent = np.append(self._parent, np.int32(len(self._parent)))
        return len(self._parent) - 1

    def _rows(self, voxels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Storage rows of (N, 3) voxel coordinates and whether their block is allocated."""
        res = self.cfg.block_resolution
        block = np.floor_divide(voxels, res)
        local = voxels - block * res
        key = _pack(block)
        pos = np.minimum(np.searchsorted(self._keys, key), max(len(self._keys) - 1, 0))
        found = (self._keys[pos] == key) if len(self._keys) else np.zeros(len(key), bool)
        slot = self._key_slot[pos] if len(self._keys) else np.zeros(len(key), np.int64)
        return slot * self._vpb + (local[:, 2] * res + local[:, 1]) * res + local[:, 0], found

    def _allocate(self, voxels: np.ndarray) -> None:
        """Allocate the blocks of these voxels that are not allocated yet, within the memory budget."""
        blocks = np.floor_divide(voxels, self.cfg.block_resolution)
        key, first = np.unique(_pack(blocks), return_index=True)  # 1-D: np.unique(axis=0) is ~20x slower
        block = blocks[first]
        new = ~np.isin(key, self._keys, assume_unique=True)
        block, key = block[new], key[new]
        if len(key) == 0:
            return
        needed = self.num_blocks + len(key)
        if needed > self.max_blocks:
            raise InstanceMemoryError(
                f"instance layer memory budget exhausted: {self.num_blocks} voxel blocks in use + {len(key)} for this "
                f"keyframe > {self.max_blocks} blocks (memory_budget_mb={self.cfg.memory_budget_mb:g}, "
                f"{self.bytes_per_block} bytes a block at voxel size {self.cfg.voxel_size:g} m)")
        if needed > self._capacity:
            cap = min(max(needed, 2 * self._capacity, 64), self.max_blocks)
            grow = cap - self._capacity
            self._coords = np.concatenate([self._coords, np.zeros((grow, 3), np.int32)])
            self._owner = np.concatenate([self._owner, np.zeros(grow * self._vpb, np.int32)])
            self._count = np.concatenate([self._count, np.zeros(grow * self._vpb, np.uint16)])
            self._capacity = cap
        slots = np.arange(self.num_blocks, needed, dtype=np.int64)
        self._coords[slots] = block
        keys = np.concatenate([self._keys, key])
        order = np.argsort(keys, kind="stable")
        self._keys, self._key_slot = keys[order], np.concatenate([self._key_slot, slots])[order]
        self.num_blocks = needed

    def _voxel_coords(self, rows: np.ndarray) -> np.ndarray:
        """(N, 3) voxel coordinates of storage rows."""
        return self._coords[rows // self._vpb].astype(np.int64) * self.cfg.block_resolution + self._local[rows % self._vpb]

    def _lift(self, depth: np.ndarray, intrinsics: CameraIntrinsics, pose: np.ndarray, keep: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(rows v, columns u, voxel coordinates (N, 3)) of the pixels in `keep` with valid depth."""
        depth = np.asarray(depth, np.float32)
        if depth.shape != (intrinsics.height, intrinsics.width):
            raise ValueError(f"depth {depth.shape} does not match intrinsics {intrinsics.height}x{intrinsics.width}")
        ok = keep & np.isfinite(depth) & (depth >= self.cfg.depth_min) & (depth <= self.cfg.depth_max)
        v, u = np.nonzero(ok)
        z = depth[v, u]
        # In voxel units, float32: a room's coordinates are exact to far below a voxel.
        scale = np.float32(1.0 / self.cfg.voxel_size)
        x = (u.astype(np.float32) - np.float32(intrinsics.cx)) * np.float32(1.0 / intrinsics.fx) * z
        y = (v.astype(np.float32) - np.float32(intrinsics.cy)) * np.float32(1.0 / intrinsics.fy) * z
        rot = (np.asarray(pose[:3, :3], np.float64) * scale).astype(np.float32)
        shift = (np.asarray(pose[:3, 3], np.float64) * scale).astype(np.float32)
        vox = np.empty((len(z), 3), np.int64)
        for axis in range(3):
            vox[:, axis] = np.rint(rot[axis, 0] * x + rot[axis, 1] * y + rot[axis, 2] * z + shift[axis])
        return v, u, vox

    def _owners(self, voxels: np.ndarray) -> np.ndarray:
        """Resolved instance of each voxel (0 = none)."""
        rows, found = self._rows(voxels)
        owner = np.zeros(len(voxels), np.int32)
        owner[found] = self.roots()[self._owner[rows[found]]]
        return owner

    # ------------------------------------------------------------------ lifting

    def lift(self, masks: np.ndarray, depth: np.ndarray, intrinsics: CameraIntrinsics, pose: np.ndarray | None
             ) -> np.ndarray:
        """Lift one keyframe's masks: masks (H, W) integer image (k = mask k, 0 = none, see mask_image),
        depth (H, W) metres, pose T_world_camera. Returns the instance of each mask k at index k (0: the mask
        was too small, or the pose invalid); raises InstanceMemoryError (layer unchanged) past the budget."""
        masks = np.asarray(masks)
        n = int(masks.max()) if masks.size else 0
        ids = np.zeros(n + 1, np.int32)
        if n == 0 or not valid_pose(pose):
            return ids
        v, u, vox = self._lift(depth, intrinsics, pose, masks > 0)
        if len(vox) == 0:
            return ids
        _, first, inv = np.unique(_pack(vox), return_index=True, return_inverse=True)
        # One mask per voxel per view: the one with most pixels in it.
        pair, pixels = np.unique(inv.astype(np.int64) * (n + 1) + masks[v, u], return_counts=True)
        voxel_of, mask_of = pair // (n + 1), pair % (n + 1)
        order = np.lexsort((-pixels, voxel_of))
        best = order[np.r_[True, voxel_of[order][1:] != voxel_of[order][:-1]]]
        vox_mask = mask_of[best]  # distinct voxel j belongs to mask vox_mask[j]
        vox = vox[first]
        self._allocate(vox)  # first: past the budget it raises before matching or merging changes anything
        owner = self._owners(vox)
        size = np.bincount(self._live_owners(), minlength=len(self._parent))
        voxels_of_mask = np.bincount(vox_mask, minlength=n + 1)
        seen = owner > 0
        link, overlap = np.unique(vox_mask[seen].astype(np.int64) * len(self._parent) + owner[seen],
                                  return_counts=True)
        link_mask, link_inst = link // len(self._parent), link % len(self._parent)
        cfg = self.cfg
        for k in range(1, n + 1):
            if voxels_of_mask[k] < cfg.min_voxels:
                continue
            sel = link_mask == k
            inst, ov = link_inst[sel], overlap[sel]
            share = ov / np.minimum(voxels_of_mask[k], size[inst])
            match = share >= cfg.match_overlap
            if not match.any():
                ids[k] = self._new_instance()
                continue
            target = self._find(int(inst[match][np.argmax(ov[match])]))
            for other in inst[(share >= cfg.merge_overlap)]:
                root = self._find(int(other))
                if root != target:
                    self._parent[root] = target
            ids[k] = target
        ids = self.roots()[ids]
        self._vote(vox[ids[vox_mask] > 0], ids[vox_mask][ids[vox_mask] > 0])
        self.keyframes += 1
        return ids

    def _live_owners(self) -> np.ndarray:
        """Resolved instance of every voxel that holds one."""
        held = self._count[: self.num_blocks * self._vpb] > 0
        return self.roots()[self._owner[: self.num_blocks * self._vpb][held]]

    def _vote(self, voxels: np.ndarray, inst: np.ndarray) -> None:
        """One view's streaming majority vote: each voxel (distinct, its block allocated) seen as instance inst."""
        if len(voxels) == 0:
            return
        rows, _ = self._rows(voxels)  # allocated by lift()
        current = self.roots()[self._owner[rows]]
        count = self._count[rows].astype(np.int32)
        same = (current == inst) & (count > 0)
        count = np.where(same, np.minimum(count + 1, _COUNT_MAX), count - 1)
        take = count <= 0
        self._owner[rows] = np.where(take, inst, current)
        self._count[rows] = np.where(take, 1, count).astype(np.uint16)

    # ------------------------------------------------------------------ reading

    @property
    def num_instances(self) -> int:
        """Instances that hold at least one voxel."""
        return int(np.unique(self._live_owners()).size)

    def instance_voxels(self) -> dict[int, int]:
        """Voxels held per (resolved) instance."""
        ids, counts = np.unique(self._live_owners(), return_counts=True)
        return dict(zip(ids.tolist(), counts.tolist(), strict=True))

    def instances_at(self, points: np.ndarray) -> np.ndarray:
        """(N,) int32 resolved instance of the voxel each world point (N, 3) falls in (voxel round(p / voxel_size),
        as lifting takes it), 0 where no voxel or no instance is."""
        voxels = np.rint(np.asarray(points, np.float64) / self.cfg.voxel_size).astype(np.int64)
        return self._owners(voxels.reshape(-1, 3))

    def instance_classes(self, tsdf: SemanticTSDF) -> np.ndarray:
        """Class of every instance id (index = id, 0 = none): the majority of the map's voxel classes (each
        voxel's argmax, label 0 not voting) over the instance's voxels; 0 for an instance the map has no vote on."""
        if tsdf.cfg.voxel_size != self.cfg.voxel_size or tsdf.cfg.block_resolution != self.cfg.block_resolution:
            raise ValueError(f"instance layer voxel {self.cfg.voxel_size:g} m does not match the map's "
                             f"{tsdf.cfg.voxel_size:g} m")
        n_ids = len(self._parent)
        used = self.num_blocks * self._vpb
        rows = np.flatnonzero(self._count[:used] > 0)
        inst = self.roots()[self._owner[rows]]
        map_rows, found = tsdf.voxel_rows(self._voxel_coords(rows))
        label = np.zeros(len(rows), np.int64)
        label[found] = tsdf.voxel_labels()[map_rows[found]]
        votes = np.bincount(inst.astype(np.int64) * NUM_CLASSES + label, minlength=n_ids * NUM_CLASSES)
        votes = votes.reshape(n_ids, NUM_CLASSES)
        votes[:, 0] = 0
        classes = np.where(votes.max(1) > 0, votes.argmax(1), 0).astype(np.uint8)
        return classes[self.roots()]

    def paint(self, masks: np.ndarray, ids: np.ndarray, classes: np.ndarray, base: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
        """Y^IR3D of a lifted keyframe: each mask (masks, ids as lift() took and returned them) painted with
        its instance's class over `base` (Y^MC). Returns (labels, the pixels an instance painted)."""
        per_mask = classes[self.roots()[ids]]
        per_mask[0] = 0
        painted = per_mask[np.asarray(masks, np.int64)]
        hit = painted > 0
        return np.where(hit, painted, base).astype(np.uint8), hit

    def render(self, depth: np.ndarray, intrinsics: CameraIntrinsics, pose: np.ndarray | None, classes: np.ndarray,
               base: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Y^IR3D from any pose: each pixel lifted through `depth` (a depth rendered from the map) takes the class
        of its voxel's instance, over `base`. Returns (labels, the pixels an instance painted)."""
        base = np.asarray(base)
        hit = np.zeros(base.shape, bool)
        if not valid_pose(pose) or self.num_blocks == 0:
            return base.copy(), hit
        v, u, vox = self._lift(depth, intrinsics, pose, np.ones(base.shape, bool))
        cls = classes[self._owners(vox)]
        keep = cls > 0
        out = base.copy()
        out[v[keep], u[keep]] = cls[keep]
        hit[v[keep], u[keep]] = True
        return out, hit

    # ------------------------------------------------------------------ files

    def save(self, path: str | Path) -> Path:
        """Write the config, the used blocks, owners, counters and the union-find table to one .npz file, atomically."""
        used = self.num_blocks * self._vpb
        meta = {"kind": _FILE_KIND, "format": _FILE_FORMAT, "config": self.cfg.to_dict(), "keyframes": self.keyframes}
        return write_npz(path, meta, {"coords": self._coords[: self.num_blocks], "owner": self._owner[:used],
                                      "count": self._count[:used], "parent": self._parent})

    @classmethod
    def load(cls, path: str | Path) -> InstanceLayer:
        """Read a file written by save(). Raises InputError (one line) for a missing, truncated or foreign file."""
        def check(meta: dict) -> None:
            if (meta.get("kind"), meta.get("format")) != (_FILE_KIND, _FILE_FORMAT):
                raise ValueError(f"kind {meta.get('kind')!r} format {meta.get('format')!r}, expected "
                                 f"{_FILE_KIND!r} format {_FILE_FORMAT}")

        invalid = "not a valid"
        meta, arrays = read_npz(path, ("coords", "owner", "count", "parent"), "instance layer file", check, invalid)
        try:
            layer = cls(InstanceConfig(**meta["config"]))
            layer._restore(**arrays, keyframes=int(meta.get("keyframes", 0)))
        except (ValueError, TypeError, KeyError, AttributeError, InstanceMemoryError) as e:
            raise InputError(f"{path}: {invalid} instance layer file ({type(e).__name__}: {e})") from None
        return layer

    def _restore(self, coords: np.ndarray, owner: np.ndarray, count: np.ndarray, parent: np.ndarray,
                 keyframes: int) -> None:
        """Take the arrays save() wrote, after checking that they form a layer (ValueError naming what does not)."""
        n = coords.shape[0] if coords.ndim == 2 else -1
        expected = {"coords": (coords, np.int32, (n, 3)), "owner": (owner, np.int32, (n * self._vpb,)),
                    "count": (count, np.uint16, (n * self._vpb,)), "parent": (parent, np.int32, (max(len(parent), 1),))}
        for name, (arr, dtype, shape) in expected.items():
            if arr.dtype != dtype or arr.shape != shape:
                raise ValueError(f"array {name} is {arr.dtype}{arr.shape}, expected {np.dtype(dtype)}{shape}")
        if parent[0] != 0 or parent.min() < 0 or parent.max() >= len(parent) or owner.min(initial=0) < 0 \
                or owner.max(initial=0) >= len(parent):
            raise ValueError(f"instance ids outside 0..{len(parent) - 1}, or id 0 not its own root")
        if n > self.max_blocks:
            raise ValueError(f"{n} blocks, more than its memory budget holds ({self.max_blocks})")
        if coords.size and not (-_KEY_OFFSET <= coords.min() and coords.max() < _KEY_OFFSET):
            raise ValueError("block coordinates out of range")
        keys = _pack(coords)
        order = np.argsort(keys, kind="stable")
        if np.any(np.diff(keys[order]) == 0):
            raise ValueError("a block is stored twice")
        self._parent = _flatten(parent)
        self._coords, self._owner, self._count = coords, owner, count
        self._keys, self._key_slot = keys[order], order.astype(np.int64)
        self._capacity = self.num_blocks = n
        self.keyframes = keyframes
