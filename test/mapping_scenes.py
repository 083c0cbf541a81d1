"""A tiny synthetic RGB-D scene for the mapping tests and benchmark (independent of uda_ros.sim).

A closed box room (floor, ceiling, four walls) with a few axis-aligned boxes as objects, each
surface carrying an NYU40 id. Depth and labels are rendered exactly with Open3D's
RaycastingScene using the project's camera convention: pose = T_world_camera, optical frame
(x right, y down, z forward), pixel (u, v) has ray ((u - cx)/fx, (v - cy)/fy, 1) in the camera.
World frame: z up, floor at z = 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d

from uda_ros.constants import NYU40_ID, colorize
from uda_ros.frames import CameraIntrinsics, Frame

DEFAULT_INTRINSICS = CameraIntrinsics(320, 240, 288.0, 288.0, 159.5, 119.5)


@dataclass(frozen=True)
class Box:
    """Axis-aligned box (min corner, max corner, metres) with one NYU40 class for all its faces."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    nyu40: int


def room_boxes(size: tuple[float, float, float] = (6.0, 5.0, 2.8), slab: float = 0.1) -> list[Box]:
    """The room shell as six slabs plus furniture; the room interior spans [0, size]."""
    sx, sy, sz = size
    n = NYU40_ID
    return [
        Box((-slab, -slab, -slab), (sx + slab, sy + slab, 0.0), n["floor"]),
        Box((-slab, -slab, sz), (sx + slab, sy + slab, sz + slab), n["ceiling"]),
        Box((-slab, -slab, 0.0), (0.0, sy + slab, sz), n["wall"]),
        Box((sx, -slab, 0.0), (sx + slab, sy + slab, sz), n["wall"]),
        Box((0.0, -slab, 0.0), (sx, 0.0, sz), n["wall"]),
        Box((0.0, sy, 0.0), (sx, sy + slab, sz), n["wall"]),
        Box((0.0, 0.0, 0.0), (0.6, 1.8, 1.0), n["cabinet"]),
        Box((2.4, 2.0, 0.0), (3.6, 2.8, 0.75), n["table"]),
        Box((4.0, 3.2, 0.0), (6.0, 5.0, 0.55), n["bed"]),
        Box((1.5, 4.7, 0.0), (3.0, 5.0, 2.0), n["bookshelf"]),
        Box((4.6, 0.2, 0.0), (5.2, 0.8, 0.9), n["chair"]),
        Box((2.0, 0.0, 1.2), (3.2, 0.08, 2.0), n["picture"]),
    ]


class SyntheticRoom:
    """Ray-cast ground truth (depth, NYU40 labels) of a box room at any camera pose."""

    def __init__(self, boxes: list[Box] | None = None, size: tuple[float, float, float] = (6.0, 5.0, 2.8)):
        self.size = size
        self.boxes = room_boxes(size) if boxes is None else boxes
        self.scene = o3d.t.geometry.RaycastingScene()
        classes = []
        for box in self.boxes:
            lo, hi = np.asarray(box.lo), np.asarray(box.hi)
            mesh = o3d.geometry.TriangleMesh.create_box(*(hi - lo)).translate(lo)
            self.scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
            classes.append(box.nyu40)
        # geometry id -> class; RaycastingScene reports INVALID_ID (2**32 - 1) for a miss.
        self._class_of_geometry = np.array(classes + [0], dtype=np.uint8)

    def render_boxes(self, intrinsics: CameraIntrinsics, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(depth (H, W) float32 metres along the optical axis, 0 = miss; index of the box each pixel sees, -1 = none)."""
        w, h = intrinsics.width, intrinsics.height
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        dirs_cam = np.stack([(u - intrinsics.cx) / intrinsics.fx, (v - intrinsics.cy) / intrinsics.fy, np.ones_like(u)], -1)
        dirs = dirs_cam.reshape(-1, 3) @ pose[:3, :3].T  # z-component 1 in the camera, so t_hit is depth
        rays = np.concatenate([np.broadcast_to(pose[:3, 3], dirs.shape), dirs], 1).astype(np.float32)
        hit = self.scene.cast_rays(o3d.core.Tensor(rays))
        t = hit["t_hit"].numpy().reshape(h, w)
        gid = hit["geometry_ids"].numpy().astype(np.int64).reshape(h, w)
        miss = ~np.isfinite(t)
        return np.where(miss, 0.0, t).astype(np.float32), np.where(miss, -1, gid)

    def render(self, intrinsics: CameraIntrinsics, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(depth (H, W) float32 metres along the optical axis, 0 = miss; labels (H, W) uint8)."""
        depth, box = self.render_boxes(intrinsics, pose)
        return depth, self._class_of_geometry[box]  # box -1 (a miss) reads the trailing 0

    def trajectory(self, n: int, seed: int = 0) -> list[np.ndarray]:
        """n T_world_camera poses: a loop around the room centre, looking outwards with varying yaw and pitch."""
        rng = np.random.default_rng(seed)
        sx, sy, _ = self.size
        s = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
        centre = np.array([sx / 2, sy / 2])
        pos_xy = centre + np.stack([0.9 * np.cos(s), 0.6 * np.sin(s)], 1) + rng.normal(0, 0.05, (n, 2))
        height = 1.4 + 0.2 * np.sin(3 * s)
        yaw = 2.0 * s + 0.3 * np.sin(5 * s)
        pitch = -0.35 + 0.2 * np.sin(2 * s)
        return [look_pose(np.array([x, y, z]), a, b) for (x, y), z, a, b in zip(pos_xy, height, yaw, pitch, strict=True)]

    def frames(self, n: int, intrinsics: CameraIntrinsics = DEFAULT_INTRINSICS, seed: int = 0):
        """Yield n Frames (rgb = colourised labels, depth, pose, semantic_gt) along trajectory()."""
        for i, pose in enumerate(self.trajectory(n, seed)):
            depth, labels = self.render(intrinsics, pose)
            yield Frame(i * 33_000_000, colorize(labels), depth, intrinsics, pose, semantic_gt=labels)


def look_pose(position: np.ndarray, yaw: float, pitch: float) -> np.ndarray:
    """T_world_camera of an optical-frame camera at position looking along (yaw, pitch), world z up."""
    forward = np.array([np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), np.sin(pitch)])
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    pose = np.eye(4)
    pose[:3, :3] = np.stack([right, down, forward], 1)
    pose[:3, 3] = position
    return pose
