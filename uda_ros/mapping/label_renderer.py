"""Y^MC: the class of the map surface a camera sees, at full resolution, by ray casting the TSDF.

For each pixel, Open3D's VoxelBlockGrid.ray_cast marches the ray (pixel (u, v) -> direction
((u - cx)/fx, (v - cy)/fy, 1), the project's convention) to the first zero crossing of the TSDF
among voxels with weight >= MapConfig.min_weight, and reports the 8 voxels around the hit with
their trilinear interpolation weights. The pixel's label is a trilinear-weighted vote of those
voxels' labels (each voxel's argmax class; voxels without evidence do not vote): the class
with the largest summed weight wins. No hit, or no voted voxel with evidence, is a pixel without
a map hit: with fill "nearest" (the default, as the paper's reference renderer makes Y^MC dense)
it takes the class of the nearest pixel that has one; with fill "none" it stays 0.

Beside the label, each pixel gets a confidence (RenderResult.confidence, uint8, 0 = none .. 255 =
certain): the trilinear weights of the voting voxels that agree with the pixel's label, times their
vote margin (mapping/voxel_confidence.py), over the weights of all voting voxels; so disagreeing
neighbours lower it too. Filled pixels take their source pixel's value; pixels without any, 0.

Only the allocated blocks in the view frustum are passed to the ray cast (they seed Open3D's
coarse depth-range map), after SemanticTSDF.ensure_range_fragments has sized Open3D's buffer for
them (an Open3D 0.20 bug otherwise corrupts memory; see docs/MAPPING.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import open3d.core as o3c

from uda_ros.frames import CameraIntrinsics
from uda_ros.mapping.config import RenderConfig
from uda_ros.mapping.semantic_tsdf import SemanticTSDF, rigid_inverse, valid_pose
from uda_ros.mapping.voxel_confidence import vote_margin


@dataclass
class RenderResult:
    """labels (H, W) uint8 NYU40 ids (0 = no information); depth (H, W) float32 metres (0 = no hit);
    hit (H, W) bool: the label came from a real map hit (not from the fill); confidence (H, W) uint8
    0 = none .. 255 = certain, filled like labels (None: the renderer gives none, ReferenceRenderer)."""

    labels: np.ndarray
    depth: np.ndarray
    hit: np.ndarray
    confidence: np.ndarray | None = None

    @classmethod
    def empty(cls, intrinsics: CameraIntrinsics) -> RenderResult:
        shape = (intrinsics.height, intrinsics.width)
        return cls(np.zeros(shape, np.uint8), np.zeros(shape, np.float32), np.zeros(shape, bool),
                   np.zeros(shape, np.uint8))

    @classmethod
    def from_hits(cls, labels: np.ndarray, depth: np.ndarray, fill: str,
                  confidence: np.ndarray | None = None) -> RenderResult:
        """labels with 0 where there is no hit (and their confidence), filled as `fill` (RenderConfig.fill) asks."""
        hit = labels > 0
        if fill == "nearest":
            source = nearest_hit(hit)
            if source is not None:
                labels = labels[hit][source]
                confidence = None if confidence is None else confidence[hit][source]
        return cls(labels, depth, hit, confidence)


def nearest_hit(hit: np.ndarray) -> np.ndarray | None:
    """(H, W) index into image[hit] of each pixel's nearest pixel inside `hit` (None: all or no pixels hit).

    OpenCV's 5x5 chamfer distance transform with pixel labels (0.5 ms at 320x240, against 3 ms for
    scipy's exact Euclidean one); it numbers the seed pixels in raster order, so label k is the k-th
    hit pixel of the image. Where two hits are almost equally near, the chamfer metric may pick the
    other one.
    """
    if hit.all() or not hit.any():
        return None
    _, nearest = cv2.distanceTransformWithLabels((~hit).astype(np.uint8), cv2.DIST_L2, 5,
                                                 labelType=cv2.DIST_LABEL_PIXEL)
    return nearest - 1


def fill_nearest(labels: np.ndarray, hit: np.ndarray) -> np.ndarray:
    """Every pixel outside `hit` takes the label of its nearest pixel inside it (no hit at all: unchanged)."""
    source = nearest_hit(hit)
    return labels if source is None else labels[hit][source]


def agreeing_confidence(lab: np.ndarray, weights: np.ndarray, winner: np.ndarray, margin: np.ndarray) -> np.ndarray:
    """(N,) uint8 pixel confidence from (8, N) voting labels (0 = no vote), weights and voxel vote margins
    (uint8): the margin-weighted share of the vote that agrees with the pixel's label `winner`."""
    w = weights.astype(np.float32) * (lab > 0)
    total = w.sum(0)
    agree = (w * (lab == winner)) * margin
    return np.rint(agree.sum(0) / np.maximum(total, np.float32(1e-12))).astype(np.uint8)


def trilinear_vote(labels: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """(..., 8) neighbour labels (0 = no evidence) and weights -> (...) label with the largest summed weight."""
    lab = np.ascontiguousarray(labels.reshape(-1, 8).T)
    return vote_neighbour_major(lab, weights.reshape(-1, 8).T).reshape(labels.shape[:-1])


def vote_neighbour_major(lab: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """trilinear_vote on (8, N) arrays (lab: C-contiguous, modified). Ties go to the smaller label id.

    Neighbour-major layout: numpy reduces across 8 contiguous rows far faster than along a
    trailing axis of length 8. Pixels whose voting neighbours share one label (most) take it
    directly; two labels are compared directly; only pixels with three or more labels need a
    per-class histogram.
    """
    lab *= np.ascontiguousarray(weights > 0)  # multiplying by a mask is ~10x faster than masked assignment
    hi = lab.max(0)
    lo = np.where(lab > 0, lab, np.uint8(255)).min(0)
    out = hi  # one label among the voting neighbours (or none): that label (or 0)
    mixed = np.flatnonzero((hi != lo) & (hi > 0))
    if mixed.size == 0:
        return out
    lm, h, low = lab[:, mixed], hi[mixed], lo[mixed]
    wm = weights[:, mixed].astype(np.float32) * (lm > 0)
    out[mixed] = np.where((wm * (lm == low)).sum(0) >= (wm * (lm == h)).sum(0), low, h)
    many = np.flatnonzero(((lm != h) & (lm != low) & (lm > 0)).any(0))
    if many.size:
        n_bins = int(h[many].max()) + 1
        bins = np.arange(many.size)[None, :] * n_bins + lm[:, many]
        score = np.bincount(bins.ravel(), weights=wm[:, many].ravel(), minlength=many.size * n_bins)
        score = score.reshape(many.size, n_bins)
        score[:, 0] = -1.0  # label 0 collects the non-voters
        out[mixed[many]] = score.argmax(1)
    return out


def range_map_down_factor(width: int, height: int) -> int:
    """The coarsest of LabelRenderer.RANGE_MAP_DOWN_FACTORS that divides both image sides.

    Open3D 0.20's ray cast leaves the pixel rows (columns) past the last whole range-map cell
    without a depth range and marches them through uninitialised memory: at 80x60 with factor 8
    (60 / 8 = 7.5 cells) renders hung in ray_cast, or not, from run to run.
    """
    return next(d for d in LabelRenderer.RANGE_MAP_DOWN_FACTORS if width % d == 0 and height % d == 0)


class LabelRenderer:
    """Renders Y^MC (labels + depth) from a SemanticTSDF at any pose; reads the map live (no copy)."""

    RANGE_MAP_DOWN_FACTORS = (8, 4, 2, 1)  # Open3D's coarse depth-range map; 8 measured fastest at 320x240
    _FRAGMENT_SIZE = 16  # Open3D EstimateRange cuts a block's rectangle on the range map into 16x16 tiles

    def __init__(self, tsdf: SemanticTSDF, cfg: RenderConfig = RenderConfig()) -> None:
        self.tsdf = tsdf
        self.cfg = cfg

    def neighbour_margin(self, index: np.ndarray) -> np.ndarray:
        """vote_margin of the voxels at `index` (any shape), each distinct voxel scored once: the few
        thousand voxels a view sees, not the whole map, which changes with every frame in the graph."""
        seen = np.zeros(self.tsdf.voxel_labels().size, bool)
        seen[index] = True
        rows = np.flatnonzero(seen)
        margin = np.zeros(seen.size, np.uint8)
        margin[rows] = vote_margin(self.tsdf, rows)
        return margin[index]

    def _frustum_blocks(self, intrinsics: CameraIntrinsics, extrinsic: np.ndarray) -> np.ndarray:
        """Allocated blocks whose bounding sphere meets the view frustum (near 0, far depth_max)."""
        cfg = self.tsdf.cfg
        block_size = cfg.voxel_size * cfg.block_resolution
        keys = self.tsdf.active_block_coords().numpy()
        centre = (keys.astype(np.float64) + 0.5) * block_size @ extrinsic[:3, :3].T + extrinsic[:3, 3]
        radius = block_size * math.sqrt(3) / 2
        k = intrinsics
        # Inward normals of the four side planes through the optical centre and the image border pixels.
        normals = np.array(
            [[1.0, 0.0, k.cx / k.fx], [-1.0, 0.0, (k.width - 1 - k.cx) / k.fx], [0.0, 1.0, k.cy / k.fy], [0.0, -1.0, (k.height - 1 - k.cy) / k.fy]]
        )
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        inside = (centre[:, 2] > -radius) & (centre[:, 2] < cfg.depth_max + radius) & np.all(centre @ normals.T > -radius, axis=1)
        return np.ascontiguousarray(keys[inside])

    def render(self, intrinsics: CameraIntrinsics, pose: np.ndarray | None) -> RenderResult:
        """Y^MC at T_world_camera pose; an invalid pose or an empty map renders all zeros (nothing to fill from)."""
        if not valid_pose(pose) or self.tsdf.num_blocks == 0:
            return RenderResult.empty(intrinsics)
        cfg = self.tsdf.cfg
        extrinsic = rigid_inverse(np.asarray(pose, dtype=np.float64))
        blocks = self._frustum_blocks(intrinsics, extrinsic)
        if len(blocks) == 0:
            return RenderResult.empty(intrinsics)
        down, frag = range_map_down_factor(intrinsics.width, intrinsics.height), self._FRAGMENT_SIZE
        # Upper bound of Open3D's range-map fragments: every block covering the whole range map.
        per_block = -(-(intrinsics.width // down) // frag) * -(-(intrinsics.height // down) // frag)
        self.tsdf.ensure_range_fragments(len(blocks) * per_block + 1)
        out = self.tsdf.vbg.ray_cast(
            o3c.Tensor(blocks),
            o3c.Tensor(intrinsics.K),
            o3c.Tensor(extrinsic),
            intrinsics.width,
            intrinsics.height,
            ["depth", "index", "interp_ratio"],
            1.0,
            cfg.depth_min,
            cfg.depth_max,
            cfg.min_weight,
            cfg.truncation_voxels,
            down,
        )
        depth = out["depth"].numpy()[..., 0]
        # index/interp_ratio are 0 where Open3D found no neighbour, so such entries get no weight.
        index = out["index"].numpy().reshape(-1, 8).T
        weights = out["interp_ratio"].numpy().reshape(-1, 8).T
        neighbours = np.ascontiguousarray(self.tsdf.voxel_labels()[index])
        labels = vote_neighbour_major(neighbours, weights)  # leaves neighbours 0 where they did not vote
        confidence = agreeing_confidence(neighbours, weights, labels, self.neighbour_margin(index))
        shape = (intrinsics.height, intrinsics.width)
        labels, confidence = labels.reshape(shape), confidence.reshape(shape)
        labels[depth <= 0] = 0
        confidence[labels == 0] = 0
        return RenderResult.from_hits(labels, np.ascontiguousarray(depth), self.cfg.fill, confidence)
