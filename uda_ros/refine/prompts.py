"""Prompts for the promptable instance segmenter (paper section III-C).

Two strategies:

* grid: one point every ``spacing`` pixels, at ``spacing / 2 + k * spacing`` in u and v.
* informed: one prompt per connected component of same-class Y^MC pixels (class 0 excluded,
  8-connectivity) covering more than ``min_area_frac`` of the image. The prompt is the
  component's bounding box (inclusive pixel coordinates ``u0, v0, u1, v1``) plus one point:
  the component's centroid, or, when the centroid pixel does not belong to the component
  (rings, U shapes), the interior pixel of the component closest to the centroid, where
  interior means at least half the component's largest distance to its own border.

Pixel coordinates follow the project convention: pixel (u, v) has coordinate (u, v), u = column.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from skimage.measure import label as label_components


@dataclass(frozen=True)
class Prompts:
    """N prompts of one image.

    points: (N, 2) float (u, v). boxes: (N, 4) float (u0, v0, u1, v1), inclusive, or None for
    point-only prompts. For informed prompts, ``components`` is the (H, W) int32 component label
    image (0 = no component) and ``component_ids[i]`` / ``classes[i]`` are the label in it and the
    Y^MC class of prompt i.
    """

    points: np.ndarray
    boxes: np.ndarray | None = None
    component_ids: np.ndarray | None = None
    classes: np.ndarray | None = None
    components: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.points.shape[0])


def grid_prompts(height: int, width: int, spacing: int = 32) -> Prompts:
    """Point prompts on a regular grid, ``spacing`` pixels apart, half a spacing from the top-left corner."""
    if spacing < 1:
        raise ValueError(f"grid spacing must be >= 1 pixel, got {spacing}")
    us = np.arange(spacing / 2.0, width, spacing)
    vs = np.arange(spacing / 2.0, height, spacing)
    uu, vv = np.meshgrid(us, vs)
    return Prompts(points=np.stack([uu.ravel(), vv.ravel()], axis=1).astype(np.float64))


def informed_prompts(y_mc: np.ndarray, min_area_frac: float = 0.001) -> Prompts:
    """One box + point prompt per same-class Y^MC component larger than ``min_area_frac`` of the image."""
    y = np.asarray(y_mc)
    h, w = y.shape
    # skimage labels neighbours of equal value together: one call gives the per-class components.
    comp = label_components(y.astype(np.int32), background=0, connectivity=2).astype(np.int32)
    n = int(comp.max())
    if n == 0:
        return _empty_informed(comp)

    flat = comp.ravel()
    vv, uu = np.divmod(np.arange(flat.size), w)
    area = np.bincount(flat, minlength=n + 1).astype(np.float64)
    keep = np.flatnonzero(area > min_area_frac * h * w)
    keep = keep[keep > 0]
    if keep.size == 0:
        return _empty_informed(comp)

    cu = np.bincount(flat, weights=uu, minlength=n + 1)[keep] / area[keep]
    cv = np.bincount(flat, weights=vv, minlength=n + 1)[keep] / area[keep]
    slices = ndimage.find_objects(comp)
    boxes = np.array(
        [[s[1].start, s[0].start, s[1].stop - 1, s[0].stop - 1] for s in (slices[k - 1] for k in keep)],
        dtype=np.float64,
    )
    classes = _component_class(y, comp, keep)

    points = np.stack([cu, cv], axis=1)
    ru = np.clip(np.rint(cu).astype(np.int64), 0, w - 1)
    rv = np.clip(np.rint(cv).astype(np.int64), 0, h - 1)
    outside = comp[rv, ru] != keep
    if np.any(outside):
        points[outside] = _interior_points(comp, keep[outside], points[outside])

    # The component map only keeps the prompted components, so 0 means "no prompt's component".
    kept = np.zeros(n + 1, dtype=bool)
    kept[keep] = True
    components = np.where(kept[comp], comp, 0).astype(np.int32)
    return Prompts(points=points, boxes=boxes, component_ids=keep.astype(np.int32), classes=classes, components=components)


def _component_class(y: np.ndarray, comp: np.ndarray, ids: np.ndarray) -> np.ndarray:
    """Class of each component (all its pixels share one Y^MC value)."""
    cls = np.zeros(int(comp.max()) + 1, dtype=y.dtype)
    cls[comp.ravel()] = y.ravel()
    return cls[ids]


def _interior_points(comp: np.ndarray, ids: np.ndarray, centroids: np.ndarray) -> np.ndarray:
    """For each component id: its interior pixel nearest to the given centroid, as (u, v)."""
    # Distance of every pixel to the nearest pixel of another label; the image edge is not a border.
    border = np.zeros(comp.shape, dtype=bool)
    border[:, 1:] |= comp[:, 1:] != comp[:, :-1]
    border[:, :-1] |= comp[:, 1:] != comp[:, :-1]
    border[1:, :] |= comp[1:, :] != comp[:-1, :]
    border[:-1, :] |= comp[1:, :] != comp[:-1, :]
    dist = ndimage.distance_transform_edt(~border)
    out = np.empty_like(centroids)
    for i, (k, (cu, cv)) in enumerate(zip(ids, centroids, strict=True)):
        v, u = np.nonzero(comp == k)
        d = dist[v, u]
        inner = d >= 0.5 * d.max()
        v, u = v[inner], u[inner]
        j = int(np.argmin((u - cu) ** 2 + (v - cv) ** 2))
        out[i] = (u[j], v[j])
    return out


def _empty_informed(comp: np.ndarray) -> Prompts:
    return Prompts(
        points=np.zeros((0, 2)),
        boxes=np.zeros((0, 4)),
        component_ids=np.zeros(0, dtype=np.int32),
        classes=np.zeros(0, dtype=np.uint8),
        components=np.zeros_like(comp),
    )
