"""Instance-aware refinement of Y^MC into Y^IR (paper section III-C).

Every mask of the promptable segmenter takes the majority Y^MC class of its pixels (class 0 is
ignored; a mask without any labelled pixel changes nothing) and paints it over the whole mask,
starting from Y^MC. Votes are always counted on the unmodified Y^MC.

* grid: masks are painted by descending area, so small masks (details) are applied last and survive.
* informed: masks are first made disjoint (each pixel belongs to at most one mask): a pixel claimed
  by several masks goes to the mask whose prompt's own Y^MC component holds it, otherwise to the
  smallest claiming mask; the order of painting then does not matter.

An optional confidence filter (``min_majority``, off by default as in the paper) skips masks whose
majority class covers less than that fraction of the mask's labelled pixels: such masks probably
straddle two instances.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uda_ros.constants import NUM_CLASSES
from uda_ros.refine.prompts import Prompts, grid_prompts, informed_prompts
from uda_ros.refine.segmenters.base import PromptableSegmenter


@dataclass(frozen=True)
class RefineConfig:
    """Refinement parameters: d (grid_spacing, px), a (min_area_frac of the image), confidence filter."""

    grid_spacing: int = 32
    min_area_frac: float = 0.001
    # Optional confidence filter; 0 and 0 (the default) is the paper's plain rule: skip a mask whose
    # majority class covers less than min_majority of its labelled pixels (it probably straddles two
    # instances), or whose labelled (non-0) Y^MC pixels are less than min_labelled of its area (a hole
    # voted by its rim). Decided on the held-out source rooms 50-54 with dense Y^MC (docs/REFINEMENT.md):
    # the plain rule is 3.5 (grid) and 2.7 (informed) points better there, in all five rooms.
    min_majority: float = 0.0
    min_labelled: float = 0.0


def mask_votes(y_mc: np.ndarray, masks: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per mask: majority class (ignoring 0), its pixel count and the mask's labelled pixel count."""
    n = masks.shape[0]
    y = np.asarray(y_mc).ravel().astype(np.int64)
    classes = max(NUM_CLASSES, int(y.max()) + 1) if y.size else NUM_CLASSES
    mi, pix = np.nonzero(masks.reshape(n, -1))
    counts = np.bincount(mi * classes + y[pix], minlength=n * classes).reshape(n, classes)
    counts[:, 0] = 0
    return counts.argmax(axis=1), counts.max(axis=1), counts.sum(axis=1)


def refine_labels(
    y_mc: np.ndarray,
    masks: np.ndarray,
    *,
    order: str = "area_desc",
    min_majority: float = 0.0,
    min_labelled: float = 0.0,
) -> np.ndarray:
    """Y^IR from Y^MC and (N, H, W) bool masks; order "area_desc" (grid) or "given" (disjoint masks)."""
    y_mc = np.asarray(y_mc)
    masks = np.asarray(masks, dtype=bool)
    if masks.ndim != 3 or masks.shape[1:] != y_mc.shape:
        raise ValueError(f"masks {masks.shape} do not match the label image {y_mc.shape}")
    out = y_mc.copy()
    n = masks.shape[0]
    if n == 0:
        return out
    if order == "area_desc":
        idx = np.argsort(-masks.reshape(n, -1).sum(axis=1), kind="stable")
    elif order == "given":
        idx = np.arange(n)
    else:
        raise ValueError(f"order must be 'area_desc' or 'given', got {order!r}")
    # A repeated mask (many grid points in one region) only matters where it is painted last.
    packed = np.packbits(masks.reshape(n, -1), axis=1)
    seen: set[bytes] = set()
    last = []
    for i in idx[::-1]:
        key = packed[i].tobytes()
        if key not in seen:
            seen.add(key)
            last.append(i)
    idx = np.array(last[::-1], dtype=np.int64)
    major, support, labelled = mask_votes(y_mc, masks[idx])
    area = masks[idx].reshape(idx.size, -1).sum(axis=1)
    use = (labelled > 0) & (support >= min_majority * labelled) & (labelled >= min_labelled * area)
    for i, cls in zip(idx[use], major[use], strict=True):
        out[masks[i]] = cls
    return out


def disjoint_masks(masks: np.ndarray, prompts: Prompts | None = None) -> np.ndarray:
    """Each pixel kept in at most one mask: the prompt's own component first, then the smallest mask."""
    masks = np.asarray(masks, dtype=bool)
    n = masks.shape[0]
    if n <= 1:
        return masks.copy()
    area = masks.reshape(n, -1).sum(axis=1)
    rank = np.empty(n, dtype=np.int32)
    rank[np.argsort(area, kind="stable")] = np.arange(n, dtype=np.int32)  # 0 = smallest
    out = masks.copy()
    multi = masks.sum(axis=0) > 1  # only pixels claimed twice or more need an owner
    if not multi.any():
        return out
    sub = masks[:, multi]
    key = np.where(sub, rank[:, None], np.int32(2 * n))
    if prompts is not None and prompts.components is not None and prompts.component_ids is not None:
        own = sub & (prompts.components[multi][None, :] == prompts.component_ids[:, None])
        key = np.where(own, key - n, key)
    owner = key.argmin(axis=0)
    out[:, multi] = owner[None, :] == np.arange(n)[:, None]
    return out


def refine_grid(
    rgb: np.ndarray,
    y_mc: np.ndarray,
    segmenter: PromptableSegmenter,
    cfg: RefineConfig = RefineConfig(),
    **frame_kw,
) -> np.ndarray:
    """Y^IR with grid point prompts every cfg.grid_spacing pixels; frame_kw: depth, intrinsics, instance_gt."""
    prompts = grid_prompts(y_mc.shape[0], y_mc.shape[1], cfg.grid_spacing)
    masks = segmenter.segment(rgb, prompts, **frame_kw)
    return refine_labels(y_mc, masks, order="area_desc", min_majority=cfg.min_majority, min_labelled=cfg.min_labelled)


def refine_informed(
    rgb: np.ndarray,
    y_mc: np.ndarray,
    segmenter: PromptableSegmenter,
    cfg: RefineConfig = RefineConfig(),
    masks: np.ndarray | None = None,
    **frame_kw,
) -> np.ndarray:
    """Y^IR with one box + point prompt per Y^MC component larger than cfg.min_area_frac of the image; masks:
    informed_masks() of this frame when made already (the 3D instance layer lifts the same ones)."""
    if masks is None:
        masks = informed_masks(rgb, y_mc, segmenter, cfg, **frame_kw)
    return refine_labels(y_mc, masks, order="given", min_majority=cfg.min_majority, min_labelled=cfg.min_labelled)


def informed_masks(
    rgb: np.ndarray,
    y_mc: np.ndarray,
    segmenter: PromptableSegmenter,
    cfg: RefineConfig = RefineConfig(),
    **frame_kw,
) -> np.ndarray:
    """(N, H, W) disjoint masks of the informed prompts (one per Y^MC component), as refine_informed paints them."""
    prompts = informed_prompts(y_mc, cfg.min_area_frac)
    if len(prompts) == 0:
        return np.zeros((0, *np.shape(y_mc)), bool)
    return disjoint_masks(segmenter.segment(rgb, prompts, **frame_kw), prompts)
