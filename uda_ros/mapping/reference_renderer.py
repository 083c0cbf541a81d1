"""The reference implementation's Y^MC renderer, re-implemented for side-by-side comparison.

It works on the extracted mesh instead of the volume:
1. marching cubes on the TSDF (Open3D extract_triangle_mesh), each vertex labelled with the
   argmax of the class evidence of the voxel nearest to it (0 if that voxel has none);
2. Open3D RaycastingScene rays only through every 4th pixel in u and v (pixels (4i, 4j)); a
   hit takes the label of the hit triangle's vertex with the largest barycentric weight, and
   the hit distance as depth;
3. every other pixel copies its nearest cast pixel (nearest-neighbour upsampling); pixels still
   without a label are filled as RenderConfig.fill asks, as LabelRenderer does.
The mesh and its ray-casting scene are rebuilt lazily when the map has integrated new frames.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import open3d as o3d
import open3d.core as o3c

from uda_ros.frames import CameraIntrinsics
from uda_ros.mapping.config import RenderConfig
from uda_ros.mapping.label_renderer import RenderResult
from uda_ros.mapping.semantic_tsdf import SemanticTSDF, valid_pose


class ReferenceRenderer:
    """Mesh + stride-4 ray casting + nearest-neighbour fill; same render() API as LabelRenderer."""

    STRIDE = 4

    def __init__(self, tsdf: SemanticTSDF, cfg: RenderConfig = RenderConfig()) -> None:
        self.tsdf = tsdf
        self.cfg = cfg
        self._scene: o3d.t.geometry.RaycastingScene | None = None
        self._triangle_labels: np.ndarray | None = None  # (T, 3) vertex labels per triangle
        self._built_for: tuple[int, int] | None = None

    def build(self) -> None:
        """Extract the labelled mesh and its ray-casting scene from the current map."""
        tsdf = self.tsdf
        self._built_for = (tsdf.frames_integrated, tsdf.grid_generation)
        self._scene, self._triangle_labels = None, None
        vertices, triangles, vertex_labels = tsdf.labeled_mesh()
        if len(triangles) == 0:
            return
        self._triangle_labels = vertex_labels[triangles]
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(o3c.Tensor(vertices.astype(np.float32)), o3c.Tensor(triangles.astype(np.uint32)))
        self._scene = scene

    def render(self, intrinsics: CameraIntrinsics, pose: np.ndarray | None) -> RenderResult:
        if (self.tsdf.frames_integrated, self.tsdf.grid_generation) != self._built_for:
            self.build()
        if not valid_pose(pose) or self._scene is None:
            return replace(RenderResult.empty(intrinsics), confidence=None)  # this renderer gives none
        s = self.STRIDE
        us = np.arange(0, intrinsics.width, s, dtype=np.float64)
        vs = np.arange(0, intrinsics.height, s, dtype=np.float64)
        u, v = np.meshgrid(us, vs)
        dirs_cam = np.stack([(u - intrinsics.cx) / intrinsics.fx, (v - intrinsics.cy) / intrinsics.fy, np.ones_like(u)], -1)
        dirs = dirs_cam.reshape(-1, 3) @ pose[:3, :3].T  # camera z-component 1: t_hit is depth
        rays = np.concatenate([np.broadcast_to(pose[:3, 3], dirs.shape), dirs], 1).astype(np.float32)
        hit = self._scene.cast_rays(o3c.Tensor(rays))
        t = hit["t_hit"].numpy()
        ok = np.isfinite(t) & (t >= self.tsdf.cfg.depth_min) & (t <= self.tsdf.cfg.depth_max)
        prim = np.where(ok, hit["primitive_ids"].numpy(), 0).astype(np.int64)
        bary_uv = hit["primitive_uvs"].numpy()
        bary = np.stack([1.0 - bary_uv[:, 0] - bary_uv[:, 1], bary_uv[:, 0], bary_uv[:, 1]], 1)
        corner = bary.argmax(1)
        sparse_labels = np.where(ok, self._triangle_labels[prim, corner], 0).astype(np.uint8).reshape(u.shape)
        sparse_depth = np.where(ok, t, 0.0).astype(np.float32).reshape(u.shape)
        # Nearest cast pixel of every pixel: index round(x / s), clipped to the cast grid.
        rows = np.minimum((np.arange(intrinsics.height) + s // 2) // s, len(vs) - 1)
        cols = np.minimum((np.arange(intrinsics.width) + s // 2) // s, len(us) - 1)
        return RenderResult.from_hits(sparse_labels[np.ix_(rows, cols)], sparse_depth[np.ix_(rows, cols)], self.cfg.fill)
