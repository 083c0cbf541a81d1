"""A weights-free promptable segmenter built from the RGB-D frame itself.

Instances in a room are mostly separated by geometry: an object in front of a wall by a depth
discontinuity, furniture standing on the floor by a concave crease, faces of one object by convex
creases; coplanar things (a picture on a wall, a door) only by colour. The segmenter therefore

1. over-segments the image once (cached per image) into surface regions bounded by
   - occlusion edges: neighbours whose inverse depth jumps by more than ``jump`` and by more than
     ``jump_ratio`` times the smaller neighbouring step (so steep but smooth surfaces such as a floor
     seen at a grazing angle are not cut). Inverse depth is used because structured-light noise is
     nearly constant in it;
   - creases: normals (from the bilaterally smoothed depth and the intrinsics) on either side of a
     pixel edge, ``normal_step`` pixels away, differing by more than ``crease_deg``;
   - colour edges: Canny on the blurred Lab image;
   - missing depth: valid and invalid depth pixels never share a region (invalid ones are
     segmented by colour alone);
   - texture: where colour edges are dense (``texture_density`` of the pixels in a
     ``texture_window`` square: stripes, speckle, prints, rows of books) the edges are the surface's
     pattern, not instance borders. Such a zone is one surface to the colour cue: its border against
     untextured pixels is a cut that nothing grows across, and inside it colour edges do not cut.
     Without this a striped rug on a floor of its light stripes' colour came out as dark stripes
     in a floor region, and the floor's mask painted half the rug as floor.
   Seeds are the connected sets of pixels that touch no cut and have a reliable normal (not within
   ``normal_step`` of an occlusion edge), at least ``min_region_frac`` of the image. They grow, one
   pixel ring per step, into the remaining pixels: first without crossing any cut, then across
   creases and colour edges but never across an occlusion edge; a pixel joins the most similar
   neighbouring region whose mean colour is within ``merge_color`` and whose neighbouring pixel's
   normal is within ``crease_deg`` of its own. What cannot be given away forms its own regions.
2. answers a point prompt with the region holding the point, and a box prompt (with its point) with
   the regions reachable from the point's region over attached (no occlusion edge), convex region
   adjacencies (LCCP's criterion, Stein et al. 2014), keeping only regions that lie mostly
   (``box_inside``) inside the box grown by ``box_margin``; the point's own region is clipped to that
   grown box. Concave adjacencies (object on the floor, object against a wall) are never crossed,
   nor coplanar ones (a picture on a wall is joined to nothing), nor regions below
   ``min_region_frac`` (their normals and centroids are too noisy to bridge two regions).

Over-segmentation only costs refinement some reach, while a mask leaking across two instances
spreads a wrong class by the majority vote, so every threshold errs on the side of cutting.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from uda_ros.frames import CameraIntrinsics
from uda_ros.refine.prompts import Prompts
from uda_ros.refine.segmenters.base import image_key, prompt_pixels


@dataclass(frozen=True)
class GeometricConfig:
    """Thresholds of the RGB-D over-segmentation and of the box-prompt region union."""

    smooth_radius_px: int = 3  # bilateral filter radius on inverse depth (0 = off)
    smooth_sigma: float = 0.004  # bilateral range sigma on inverse depth, 1/m (about 2x the sensor noise)
    fill_holes_px: int = 32  # depth holes up to this area are filled from the nearest valid pixel
    jump: float = 0.008  # inverse-depth step (1/m) that is an occlusion edge: 0.8 cm at 1 m, 7 cm at 3 m
    jump_ratio: float = 3.0  # ... and must exceed this many times the smaller step beside it
    normal_step: int = 2  # pixels between the points whose differences give the normal
    crease_deg: float = 30.0  # normal change across an edge that cuts it
    canny_low: float = 40.0  # Canny hysteresis thresholds on the blurred Lab image (8-bit)
    canny_high: float = 90.0
    blur_sigma: float = 1.0  # Gaussian blur before Canny and colour comparisons
    merge_color: float = 18.0  # max Lab distance of a grown pixel to its region's mean colour
    texture_window: int = 13  # px, square window of the colour-edge density that marks textured surfaces (0 = off)
    texture_density: float = 0.14  # fraction of Canny pixels in that window from which a surface is textured
    texture_min_frac: float = 0.002  # textured zones below this image fraction are ignored
    min_region_frac: float = 0.0005  # regions below this image fraction are grown into neighbours
    grow_iterations: int = 24  # pixel rings a region may grow by, per growing phase
    box_inside: float = 0.9  # fraction of a region that must lie in the (grown) box to join the mask
    box_margin: float = 0.05  # box growth, fraction of its size (plus 2 px) on each side
    convex_min: float = 0.2  # LCCP: join if (n_a - n_b).(c_a - c_b) >= convex_min * |c_a - c_b| (about 1 at a
    # right-angled convex edge, 0 between coplanar regions, -1 at a concave one)
    cache_size: int = 2  # images whose over-segmentation is kept


@dataclass
class _Regions:
    """Over-segmentation of one image and what box prompts need to know about its regions."""

    labels: np.ndarray  # (H, W) int32, 1..R
    count: int
    area: np.ndarray  # (R + 1,) pixels per region
    links: np.ndarray  # (E, 2) region pairs that a box mask may cross (attached and convex)


@dataclass(frozen=True)
class _Cues:
    """The per-pixel cues of one frame that regions grow and link by."""

    #: (H, W, 3) CIE Lab colour, blurred.
    color: np.ndarray
    #: (H, W, 3) unit normals, 0 where normal_ok is False (no depth, or next to an occlusion edge).
    normals: np.ndarray
    normal_ok: np.ndarray
    #: (H, W) smoothed inverse depth, and its depth, 0 where invalid.
    inv_depth: np.ndarray
    depth: np.ndarray


class GeometricSegmenter:
    """Class-agnostic promptable segmenter from depth discontinuities, creases and colour edges."""

    name = "geometric"

    def __init__(self, config: GeometricConfig | None = None, **overrides) -> None:
        self.config = GeometricConfig(**overrides) if config is None else config
        self._cache: OrderedDict[bytes, _Regions] = OrderedDict()

    def segment(
        self,
        rgb: np.ndarray,
        prompts: Prompts,
        *,
        depth: np.ndarray | None = None,
        intrinsics: CameraIntrinsics | None = None,
        instance_gt: np.ndarray | None = None,
    ) -> np.ndarray:
        h, w = rgb.shape[:2]
        regions = self.regions(rgb, depth, intrinsics)
        lab = regions.labels
        u, v = prompt_pixels(prompts, h, w)
        seeds = lab[v, u]
        if prompts.boxes is None:
            return lab[None, :, :] == seeds[:, None, None]
        masks = np.empty((len(prompts), h, w), dtype=bool)
        for i, (seed, box) in enumerate(zip(seeds, prompts.boxes, strict=True)):
            masks[i] = self._box_mask(regions, int(seed), box)
        return masks

    def regions(
        self, rgb: np.ndarray, depth: np.ndarray | None, intrinsics: CameraIntrinsics | None
    ) -> _Regions:
        """The (cached) over-segmentation of one frame."""
        k = (None,) if intrinsics is None else (intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy)
        key = image_key(rgb, depth, np.asarray(k, dtype=np.float64) if intrinsics else None)
        if key in self._cache:
            self._cache.move_to_end(key)
            return self._cache[key]
        regions = _oversegment(rgb, depth, intrinsics, self.config)
        self._cache[key] = regions
        while len(self._cache) > self.config.cache_size:
            self._cache.popitem(last=False)
        return regions

    def _box_mask(self, regions: _Regions, seed: int, box: np.ndarray) -> np.ndarray:
        cfg = self.config
        lab = regions.labels
        h, w = lab.shape
        bu, bv = box[2] - box[0] + 1, box[3] - box[1] + 1
        mu, mv = cfg.box_margin * bu + 2, cfg.box_margin * bv + 2
        u0, u1 = int(max(0, np.floor(box[0] - mu))), int(min(w - 1, np.ceil(box[2] + mu)))
        v0, v1 = int(max(0, np.floor(box[1] - mv))), int(min(h - 1, np.ceil(box[3] + mv)))
        inside = np.bincount(lab[v0 : v1 + 1, u0 : u1 + 1].ravel(), minlength=regions.count + 1)
        member = inside >= cfg.box_inside * np.maximum(regions.area, 1)
        member[0] = False
        member[seed] = True
        a, b = regions.links[:, 0], regions.links[:, 1]
        keep = member[a] & member[b]
        n = regions.count + 1
        graph = coo_matrix((np.ones(int(keep.sum())), (a[keep], b[keep])), shape=(n, n))
        _, comp = connected_components(graph, directed=False)
        chosen = member & (comp == comp[seed])
        mask = chosen[lab]
        if inside[seed] < cfg.box_inside * regions.area[seed]:
            # The point's region reaches far outside the box: trust the box there.
            window = np.zeros_like(mask)
            window[v0 : v1 + 1, u0 : u1 + 1] = True
            mask &= window | (lab != seed)
        return mask


# --------------------------------------------------------------------------------------------------
# Over-segmentation


def _default_intrinsics(h: int, w: int) -> CameraIntrinsics:
    # Without camera info, a ScanNet-like field of view (fx = 0.9 W) gives plausible normals.
    return CameraIntrinsics(w, h, 0.9 * w, 0.9 * w, (w - 1) / 2.0, (h - 1) / 2.0)


def _fill_small_holes(z: np.ndarray, max_area: int) -> np.ndarray:
    invalid = ~(z > 0)
    if not invalid.any() or invalid.all() or max_area <= 0:
        return z
    holes, n = ndimage.label(invalid)
    area = np.bincount(holes.ravel(), minlength=n + 1)
    small = (area <= max_area)[holes] & invalid
    if not small.any():
        return z
    _, (iv, iu) = ndimage.distance_transform_edt(invalid, return_indices=True)
    out = z.copy()
    out[small] = z[iv[small], iu[small]]
    return out


def _jumps(q: np.ndarray, valid: np.ndarray, cfg: GeometricConfig, axis: int) -> np.ndarray:
    """Occlusion edges along one axis: (H, W-1) for axis 1, (H-1, W) for axis 0."""
    d = np.abs(np.diff(q, axis=axis))
    both = valid[:, 1:] & valid[:, :-1] if axis == 1 else valid[1:, :] & valid[:-1, :]
    d = np.where(both, d, np.nan)
    # Steps just before and just after each edge (NaN beyond the image or the valid depth).
    pad = [(0, 0), (0, 0)]
    pad[axis] = (1, 1)
    dp = np.pad(d, pad, constant_values=np.nan)
    before = dp[:, :-2] if axis == 1 else dp[:-2, :]
    after = dp[:, 2:] if axis == 1 else dp[2:, :]
    slope = np.fmin(before, after)
    slope = np.where(np.isnan(slope), 0.0, slope)
    return both & (d > cfg.jump) & (d > cfg.jump_ratio * slope)


def _normals(z: np.ndarray, valid: np.ndarray, intr: CameraIntrinsics, step: int) -> np.ndarray:
    """(H, W, 3) unit normals facing the camera, NaN where the stencil leaves the valid depth."""
    h, w = z.shape
    uu, vv = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    p = np.stack([(uu - intr.cx) / intr.fx * z, (vv - intr.cy) / intr.fy * z, z], axis=-1)
    p[~valid] = np.nan
    s = step
    du = np.full_like(p, np.nan)
    dv = np.full_like(p, np.nan)
    du[:, s:-s] = p[:, 2 * s :] - p[:, : -2 * s]
    dv[s:-s, :] = p[2 * s :, :] - p[: -2 * s, :]
    n = np.cross(dv, du)  # y-down camera: dv x du points towards the camera for a front-facing plane
    norm = np.linalg.norm(n, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        n = n / norm
    flip = np.sum(n * p, axis=-1) > 0
    n[flip] = -n[flip]
    return n


def _creases(n: np.ndarray, n_ok: np.ndarray, cfg: GeometricConfig, axis: int) -> np.ndarray:
    """Edges whose normals ``normal_step`` pixels to either side differ by more than crease_deg.

    The edge between pixels u and u + 1 compares the normals at u - s and u + 1 + s: their stencils
    do not overlap, so a sharp crease is seen with its full angle however smooth the normals are.
    """
    s = cfg.normal_step
    cos_t = np.cos(np.deg2rad(cfg.crease_deg))
    if axis == 0:
        return _creases(n.transpose(1, 0, 2), n_ok.T, cfg, axis=1).T
    h, w = n_ok.shape
    out = np.zeros((h, w - 1), dtype=bool)
    span = w - 1 - 2 * s
    if span > 0:
        a, b = slice(0, span), slice(1 + 2 * s, w)
        both = n_ok[:, a] & n_ok[:, b]
        out[:, s : w - 1 - s] = both & (np.sum(n[:, a] * n[:, b], axis=-1) < cos_t)
    return out


def _components(keep_h: np.ndarray, keep_v: np.ndarray, nodes: np.ndarray) -> np.ndarray:
    """Connected components over the kept 4-neighbour edges among ``nodes``: (H, W) ids 1..R, 0 off-nodes."""
    h, w = nodes.shape
    idx = np.arange(h * w).reshape(h, w)
    kh = keep_h & nodes[:, 1:] & nodes[:, :-1]
    kv = keep_v & nodes[1:, :] & nodes[:-1, :]
    src = np.concatenate([idx[:, :-1][kh], idx[:-1, :][kv]])
    dst = np.concatenate([idx[:, 1:][kh], idx[1:, :][kv]])
    graph = coo_matrix((np.ones(src.size, dtype=np.int8), (src, dst)), shape=(h * w, h * w))
    _, comp = connected_components(graph, directed=False)
    return _relabel(np.where(nodes, comp.reshape(h, w) + 1, 0))[0]


def _relabel(lab: np.ndarray) -> tuple[np.ndarray, int]:
    """Consecutive ids 1..R (0 stays 0)."""
    present = np.bincount(lab.ravel()) > 0
    present[0] = False
    lut = np.cumsum(present).astype(np.int32)
    lut[0] = 0
    return lut[lab], int(lut[-1])


def _oversegment(
    rgb: np.ndarray, depth: np.ndarray | None, intrinsics: CameraIntrinsics | None, cfg: GeometricConfig
) -> _Regions:
    h, w = rgb.shape[:2]
    intr = intrinsics if intrinsics is not None else _default_intrinsics(h, w)

    # --- depth: fill tiny dropouts, smooth in inverse depth (edge-preserving), normals.
    z = np.zeros((h, w), np.float32) if depth is None else np.nan_to_num(np.asarray(depth, np.float32), nan=0.0)
    z = np.where(np.isfinite(z) & (z > 0), z, 0.0).astype(np.float32)
    z = _fill_small_holes(z, cfg.fill_holes_px)
    valid = z > 0
    q = np.where(valid, 1.0 / np.where(valid, z, 1.0), 0.0).astype(np.float32)
    if cfg.smooth_radius_px > 0 and valid.any():
        q = cv2.bilateralFilter(q, 2 * cfg.smooth_radius_px + 1, cfg.smooth_sigma, cfg.smooth_radius_px)
        q = np.where(valid & (q > 0), q, 0.0).astype(np.float32)
        valid &= q > 0
    zs = np.where(valid, 1.0 / np.where(valid, q, 1.0), 0.0).astype(np.float32)

    jump_h = _jumps(q, valid, cfg, axis=1)
    jump_v = _jumps(q, valid, cfg, axis=0)
    # Depth-valid and invalid pixels never join, and growing never crosses an occlusion edge.
    wall_h = jump_h | (valid[:, 1:] != valid[:, :-1])
    wall_v = jump_v | (valid[1:, :] != valid[:-1, :])

    n = _normals(zs, valid, intr, cfg.normal_step)
    near_jump = np.zeros((h, w), dtype=bool)
    near_jump[:, 1:] |= jump_h
    near_jump[:, :-1] |= jump_h
    near_jump[1:, :] |= jump_v
    near_jump[:-1, :] |= jump_v
    k = 2 * cfg.normal_step + 1
    near_jump = cv2.dilate(near_jump.astype(np.uint8), np.ones((k, k), np.uint8)).astype(bool)
    n[near_jump] = np.nan
    n_ok = np.isfinite(n).all(axis=-1) & valid
    n = np.where(n_ok[..., None], n, 0.0)
    crease_h = _creases(n, n_ok, cfg, axis=1)
    crease_v = _creases(n, n_ok, cfg, axis=0)

    # --- colour.
    lab_img = cv2.cvtColor(rgb.astype(np.float32) / 255.0, cv2.COLOR_RGB2LAB)
    if cfg.blur_sigma > 0:
        lab_img = cv2.GaussianBlur(lab_img, (0, 0), cfg.blur_sigma)
    lab8 = np.clip(np.stack([lab_img[..., 0] * 2.55, lab_img[..., 1] + 128, lab_img[..., 2] + 128], -1), 0, 255)
    edges = cv2.Canny(lab8.astype(np.uint8), cfg.canny_low, cfg.canny_high, L2gradient=True) > 0
    textured = _texture_zones(edges, cfg)
    edges &= ~textured
    wall_h |= textured[:, 1:] != textured[:, :-1]
    wall_v |= textured[1:, :] != textured[:-1, :]

    cues = _Cues(color=lab_img, normals=n, normal_ok=n_ok, inv_depth=q, depth=zs)

    # --- seeds: pixels touching no cut at all, connected; the rest is grown from them.
    cut_h = wall_h | crease_h | edges[:, 1:] | edges[:, :-1]
    cut_v = wall_v | crease_v | edges[1:, :] | edges[:-1, :]
    touched = edges.copy()
    touched[:, 1:] |= cut_h
    touched[:, :-1] |= cut_h
    touched[1:, :] |= cut_v
    touched[:-1, :] |= cut_v
    core = ~touched & (n_ok | ~valid)
    lab = _components(~cut_h, ~cut_v, core)
    area = np.bincount(lab.ravel())
    small = area < max(1, int(round(cfg.min_region_frac * h * w)))
    small[0] = True
    lab[small[lab]] = 0

    # --- growing: first within the cuts, then across creases and colour edges (never occlusions).
    # A pattern's pixels are far from its mean colour: inside textured zones colour does not limit growth.
    limit = np.where(textured, np.inf, cfg.merge_color).ravel()
    lab = _grow(lab, cues, cut_h, cut_v, cfg, color_limit=limit)
    lab = _grow(lab, cues, wall_h, wall_v, cfg, color_limit=limit)

    # --- leftovers form their own regions (colour edges and occlusion edges still separate them).
    left = lab == 0
    if left.any():
        extra = _components(~wall_h, ~wall_v, left & ~edges)
        extra[extra > 0] += int(lab.max())
        lab = np.where(left, extra, lab)
        if (lab == 0).any():  # Canny pixels nobody took: join any neighbour across no occlusion edge
            lab = _grow(lab, cues, wall_h, wall_v, cfg, color_limit=np.inf)
        if (lab == 0).any():
            singles = _components(np.zeros_like(wall_h), np.zeros_like(wall_v), lab == 0)
            singles[singles > 0] += int(lab.max())
            lab = np.where(lab == 0, singles, lab)
    lab, count = _relabel(lab)
    area = np.bincount(lab.ravel(), minlength=count + 1)
    links = _region_links(lab, count, cues, intr, jump_h, jump_v, cfg)
    return _Regions(labels=lab, count=count, area=area, links=links)


def _texture_zones(edges: np.ndarray, cfg: GeometricConfig) -> np.ndarray:
    """(H, W) bool: pixels whose ``texture_window`` square holds at least ``texture_density`` Canny pixels.

    A single straight edge fills 1/window of the square, so the density must stay above that
    (0.077 at 13 px) for object borders not to read as texture; 0.14 was chosen on tuning rooms (docs/REFINEMENT.md).
    """
    h, w = edges.shape
    if cfg.texture_window <= 0:
        return np.zeros((h, w), dtype=bool)
    k = cfg.texture_window
    density = cv2.boxFilter(edges.astype(np.float32), -1, (k, k), borderType=cv2.BORDER_REFLECT)
    zones = (density >= cfg.texture_density).astype(np.uint8)
    _, lab, stats, _ = cv2.connectedComponentsWithStats(zones, connectivity=4)
    big = stats[:, cv2.CC_STAT_AREA] >= cfg.texture_min_frac * h * w
    big[0] = False
    return big[lab]


def _grow(
    lab: np.ndarray,
    cues: _Cues,
    wall_h: np.ndarray,
    wall_v: np.ndarray,
    cfg: GeometricConfig,
    color_limit: float | np.ndarray | None = None,
) -> np.ndarray:
    """Give unlabelled pixels (0) to the most similar labelled 4-neighbour, repeatedly.

    A pixel may join a region if its colour is within ``merge_color`` (or its entry of a per-pixel
    ``color_limit``) of the region's mean colour (the mean, not the neighbour, so a chain of blurred
    edge pixels cannot walk across a colour edge), its normal within ``crease_deg`` of the
    neighbour's, and no occlusion edge lies between.
    """
    limit = np.broadcast_to(np.asarray(cfg.merge_color if color_limit is None else color_limit, float), lab.size)
    cos_t = np.cos(np.deg2rad(cfg.crease_deg))
    h, w = lab.shape
    flat = lab.ravel().copy()
    count = int(flat.max())
    if count == 0:
        return lab.copy()
    col = cues.color.reshape(-1, 3)
    nor = cues.normals.reshape(-1, 3)
    nok = cues.normal_ok.ravel()
    qq = cues.inv_depth.ravel()
    cnt = np.bincount(flat, minlength=count + 1).astype(np.float64)
    mean = np.stack([np.bincount(flat, weights=col[:, c], minlength=count + 1) for c in range(3)], 1)
    mean /= np.maximum(cnt, 1)[:, None]
    nbrs = _neighbours(h, w, wall_h, wall_v)
    pending = flat == 0
    todo = np.flatnonzero(pending)
    for _ in range(cfg.grow_iterations):
        if todo.size == 0:
            break
        best = np.full(todo.size, np.inf)
        best_lab = np.zeros(todo.size, dtype=flat.dtype)
        for nb in nbrs:
            j = nb[todo]
            ok = j >= 0
            jj = np.where(ok, j, 0)
            lj = np.where(ok, flat[jj], 0)
            ok &= lj > 0
            if not ok.any():
                continue
            cdist = np.linalg.norm(col[todo] - mean[lj], axis=1)
            both = nok[todo] & nok[jj]
            ndot = np.einsum("ij,ij->i", nor[todo], nor[jj])
            ok &= (cdist <= limit[todo]) & (~both | (ndot >= cos_t))
            score = cdist + np.where(both, (1.0 - ndot) * 100.0, 0.0) + np.abs(qq[todo] - qq[jj]) * 1000.0
            better = ok & (score < best)
            best[better] = score[better]
            best_lab[better] = lj[better]
        grown = best_lab > 0
        if not grown.any():
            break
        new = todo[grown]
        flat[new] = best_lab[grown]
        pending[new] = False
        # Only pixels next to a newly grown one can have a new candidate region.
        near = np.zeros(h * w, dtype=bool)
        for nb in nbrs:
            j = nb[new]
            near[j[j >= 0]] = True
        todo = np.flatnonzero(near & pending)
    return flat.reshape(h, w)


def _neighbours(h: int, w: int, wall_h: np.ndarray, wall_v: np.ndarray) -> list[np.ndarray]:
    """Flat index of each pixel's right, left, lower and upper neighbour; -1 outside or across a wall."""
    idx = np.arange(h * w, dtype=np.int64).reshape(h, w)
    out = []
    for dv, du in ((0, 1), (0, -1), (1, 0), (-1, 0)):
        nb = np.full((h, w), -1, dtype=np.int64)
        if du == 1:
            nb[:, :-1] = np.where(wall_h, -1, idx[:, 1:])
        elif du == -1:
            nb[:, 1:] = np.where(wall_h, -1, idx[:, :-1])
        elif dv == 1:
            nb[:-1, :] = np.where(wall_v, -1, idx[1:, :])
        else:
            nb[1:, :] = np.where(wall_v, -1, idx[:-1, :])
        out.append(nb.ravel())
    return out


def _region_links(
    lab: np.ndarray,
    count: int,
    cues: _Cues,
    intr: CameraIntrinsics,
    jump_h: np.ndarray,
    jump_v: np.ndarray,
    cfg: GeometricConfig,
) -> np.ndarray:
    """Region pairs a box mask may cross: mostly attached (no occlusion edge) and convex."""
    z, n, n_ok = cues.depth, cues.normals, cues.normal_ok
    m = count + 1
    a = np.concatenate([lab[:, :-1].ravel(), lab[:-1, :].ravel()])
    b = np.concatenate([lab[:, 1:].ravel(), lab[1:, :].ravel()])
    jump = np.concatenate([jump_h.ravel(), jump_v.ravel()])
    differ = a != b
    a, b, jump = a[differ], b[differ], jump[differ]
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    codes, inv = np.unique(lo.astype(np.int64) * m + hi, return_inverse=True)
    total = np.bincount(inv, minlength=codes.size)
    attached = np.bincount(inv[~jump], minlength=codes.size)
    pairs = codes[attached * 2 > total]
    if pairs.size == 0 or not n_ok.any():
        return np.zeros((0, 2), dtype=np.int64)
    pa, pb = pairs // m, pairs % m

    # Region centroid (3D) and mean normal, from pixels with a reliable normal.
    h, w = lab.shape
    uu, vv = np.meshgrid(np.arange(w), np.arange(h))
    p = np.stack([(uu - intr.cx) / intr.fx * z, (vv - intr.cy) / intr.fy * z, z], -1)
    flat = lab.ravel()[n_ok.ravel()]
    wn = np.bincount(flat, minlength=m).astype(np.float64)
    cen = np.stack([np.bincount(flat, weights=p[..., c][n_ok], minlength=m) for c in range(3)], 1)
    nor = np.stack([np.bincount(flat, weights=n[..., c][n_ok], minlength=m) for c in range(3)], 1)
    cen /= np.maximum(wn, 1)[:, None]
    nor /= np.maximum(np.linalg.norm(nor, axis=1), 1e-9)[:, None]
    # Tiny regions have unreliable normals and centroids: they never bridge two regions.
    known = wn >= max(1, int(round(cfg.min_region_frac * h * w)))
    dc = cen[pa] - cen[pb]
    convex = np.sum((nor[pa] - nor[pb]) * dc, axis=1) >= cfg.convex_min * np.linalg.norm(dc, axis=1)
    ok = known[pa] & known[pb] & convex
    return np.stack([pa[ok], pb[ok]], axis=1)
