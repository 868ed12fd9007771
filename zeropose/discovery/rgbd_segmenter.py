"""Weight-free class-agnostic RGB-D "segment everything" (proposal backend ``"rgbd"``).

Pipeline (deterministic, CPU, no learned weights):

1. back-project the depth (K given) and estimate per-pixel normals;
2. fit the dominant support plane with a seeded RANSAC and remove its pixels (only when the
   plane is large); large planes parallel to it (a table top above the floor) make a second
   support hypothesis, and steps 3-5 run for it too (on ``support_scales``);
3. cut the remaining valid-depth pixels at depth discontinuities (a jump larger than
   ``max(jump_mm, jump_rel * z)`` between 4-neighbours), and optionally at normal
   discontinuities and at colour edges (Canny on a Lab image);
4. connected components at several scales (each scale a different set of cuts); pixels the
   cuts took are given back to depth-compatible neighbours, and regions take adjacent pixels
   without depth or on the plane where the colour continues (sensor shadows, the rim that
   touches the table); small holes are filled;
5. on the finest scale, a selective-search-style grouping merges adjacent, depth-continuous
   regions by colour and proposes the merged regions too (objects that colour cuts split
   into parts while depth alone joins them to a neighbour);
6. the union of everything, near-duplicates removed, regions under ``min_area`` or over
   ``max_area_fraction`` of the image dropped.

The union proposes whole objects and their parts: it over-segments rather than misses;
downstream association, mask NMS and scoring deduplicate. Each proposal's score is
the fraction of its outline that lies on "object-like" boundary (a depth jump, missing depth,
the support plane or the image border) rather than on a colour or normal cut inside a
surface: whole objects score near 1, parts of objects lower.
"""

from __future__ import annotations

import dataclasses
import math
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
    # further supports parallel to the dominant plane (a table over a floor, shelves); their
    # removal is a second hypothesis, proposed in addition to the dominant-plane-only one
    max_support_planes: int = 3
    support_min_fraction: float = 0.05
    support_max_tilt_deg: float = 10.0
    # indices into ``scales`` run for that hypothesis (the normal-cut "faces" scale mostly cuts
    # objects off their support by itself); the grouping runs when the last scale does
    support_scales: tuple[int, ...] = (0, 1, 3)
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
    merge_max_colour_dist: float = 15.0
    merge_emit_growth: float = 1.25
    merge_min_part: int = 128
    merge_lightness_weight: float = 0.25

    def __post_init__(self) -> None:
        if self.min_area < 1:
            raise ValueError(f"min_area must be >= 1, got {self.min_area}")
        if not 0.0 < self.max_area_fraction <= 1.0:
            raise ValueError(f"max_area_fraction must be in (0, 1], got {self.max_area_fraction}")
        if len(self.scales) == 0:
            raise ValueError("scales must hold at least one SegmentationScale")
        if self.max_support_planes < 1:
            raise ValueError(f"max_support_planes must be >= 1, got {self.max_support_planes}")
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
        return _plane_tol(config, z)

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


def _plane_tol(config: RGBDSegmenterConfig, z: np.ndarray | float) -> np.ndarray:
    return np.maximum(config.plane_tol_mm, config.plane_tol_rel * np.asarray(z))


def fit_parallel_supports(
    pts: np.ndarray, valid: np.ndarray, dominant: PlaneFit, taken: np.ndarray, config: RGBDSegmenterConfig
) -> list[tuple[PlaneFit, np.ndarray]]:
    """Further large planes roughly parallel to the dominant one (a table above the floor).

    pts (H, W, 3) float32, valid (H, W) bool, taken (H, W) bool: pixels already on a plane.
    A parallel plane is found by its height along the dominant normal (the mode of a
    histogram), refined by least squares and kept if its tilt to the dominant plane is under
    ``support_max_tilt_deg`` and it holds ``support_min_fraction`` of the valid pixels.
    Returns up to ``max_support_planes - 1`` (plane, mask (H, W) bool) pairs.
    """
    out: list[tuple[PlaneFit, np.ndarray]] = []
    n_valid = int(valid.sum())
    taken = taken.copy()
    n0 = dominant.normal.astype(np.float64)
    cos_tilt = np.cos(np.deg2rad(config.support_max_tilt_deg))
    for _ in range(config.max_support_planes - 1):
        idx = np.flatnonzero((valid & ~taken).ravel())
        if len(idx) < config.support_min_fraction * n_valid or len(idx) < 3:
            break
        p = pts.reshape(-1, 3)[idx[:: max(1, len(idx) // 50000)]].astype(np.float64)
        height = p @ n0
        tol = float(_plane_tol(config, np.median(p[:, 2])))
        bin_w = tol / 2.0
        n_bins = int(np.ceil((height.max() - height.min()) / bin_w)) + 1
        if n_bins > 100000:
            break
        hist = np.bincount(((height - height.min()) / bin_w).astype(np.int64), minlength=n_bins)
        window = np.convolve(hist, np.ones(4), mode="same")
        centre = height.min() + (int(np.argmax(window)) + 0.5) * bin_w
        normal, offset = n0, centre
        for _ in range(2):
            inl = np.abs(p @ normal - offset) < _plane_tol(config, p[:, 2])
            if inl.sum() < 3:
                break
            q = p[inl]
            c = q.mean(axis=0)
            _, _, vt = np.linalg.svd(q - c, full_matrices=False)
            cand = vt[2] if vt[2] @ n0 > 0 else -vt[2]
            if cand @ n0 < cos_tilt:
                break
            normal, offset = cand, float(cand @ c)
        n32 = normal.astype(np.float32)
        dist = np.abs(pts[..., 0] * n32[0] + pts[..., 1] * n32[1] + pts[..., 2] * n32[2] - np.float32(offset))
        mask = valid & ~taken & (dist < _plane_tol(config, pts[..., 2]))
        frac = float(mask.sum()) / max(n_valid, 1)
        if frac < config.support_min_fraction:
            break
        out.append((PlaneFit(normal=normal, offset=float(offset), inlier_fraction=frac), mask))
        taken |= mask
    return out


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


@dataclass(frozen=True)
class _SoftTake:
    """Pixels without depth or on a plane that join the region of their nearest foreground
    pixel: rows/cols (T,) of the pixels and src_rows/src_cols (T,) of that foreground pixel."""

    rows: np.ndarray
    cols: np.ndarray
    src_rows: np.ndarray
    src_cols: np.ndarray


def _soft_take(fg: np.ndarray, soft: np.ndarray, colour: np.ndarray, max_px: float, max_gap: float) -> _SoftTake:
    """fg, soft (H, W) bool; colour (H, W, C) float32. A soft pixel within ``max_px`` of the
    foreground joins the region of its nearest foreground pixel when their colours differ by
    at most ``max_gap`` (shadows of the depth sensor and the rim on the table take their
    object's label; a neighbouring surface of another colour does not)."""
    h, w = fg.shape
    empty = np.zeros(0, dtype=np.int64)
    if not fg.any() or not soft.any():
        return _SoftTake(empty, empty, empty, empty)
    dist, lbl = cv2.distanceTransformWithLabels(
        (~fg).astype(np.uint8), cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL
    )
    fg_flat = np.flatnonzero(fg.ravel())
    lut = np.zeros(int(lbl.max()) + 1, dtype=np.int64)
    lut[lbl.ravel()[fg_flat]] = fg_flat
    cand = np.flatnonzero((soft & (dist <= max_px)).ravel())
    src = lut[lbl.ravel()[cand]]
    col = colour.reshape(h * w, -1)
    gap = np.linalg.norm(col[cand] - col[src], axis=1)
    ok = gap <= max_gap
    cand, src = cand[ok], src[ok]
    return _SoftTake(cand // w, cand % w, src // w, src % w)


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
    """A region as a crop: top-left (y0, x0), crop (h, w) bool, score."""

    y0: int
    x0: int
    crop: np.ndarray
    score: float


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
    return _Region(y0=y0, x0=x0, crop=crop, score=score)


_KERNEL3 = np.ones((3, 3), np.uint8)


def _regions_from_labels(
    labels: np.ndarray,
    n: int,
    object_boundary: np.ndarray,
    config: RGBDSegmenterConfig,
    seen: dict | None = None,
    slices: list | None = None,
) -> list[_Region]:
    """One region per label of labels (H, W) int32 (n labels, 0 = none) within the area bounds.

    ``seen`` (shared across calls) skips labels identical to one already made: the same
    object often comes out of several scales unchanged.
    """
    h, w = labels.shape
    max_area = config.max_area_fraction * h * w
    counts = np.bincount(labels.ravel(), minlength=n)
    out: list[_Region] = []
    slices = _label_slices(labels, n) if slices is None else slices
    for lab in range(1, n):
        if counts[lab] < config.min_area or counts[lab] > max_area or slices[lab] is None:
            continue
        y0, y1, x0, x1 = slices[lab]
        y0p, x0p, y1p, x1p = max(y0 - 1, 0), max(x0 - 1, 0), min(y1 + 1, h), min(x1 + 1, w)
        crop = labels[y0p:y1p, x0p:x1p] == lab
        if seen is not None:
            key = (y0p, x0p, y1p, x1p, int(counts[lab]))
            same = seen.setdefault(key, [])
            if any(np.array_equal(crop, c) for c in same):
                continue
            same.append(crop)
        region = _make_region(crop, y0p, x0p, object_boundary, config)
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
    slices: list | None = None,
) -> list[_Region]:
    """Greedy hierarchical grouping of the regions of one label image (selective-search style).

    labels (H, W) int32 with n labels (0 = none), colour (H, W, C) float32 features, depth and
    max_gap (H, W) float32. Adjacent regions whose shared border is depth-continuous merge in
    order of colour distance of their means (up to ``merge_max_colour_dist``); a merge of two
    parts of at least ``merge_min_part`` pixels each is emitted when the region has grown by
    ``merge_emit_growth`` since it was last emitted.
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

    slices = _label_slices(labels, n) if slices is None else slices
    neighbours: dict[int, set[int]] = {}
    for key in pairs.tolist():
        a, b = divmod(key, n)
        neighbours.setdefault(a, set()).add(b)
        neighbours.setdefault(b, set()).add(a)
    members = {r: [r] for r in neighbours}
    bbox = {r: list(slices[r]) for r in neighbours}
    area = {r: counts[r] for r in neighbours}
    sums_l = sums.tolist()
    feat = {r: sums_l[r] for r in neighbours}  # per-channel sums (python floats: fast scalars)
    mean = {r: [v / area[r] for v in feat[r]] for r in neighbours}
    emitted = {r: area[r] for r in neighbours}  # the single labels are proposed by the scale itself
    version = {r: 0 for r in neighbours}

    def dist(a: int, b: int) -> float:
        return math.sqrt(sum((x - y) * (x - y) for x, y in zip(mean[a], mean[b])))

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
        significant = min(area[a], area[b]) >= config.merge_min_part
        members[a].extend(members.pop(b))
        ba, bb = bbox[a], bbox.pop(b)
        bbox[a] = [min(ba[0], bb[0]), max(ba[1], bb[1]), min(ba[2], bb[2]), max(ba[3], bb[3])]
        area[a] += area.pop(b)
        feat[a] = [x + y for x, y in zip(feat[a], feat.pop(b))]
        mean[a] = [v / area[a] for v in feat[a]]
        del mean[b]
        emitted[a] = max(emitted[a], emitted.pop(b))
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
        if significant and area[a] >= config.min_area and area[a] >= config.merge_emit_growth * emitted[a]:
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


def _dedupe(regions: list[_Region], iou_thr: float) -> list[_Region]:
    """Drop regions with IoU >= iou_thr with a kept one (higher score first, then order).

    Exact IoU, computed only for pairs that can reach the threshold: IoU >= t needs
    min(area) >= t * max(area) and a bounding-box intersection of at least t * max(area).
    """
    m = len(regions)
    if m <= 1:
        return regions
    area = np.array([int(r.crop.sum()) for r in regions], dtype=np.float64)
    box = np.array([(r.y0, r.x0, r.y0 + r.crop.shape[0], r.x0 + r.crop.shape[1]) for r in regions])
    big = np.maximum(area[:, None], area[None, :])
    small = np.minimum(area[:, None], area[None, :])
    iy = np.clip(np.minimum(box[:, None, 2], box[None, :, 2]) - np.maximum(box[:, None, 0], box[None, :, 0]), 0, None)
    ix = np.clip(np.minimum(box[:, None, 3], box[None, :, 3]) - np.maximum(box[:, None, 1], box[None, :, 1]), 0, None)
    cand = (small >= iou_thr * big) & (iy * ix >= iou_thr * big)
    cand = np.triu(cand, k=1)
    dup = np.zeros((m, m), dtype=bool)
    for i, j in zip(*np.nonzero(cand)):
        y0, x0 = max(box[i, 0], box[j, 0]), max(box[i, 1], box[j, 1])
        y1, x1 = min(box[i, 2], box[j, 2]), min(box[i, 3], box[j, 3])
        ri, rj = regions[i], regions[j]
        a = ri.crop[y0 - ri.y0 : y1 - ri.y0, x0 - ri.x0 : x1 - ri.x0]
        b = rj.crop[y0 - rj.y0 : y1 - rj.y0, x0 - rj.x0 : x1 - rj.x0]
        inter = float(np.count_nonzero(a & b))
        if inter / (area[i] + area[j] - inter) >= iou_thr:
            dup[i, j] = dup[j, i] = True
    order = sorted(range(m), key=lambda k: (-regions[k].score, k))
    dropped = np.zeros(m, dtype=bool)
    keep: list[int] = []
    for i in order:
        if dropped[i]:
            continue
        keep.append(i)
        dropped |= dup[i]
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
        ``max_area_fraction`` of the image. Order: by score, best first (ties: larger first).
        """
        cfg = self.config
        depth = check_shape("depth_mm", depth_mm, (None, None)).astype(np.float32)
        h, w = depth.shape
        rgb = check_shape("rgb", rgb, (h, w, 3))
        if rgb.dtype != np.uint8:
            raise ValueError(f"rgb must be uint8, got {rgb.dtype}")
        rgb = np.ascontiguousarray(rgb)
        K = check_shape("K", K, (3, 3)).astype(np.float64)
        if not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise ValueError(f"K must be finite with fx, fy > 0, got {K.tolist()}")
        valid = np.isfinite(depth) & (depth > 0) & (depth < cfg.max_depth_mm)
        depth = np.where(valid, depth, 0).astype(np.float32)
        if not np.any(valid):
            return []

        pts = _point_map(depth, K)
        # support hypotheses: the dominant plane alone, and with its parallel supports
        hypotheses = [np.zeros_like(valid)]
        if cfg.remove_plane:
            dominant, plane_mask = fit_support_plane(pts, valid, cfg)
            hypotheses = [plane_mask]
            if dominant is not None and cfg.max_support_planes > 1:
                more = fit_parallel_supports(pts, valid, dominant, plane_mask, cfg)
                if more:
                    hypotheses.append(plane_mask | np.logical_or.reduce([m for _, m in more]))

        need_normals = any(s.normal_edges for s in cfg.scales)
        need_colour = any(s.colour_edges for s in cfg.scales)
        normal_cut = colour_cut = None
        if need_normals:
            smooth = _smooth_depth(depth, valid, cfg.depth_smooth_px)
            normals, n_ok = _normals(_point_map(smooth, K), valid, cfg.normal_step_px)
            normal_cut = _normal_cuts(normals, n_ok, cfg.normal_edge_deg)
        if need_colour:
            colour_cut = _colour_cuts(rgb, cfg)
        lab_img = _lab_image(rgb, cfg) if cfg.soft_grow_px > 0 else None
        feats = _merge_features(rgb, cfg) if cfg.merge_max_colour_dist > 0 else None
        depth_p = _pad(depth)
        jumps: dict[tuple[float, float], tuple[np.ndarray, np.ndarray]] = {}
        for scale in cfg.scales:
            key = (scale.jump_mm, scale.jump_rel)
            if key not in jumps:
                jumps[key] = (_depth_cuts(depth, valid, scale), _pad(np.maximum(scale.jump_mm, scale.jump_rel * depth)))

        regions: list[_Region] = []
        seen: dict = {}
        ring = np.ones((5, 5), np.uint8)
        for i_hyp, plane_mask in enumerate(hypotheses):
            fg = valid & ~plane_mask
            fg_p = _pad(fg)
            take = None
            if cfg.soft_grow_px > 0:
                take = _soft_take(fg, ~valid | plane_mask, lab_img, cfg.soft_grow_px, cfg.soft_colour_tol)
            boundaries: dict[tuple[float, float], np.ndarray] = {}
            for i_scale, scale in enumerate(cfg.scales):
                if i_hyp > 0 and i_scale not in cfg.support_scales:
                    continue
                key = (scale.jump_mm, scale.jump_rel)
                depth_cut, max_gap_p = jumps[key]
                if key not in boundaries:
                    # "object-like" boundary: near a depth jump, no depth, a plane, the image border
                    boundary = (depth_cut | ~valid | plane_mask).astype(np.uint8)
                    boundary = cv2.dilate(boundary, ring, borderType=cv2.BORDER_CONSTANT, borderValue=1) > 0
                    boundaries[key] = boundary
                boundary = boundaries[key]
                cut = depth_cut.copy()
                if scale.normal_edges and normal_cut is not None:
                    cut |= normal_cut
                if scale.colour_edges and colour_cut is not None:
                    cut |= colour_cut
                keep_p = _pad(fg & ~cut)
                n, labels_p = cv2.connectedComponents(keep_p.astype(np.uint8), connectivity=4, ltype=cv2.CV_32S)
                # give back the pixels the cuts took (to depth-compatible neighbours only), then
                # let regions take nearby same-coloured pixels without depth or on a plane
                _grow(labels_p, _grow_plan(fg_p & (labels_p == 0), depth_p, max_gap_p), cfg.regrow_iters)
                labels = labels_p[1:-1, 1:-1]
                if take is not None and len(take.rows):
                    labels[take.rows, take.cols] = labels[take.src_rows, take.src_cols]
                slices = _label_slices(labels, n)
                regions.extend(_regions_from_labels(labels, n, boundary, cfg, seen, slices))
                if i_scale == len(cfg.scales) - 1 and feats is not None:
                    max_gap = max_gap_p[1:-1, 1:-1]
                    regions.extend(_merge_regions(labels, n, feats, depth, max_gap, boundary, cfg, slices))

        regions = _dedupe(regions, cfg.dedupe_iou)
        # best first, so that a caller keeping the first k keeps the most object-like
        order = sorted(range(len(regions)), key=lambda i: (-regions[i].score, -int(regions[i].crop.sum()), i))
        regions = [regions[i] for i in order]
        masks = np.zeros((len(regions), h, w), dtype=bool)
        for mask, r in zip(masks, regions):
            ch, cw = r.crop.shape
            mask[r.y0 : r.y0 + ch, r.x0 : r.x0 + cw] = r.crop
        return [Proposal(mask=mask, score=r.score) for mask, r in zip(masks, regions)]
