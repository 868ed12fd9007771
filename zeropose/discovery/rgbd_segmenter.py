"""Weight-free class-agnostic RGB-D "segment everything" (proposal backend ``"rgbd"``).

Pipeline (deterministic, CPU, no learned weights):

1. back-project the depth (K given) and estimate per-pixel normals;
2. fit the dominant support plane with a seeded RANSAC and remove its pixels (only when the
   plane is large);
3. cut the remaining valid-depth pixels at depth discontinuities (a jump larger than
   ``max(jump_mm, jump_rel * z)`` between 4-neighbours), and optionally at normal
   discontinuities and at colour edges (Canny on a Lab image);
4. connected components at several scales (each scale a different set of cuts), pixels cut
   away re-grown into depth-compatible neighbours, small holes filled;
5. the union over scales, near-duplicates removed, regions under ``min_area`` or over
   ``max_area_fraction`` of the image dropped.

The union over scales proposes whole objects and their parts: it over-segments rather than
misses; downstream association, mask NMS and scoring deduplicate. Each proposal's score is
the fraction of its outline that lies on "object-like" boundary (a depth jump, missing depth,
the support plane or the image border) rather than on a colour or normal cut inside a
surface: whole objects score near 1, parts of objects lower.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import cv2
import numpy as np

from zeropose.discovery.base import Proposal
from zeropose.geometry.checks import check_shape


@dataclass(frozen=True)
class SegmentationScale:
    """One set of cuts. Depth jumps cut where ``|dz| > max(jump_mm, jump_rel * z)``."""

    jump_mm: float = 8.0
    jump_rel: float = 0.02
    colour_edges: bool = False
    normal_edges: bool = False


def _default_scales() -> tuple[SegmentationScale, ...]:
    return (
        SegmentationScale(8.0, 0.02, colour_edges=False, normal_edges=False),  # whole objects
        SegmentationScale(8.0, 0.02, colour_edges=True, normal_edges=False),  # touching objects
        SegmentationScale(5.0, 0.01, colour_edges=False, normal_edges=True),  # faces
        SegmentationScale(5.0, 0.01, colour_edges=True, normal_edges=True),  # finest
    )


@dataclass(frozen=True)
class RGBDSegmenterConfig:
    """Settings of the RGB-D segmenter (lengths in mm, areas in pixels)."""

    min_area: int = 128
    max_area_fraction: float = 0.5
    max_depth_mm: float = float("inf")
    scales: tuple[SegmentationScale, ...] = field(default_factory=_default_scales)
    # support plane (seeded RANSAC on a subsample of the valid points)
    remove_plane: bool = True
    plane_tol_mm: float = 6.0
    plane_tol_rel: float = 0.008
    plane_min_fraction: float = 0.15
    plane_iterations: int = 256
    plane_sample: int = 4000
    seed: int = 0
    # normals and colour
    depth_smooth_px: int = 5
    normal_step_px: int = 2
    normal_edge_deg: float = 35.0
    canny_low: float = 40.0
    canny_high: float = 120.0
    colour_blur_sigma: float = 1.5
    # mask clean-up
    regrow_iters: int = 3
    soft_grow_px: int = 4
    soft_colour_tol: float = 10.0
    fill_hole_px: int = 400
    dedupe_iou: float = 0.9
    # hierarchical grouping of the last scale's regions (0 disables)
    merge_max_colour_dist: float = 25.0
    merge_emit_growth: float = 1.25
    merge_lightness_weight: float = 0.25

    def __post_init__(self) -> None:
        if self.min_area < 1:
            raise ValueError(f"min_area must be >= 1, got {self.min_area}")
        if not 0.0 < self.max_area_fraction <= 1.0:
            raise ValueError(f"max_area_fraction must be in (0, 1], got {self.max_area_fraction}")
        if len(self.scales) == 0:
            raise ValueError("scales must hold at least one SegmentationScale")
        if not 0.0 < self.dedupe_iou <= 1.0:
            raise ValueError(f"dedupe_iou must be in (0, 1], got {self.dedupe_iou}")


@dataclass(frozen=True)
class PlaneFit:
    """A plane ``normal . p = offset`` (camera frame, mm; normal unit, towards the camera)."""

    normal: np.ndarray
    offset: float
    inlier_fraction: float


# ----------------------------------------------------------------------------- geometry


def _point_map(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(H, W) depth mm -> (H, W, 3) float32 camera points (garbage where depth is 0)."""
    h, w = depth.shape
    u = (np.arange(w, dtype=np.float32) - np.float32(K[0, 2])) / np.float32(K[0, 0])
    v = (np.arange(h, dtype=np.float32) - np.float32(K[1, 2])) / np.float32(K[1, 1])
    pts = np.empty((h, w, 3), dtype=np.float32)
    pts[..., 0] = depth * u[None, :]
    pts[..., 1] = depth * v[:, None]
    pts[..., 2] = depth
    return pts


def _smooth_depth(depth: np.ndarray, valid: np.ndarray, k: int) -> np.ndarray:
    """Validity-normalised box filter (missing pixels do not pull the depth to 0)."""
    if k <= 1:
        return depth
    num = cv2.boxFilter(np.where(valid, depth, 0).astype(np.float32), -1, (k, k), normalize=False)
    den = cv2.boxFilter(valid.astype(np.float32), -1, (k, k), normalize=False)
    out = np.zeros_like(depth)
    np.divide(num, den, out=out, where=den > 0)
    return np.where(valid, out, 0).astype(np.float32)


def _normals(pts: np.ndarray, valid: np.ndarray, step: int) -> tuple[np.ndarray, np.ndarray]:
    """Central-difference normals (H, W, 3) float32 towards the camera, and their validity."""
    h, w = valid.shape
    s = step
    n = np.zeros_like(pts)
    ok = np.zeros_like(valid)
    if h <= 2 * s or w <= 2 * s:
        return n, ok
    du = [pts[s:-s, 2 * s :, i] - pts[s:-s, : -2 * s, i] for i in range(3)]
    dv = [pts[2 * s :, s:-s, i] - pts[: -2 * s, s:-s, i] for i in range(3)]
    cx = du[1] * dv[2] - du[2] * dv[1]
    cy = du[2] * dv[0] - du[0] * dv[2]
    cz = du[0] * dv[1] - du[1] * dv[0]
    norm = np.sqrt(cx * cx + cy * cy + cz * cz)
    good = (
        valid[s:-s, 2 * s :] & valid[s:-s, : -2 * s] & valid[2 * s :, s:-s] & valid[: -2 * s, s:-s] & valid[s:-s, s:-s]
    )
    good &= norm > 1e-6
    centre = pts[s:-s, s:-s]
    sign = np.where(cx * centre[..., 0] + cy * centre[..., 1] + cz * centre[..., 2] > 0, -1.0, 1.0).astype(np.float32)
    inv = np.where(good, sign / np.maximum(norm, 1e-12), 0).astype(np.float32)
    n[s:-s, s:-s, 0] = cx * inv
    n[s:-s, s:-s, 1] = cy * inv
    n[s:-s, s:-s, 2] = cz * inv
    ok[s:-s, s:-s] = good
    return n, ok


def fit_support_plane(
    pts: np.ndarray, valid: np.ndarray, config: RGBDSegmenterConfig
) -> tuple[PlaneFit | None, np.ndarray]:
    """Seeded RANSAC for the dominant plane: pts (H, W, 3) float32, valid (H, W) bool.

    Returns the plane (None when its inliers are under ``plane_min_fraction`` of the valid
    pixels) and its inlier mask (H, W) bool (all False when None).
    """
    none = (None, np.zeros_like(valid))
    idx = np.flatnonzero(valid.ravel())
    if len(idx) < 3:
        return none
    pts_flat = pts.reshape(-1, 3)
    rng = np.random.default_rng(config.seed)
    sample = pts_flat[np.sort(rng.choice(idx, size=min(config.plane_sample, len(idx)), replace=False))]
    sample = sample.astype(np.float64)
    tri = sample[rng.integers(0, len(sample), size=(config.plane_iterations, 3))]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    nn = np.linalg.norm(normals, axis=1)
    good = nn > 1e-6
    if not np.any(good):
        return none
    normals = normals[good] / nn[good, None]
    offsets = np.sum(normals * tri[good, 0], axis=1)

    def tol(z: np.ndarray) -> np.ndarray:
        return np.maximum(config.plane_tol_mm, config.plane_tol_rel * z)

    dist = np.abs(sample @ normals.T - offsets[None, :])  # (S, H)
    counts = np.sum(dist < tol(sample[:, 2])[:, None], axis=0)
    best = int(np.argmax(counts))
    normal, offset = normals[best], offsets[best]
    refine = pts_flat[idx[:: max(1, len(idx) // 20000)]].astype(np.float64)
    for _ in range(3):  # least-squares refinement on the inliers of a strided subsample
        inl = np.abs(refine @ normal - offset) < tol(refine[:, 2])
        if inl.sum() < 3:
            return none
        p = refine[inl]
        centre = p.mean(axis=0)
        _, _, vt = np.linalg.svd(p - centre, full_matrices=False)
        normal = vt[2]
        offset = float(normal @ centre)
    if offset > 0:  # orient towards the camera (origin on the positive side)
        normal, offset = -normal, -offset
    n32 = normal.astype(np.float32)
    dist_img = np.abs(pts[..., 0] * n32[0] + pts[..., 1] * n32[1] + pts[..., 2] * n32[2] - np.float32(offset))
    mask = valid & (dist_img < tol(pts[..., 2]))
    frac = float(mask.sum()) / float(len(idx))
    if frac < config.plane_min_fraction:
        return none
    return PlaneFit(normal=normal.astype(np.float64), offset=float(offset), inlier_fraction=frac), mask


# ----------------------------------------------------------------------------- cuts


def _depth_cuts(depth: np.ndarray, valid: np.ndarray, scale: SegmentationScale) -> np.ndarray:
    """(H, W) bool: the far-side pixel of every 4-neighbour pair with a depth jump."""
    cut = np.zeros_like(valid)
    for axis in (0, 1):
        a = depth[:-1, :] if axis == 0 else depth[:, :-1]
        b = depth[1:, :] if axis == 0 else depth[:, 1:]
        va = valid[:-1, :] if axis == 0 else valid[:, :-1]
        vb = valid[1:, :] if axis == 0 else valid[:, 1:]
        thr = np.maximum(scale.jump_mm, scale.jump_rel * np.minimum(a, b))
        jump = va & vb & (np.abs(a - b) > thr)
        far_a = jump & (a > b)
        far_b = jump & (b >= a)
        if axis == 0:
            cut[:-1, :] |= far_a
            cut[1:, :] |= far_b
        else:
            cut[:, :-1] |= far_a
            cut[:, 1:] |= far_b
    return cut


def _normal_cuts(normals: np.ndarray, ok: np.ndarray, max_deg: float) -> np.ndarray:
    """(H, W) bool: both pixels of 4-neighbour pairs whose normals differ by > max_deg."""
    cos_t = np.cos(np.deg2rad(max_deg))
    cut = np.zeros_like(ok)
    d0 = np.sum(normals[:-1] * normals[1:], axis=2) < cos_t
    d0 &= ok[:-1] & ok[1:]
    d1 = np.sum(normals[:, :-1] * normals[:, 1:], axis=2) < cos_t
    d1 &= ok[:, :-1] & ok[:, 1:]
    cut[:-1] |= d0
    cut[1:] |= d0
    cut[:, :-1] |= d1
    cut[:, 1:] |= d1
    return cut


def _colour_cuts(rgb: np.ndarray, config: RGBDSegmenterConfig) -> np.ndarray:
    """(H, W) bool Canny edges of the blurred Lab image (8-connected thin lines)."""
    img = rgb
    if config.colour_blur_sigma > 0:
        img = cv2.GaussianBlur(rgb, (0, 0), config.colour_blur_sigma)
    lab = cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2LAB)
    return cv2.Canny(lab, config.canny_low, config.canny_high, L2gradient=True) > 0


# ----------------------------------------------------------------------------- regions


def _lab_image(rgb: np.ndarray, config: RGBDSegmenterConfig) -> np.ndarray:
    """(H, W, 3) float32 CIE Lab (L 0..100) of the slightly blurred image."""
    blurred = cv2.GaussianBlur(np.ascontiguousarray(rgb), (0, 0), max(config.colour_blur_sigma, 0.5))
    return cv2.cvtColor(blurred.astype(np.float32) / 255.0, cv2.COLOR_RGB2LAB)


def _merge_features(rgb: np.ndarray, config: RGBDSegmenterConfig) -> np.ndarray:
    """(H, W, 4) float32 features for grouping: chromaticity x 100 (shading-invariant) and
    lightness (0..100) x ``merge_lightness_weight``."""
    img = cv2.GaussianBlur(np.ascontiguousarray(rgb), (0, 0), max(config.colour_blur_sigma, 0.5)).astype(np.float32)
    total = img.sum(axis=2, keepdims=True) + 30.0  # the offset damps chromaticity noise in the dark
    out = np.empty(rgb.shape[:2] + (4,), dtype=np.float32)
    out[..., :3] = 100.0 * img / total
    out[..., 3] = (config.merge_lightness_weight * 100.0 / 255.0) * img.mean(axis=2)
    return out


def _pad(a: np.ndarray) -> np.ndarray:
    """Zero border of one pixel around the first two axes."""
    pad = [(1, 1), (1, 1)] + [(0, 0)] * (a.ndim - 2)
    return np.pad(a, pad)


@dataclass(frozen=True)
class _GrowPlan:
    """Sparse pixels to grow into, in flat indices of a padded (H + 2, W + 2) image.

    idx (T,) int64 the pixels; nb (T, 4) int64 their 4-neighbours; gap (T, 4) float32 the value
    difference to each neighbour (inf where over the allowed gap).
    """

    idx: np.ndarray
    nb: np.ndarray
    gap: np.ndarray


def _grow_plan(todo_p: np.ndarray, values_p: np.ndarray, max_gap_p: np.ndarray | float) -> _GrowPlan:
    """todo_p (Hp, Wp) bool, values_p (Hp, Wp) or (Hp, Wp, C) float32, max_gap scalar or (Hp, Wp)."""
    hp, wp = todo_p.shape
    idx = np.flatnonzero(todo_p.ravel())
    vals = values_p.reshape(hp * wp, -1)
    nb = idx[:, None] + np.array([-wp, wp, -1, 1], dtype=np.int64)[None, :]
    diff = vals[nb] - vals[idx][:, None, :]
    gap = np.sqrt(np.sum(diff * diff, axis=2)).astype(np.float32)
    limit = np.broadcast_to(np.asarray(max_gap_p, dtype=np.float32), (hp, wp)).ravel()[idx]
    gap[gap > limit[:, None]] = np.inf
    return _GrowPlan(idx=idx, nb=nb, gap=gap)


def _grow(labels_p: np.ndarray, plan: _GrowPlan, iters: int) -> None:
    """Give the plan's unlabelled pixels the label of their closest labelled neighbour (in place).

    labels_p (Hp, Wp) int32, 0 = none, zero border. Each pass grows by one pixel.
    """
    lab = labels_p.ravel()
    idx, nb, gap = plan.idx, plan.nb, plan.gap
    free = lab[idx] == 0
    idx, nb, gap = idx[free], nb[free], gap[free]
    for _ in range(iters):
        if len(idx) == 0:
            return
        nl = lab[nb]
        g = np.where(nl > 0, gap, np.inf)
        j = np.argmin(g, axis=1)
        rows = np.arange(len(idx))
        grow = np.isfinite(g[rows, j])
        if not np.any(grow):
            return
        lab[idx[grow]] = nl[rows[grow], j[grow]]
        keep = ~grow
        idx, nb, gap = idx[keep], nb[keep], gap[keep]


def _fill_small_holes(crop: np.ndarray, max_hole: int) -> np.ndarray:
    """Fill enclosed holes of at most ``max_hole`` pixels in a (h, w) bool crop."""
    if max_hole <= 0:
        return crop
    inv = (~crop).astype(np.uint8)
    n, lab, stats, _ = cv2.connectedComponentsWithStats(inv, connectivity=4)
    if n <= 1:
        return crop
    h, w = crop.shape
    x, y, bw, bh, area = stats[:, 0], stats[:, 1], stats[:, 2], stats[:, 3], stats[:, 4]
    touches = (x == 0) | (y == 0) | (x + bw == w) | (y + bh == h)
    fill = (~touches) & (area <= max_hole)
    fill[0] = False
    if not np.any(fill):
        return crop
    return crop | fill[lab]


@dataclass(frozen=True)
class _Region:
    """A region as a crop: top-left (y0, x0), crop (h, w) bool, flat pixel indices, score."""

    y0: int
    x0: int
    crop: np.ndarray
    flat: np.ndarray
    score: float

    def full_mask(self, shape: tuple[int, int]) -> np.ndarray:
        mask = np.zeros(shape, dtype=bool)
        h, w = self.crop.shape
        mask[self.y0 : self.y0 + h, self.x0 : self.x0 + w] = self.crop
        return mask


def _make_region(
    crop: np.ndarray, y0: int, x0: int, object_boundary: np.ndarray, config: RGBDSegmenterConfig
) -> _Region | None:
    """A region from a crop (h, w) bool at (y0, x0): holes filled, area checked, scored."""
    h, w = object_boundary.shape
    crop = _fill_small_holes(crop, config.fill_hole_px)
    area = int(crop.sum())
    if area < config.min_area or area > config.max_area_fraction * h * w:
        return None
    ch, cw = crop.shape
    inner = cv2.erode(crop.astype(np.uint8), _KERNEL3, borderType=cv2.BORDER_CONSTANT, borderValue=0) > 0
    rim = crop & ~inner
    score = float(object_boundary[y0 : y0 + ch, x0 : x0 + cw][rim].mean()) if rim.any() else 1.0
    cy, cx = np.nonzero(crop)
    flat = ((cy + y0) * w + (cx + x0)).astype(np.int64)
    return _Region(y0=y0, x0=x0, crop=crop, flat=flat, score=score)


_KERNEL3 = np.ones((3, 3), np.uint8)


def _regions_from_labels(
    labels: np.ndarray,
    n: int,
    object_boundary: np.ndarray,
    config: RGBDSegmenterConfig,
) -> list[_Region]:
    h, w = labels.shape
    max_area = config.max_area_fraction * h * w
    counts = np.bincount(labels.ravel(), minlength=n)
    out: list[_Region] = []
    slices = _label_slices(labels, n)
    for lab in range(1, n):
        if counts[lab] < config.min_area or counts[lab] > max_area or slices[lab] is None:
            continue
        y0, y1, x0, x1 = slices[lab]
        y0p, x0p, y1p, x1p = max(y0 - 1, 0), max(x0 - 1, 0), min(y1 + 1, h), min(x1 + 1, w)
        region = _make_region(labels[y0p:y1p, x0p:x1p] == lab, y0p, x0p, object_boundary, config)
        if region is not None:
            out.append(region)
    return out


def _merge_regions(
    labels: np.ndarray,
    n: int,
    colour: np.ndarray,
    depth: np.ndarray,
    max_gap: np.ndarray,
    object_boundary: np.ndarray,
    config: RGBDSegmenterConfig,
) -> list[_Region]:
    """Greedy hierarchical grouping of the regions of one label image (selective-search style).

    labels (H, W) int32 with n labels (0 = none), colour (H, W, C) float32 features, depth and
    max_gap (H, W) float32. Adjacent regions whose shared border is depth-continuous merge in
    order of colour distance of their means (up to ``merge_max_colour_dist``); each merged
    region is emitted when it has grown by ``merge_emit_growth`` since it was last emitted.
    This recovers objects that colour or normal cuts split into parts but depth alone cannot
    separate from a neighbour.
    """
    import heapq

    h, w = labels.shape
    max_area = config.max_area_fraction * h * w
    counts = np.bincount(labels.ravel(), minlength=n).astype(np.float64)
    nc = colour.shape[2]
    sums = np.stack([np.bincount(labels.ravel(), weights=colour[..., c].ravel(), minlength=n) for c in range(nc)], 1)

    keys_all, keys_cont = [], []
    for a, b, za, zb, ga in (
        (labels[:, :-1], labels[:, 1:], depth[:, :-1], depth[:, 1:], max_gap[:, :-1]),
        (labels[:-1, :], labels[1:, :], depth[:-1, :], depth[1:, :], max_gap[:-1, :]),
    ):
        link = (a > 0) & (b > 0) & (a != b)
        lo = np.minimum(a, b)[link].astype(np.int64)
        hi = np.maximum(a, b)[link].astype(np.int64)
        cont = np.abs(za - zb)[link] <= ga[link]
        keys_all.append(lo * n + hi)
        keys_cont.append((lo * n + hi)[cont])
    pairs, n_all = np.unique(np.concatenate(keys_all), return_counts=True)
    cont_pairs, n_cont = np.unique(np.concatenate(keys_cont), return_counts=True)
    n_cont_full = np.zeros(len(pairs), dtype=np.int64)
    n_cont_full[np.searchsorted(pairs, cont_pairs)] = n_cont
    ok = (n_cont_full >= 3) & (n_cont_full >= 0.2 * n_all)
    pairs = pairs[ok]
    if len(pairs) == 0:
        return []

    slices = _label_slices(labels, n)
    neighbours: dict[int, set[int]] = {}
    for key in pairs.tolist():
        a, b = divmod(key, n)
        neighbours.setdefault(a, set()).add(b)
        neighbours.setdefault(b, set()).add(a)
    members = {r: [r] for r in neighbours}
    bbox = {r: list(slices[r]) for r in neighbours}
    area = {r: counts[r] for r in neighbours}
    feat = {r: sums[r] for r in neighbours}
    emitted = {r: area[r] for r in neighbours}  # the single labels are proposed by the scale itself
    version = {r: 0 for r in neighbours}

    def dist(a: int, b: int) -> float:
        return float(np.linalg.norm(feat[a] / area[a] - feat[b] / area[b]))

    heap = []
    for key in pairs.tolist():
        a, b = divmod(key, n)
        if area[a] + area[b] <= max_area:
            heap.append((dist(a, b), a, b, 0, 0))
    heapq.heapify(heap)
    out: list[_Region] = []
    while heap:
        d, a, b, va, vb = heapq.heappop(heap)
        if d > config.merge_max_colour_dist:
            break
        if version.get(a) != va or version.get(b) != vb:
            continue  # stale: one side has merged since
        # merge b into a
        members[a].extend(members.pop(b))
        ba, bb = bbox[a], bbox.pop(b)
        bbox[a] = [min(ba[0], bb[0]), max(ba[1], bb[1]), min(ba[2], bb[2]), max(ba[3], bb[3])]
        area[a] += area.pop(b)
        feat[a] = feat[a] + feat.pop(b)
        emitted[a] = min(emitted[a], emitted.pop(b))
        del version[b]
        version[a] += 1
        nb = (neighbours[a] | neighbours.pop(b)) - {a, b}
        neighbours[a] = nb
        for c in nb:
            neighbours[c].discard(b)
            neighbours[c].add(a)
            if area[a] + area[c] <= max_area:
                lo, hi = (a, c) if a < c else (c, a)
                heapq.heappush(heap, (dist(a, c), lo, hi, version[lo], version[hi]))
        if area[a] >= config.min_area and area[a] >= config.merge_emit_growth * emitted[a]:
            emitted[a] = area[a]
            y0, y1, x0, x1 = bbox[a]
            y0, x0, y1, x1 = max(y0 - 1, 0), max(x0 - 1, 0), min(y1 + 1, h), min(x1 + 1, w)
            crop = np.isin(labels[y0:y1, x0:x1], members[a])
            region = _make_region(crop, y0, x0, object_boundary, config)
            if region is not None:
                out.append(region)
    return out


def _label_slices(labels: np.ndarray, n: int) -> list[tuple[int, int, int, int] | None]:
    """Bounding boxes (y0, y1, x0, x1) per label (None for absent labels)."""
    from scipy import ndimage

    found = ndimage.find_objects(labels, max_label=n - 1) if n > 1 else []
    out: list[tuple[int, int, int, int] | None] = [None]
    for s in found:
        out.append(None if s is None else (s[0].start, s[0].stop, s[1].start, s[1].stop))
    out.extend([None] * (n - len(out)))
    return out


def _dedupe(regions: list[_Region], n_pixels: int, iou_thr: float) -> list[_Region]:
    """Drop regions with IoU >= iou_thr with a kept one (higher score first, then order)."""
    if len(regions) <= 1:
        return regions
    import scipy.sparse as sp

    rows = np.concatenate([np.full(len(r.flat), i, dtype=np.int64) for i, r in enumerate(regions)])
    cols = np.concatenate([r.flat for r in regions])
    mat = sp.csr_matrix((np.ones(len(rows), np.float32), (rows, cols)), shape=(len(regions), n_pixels))
    inter = (mat @ mat.T).toarray()
    area = np.array([len(r.flat) for r in regions], dtype=np.float64)
    iou = inter / (area[:, None] + area[None, :] - inter)
    order = sorted(range(len(regions)), key=lambda i: (-regions[i].score, i))
    dropped = np.zeros(len(regions), dtype=bool)
    keep: list[int] = []
    for i in order:
        if dropped[i]:
            continue
        keep.append(i)
        dropped |= iou[i] >= iou_thr
    keep.sort()
    return [regions[i] for i in keep]


# ----------------------------------------------------------------------------- backend


class RGBDSegmenter:
    """Class-agnostic RGB-D proposals without learned weights (registered as ``"rgbd"``)."""

    name = "rgbd"
    version = "1"

    def __init__(self, config: RGBDSegmenterConfig | None = None, **overrides) -> None:
        base = config if config is not None else RGBDSegmenterConfig()
        if overrides:
            known = {f.name for f in dataclasses.fields(RGBDSegmenterConfig)}
            unknown = sorted(set(overrides) - known)
            if unknown:
                raise ValueError(f"unknown RGBDSegmenterConfig fields: {unknown}; known: {sorted(known)}")
            base = dataclasses.replace(base, **overrides)
        self.config = base

    @property
    def min_area(self) -> int:
        return self.config.min_area

    def propose(self, rgb: np.ndarray, depth_mm: np.ndarray, K: np.ndarray) -> list[Proposal]:
        """rgb (H, W, 3) uint8, depth_mm (H, W) float mm (0 = missing), K (3, 3) -> proposals.

        Masks are (H, W) bool; every proposal has at least ``min_area`` pixels and at most
        ``max_area_fraction`` of the image. Order: scale by scale, then by label.
        """
        cfg = self.config
        depth = check_shape("depth_mm", depth_mm, (None, None)).astype(np.float32)
        h, w = depth.shape
        rgb = check_shape("rgb", rgb, (h, w, 3))
        if rgb.dtype != np.uint8:
            raise ValueError(f"rgb must be uint8, got {rgb.dtype}")
        K = check_shape("K", K, (3, 3)).astype(np.float64)
        valid = np.isfinite(depth) & (depth > 0) & (depth < cfg.max_depth_mm)
        depth = np.where(valid, depth, 0).astype(np.float32)
        if not np.any(valid):
            return []

        pts = _point_map(depth, K)
        plane_mask = np.zeros_like(valid)
        if cfg.remove_plane:
            _, plane_mask = fit_support_plane(pts, valid, cfg)
        fg = valid & ~plane_mask

        need_normals = any(s.normal_edges for s in cfg.scales)
        need_colour = any(s.colour_edges for s in cfg.scales)
        normal_cut = colour_cut = None
        if need_normals:
            smooth = _smooth_depth(depth, valid, cfg.depth_smooth_px)
            normals, n_ok = _normals(_point_map(smooth, K), valid, cfg.normal_step_px)
            normal_cut = _normal_cuts(normals, n_ok, cfg.normal_edge_deg)
        if need_colour:
            colour_cut = _colour_cuts(rgb, cfg)
        lab_img = None
        depth_p = _pad(depth)
        fg_p = _pad(fg)
        soft_plan = None
        if cfg.soft_grow_px > 0:
            # pixels without depth or on the plane, within soft_grow_px of the foreground, that
            # a region may take when their colour continues the region's
            k = 2 * cfg.soft_grow_px + 1
            near_fg = cv2.dilate(fg.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_RECT, (k, k))) > 0
            soft = near_fg & (~valid | plane_mask)
            lab_img = _lab_image(rgb, cfg)
            soft_plan = _grow_plan(_pad(soft), _pad(lab_img), cfg.soft_colour_tol)

        regions: list[_Region] = []
        cache: dict[tuple[float, float], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        ring = np.ones((5, 5), np.uint8)
        for scale in cfg.scales:
            key = (scale.jump_mm, scale.jump_rel)
            if key not in cache:
                depth_cut = _depth_cuts(depth, valid, scale)
                # "object-like" boundary: near a depth jump, no depth, the plane, the image border
                boundary = (depth_cut | ~valid | plane_mask).astype(np.uint8)
                boundary = cv2.dilate(boundary, ring, borderType=cv2.BORDER_CONSTANT, borderValue=1) > 0
                max_gap_p = _pad(np.maximum(scale.jump_mm, scale.jump_rel * depth))
                cache[key] = (depth_cut, boundary, max_gap_p)
            depth_cut, boundary, max_gap_p = cache[key]

            cut = depth_cut.copy()
            if scale.normal_edges and normal_cut is not None:
                cut |= normal_cut
            if scale.colour_edges and colour_cut is not None:
                cut |= colour_cut
            keep_p = _pad(fg & ~cut)
            n, labels_p = cv2.connectedComponents(keep_p.astype(np.uint8), connectivity=4, ltype=cv2.CV_32S)
            # give back the pixels the cuts took (to depth-compatible neighbours only), then let
            # regions take adjacent colour-continuing pixels without depth or on the plane
            _grow(labels_p, _grow_plan(fg_p & (labels_p == 0), depth_p, max_gap_p), cfg.regrow_iters)
            if soft_plan is not None:
                _grow(labels_p, soft_plan, cfg.soft_grow_px)
            labels = labels_p[1:-1, 1:-1]
            regions.extend(_regions_from_labels(labels, n, boundary, cfg))
            if scale is cfg.scales[-1] and cfg.merge_max_colour_dist > 0:
                feats = _merge_features(rgb, cfg)
                max_gap = max_gap_p[1:-1, 1:-1]
                regions.extend(_merge_regions(labels, n, feats, depth, max_gap, boundary, cfg))

        regions = _dedupe(regions, h * w, cfg.dedupe_iou)
        return [Proposal(mask=r.full_mask((h, w)), score=r.score) for r in regions]
