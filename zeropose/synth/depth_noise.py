"""Kinect/RealSense-like depth degradation of an exact rendered depth map.

Effects: holes at depth discontinuities, in the projector's shadow, on dark (low-albedo)
surfaces, at grazing angles and in random blobs; lateral jitter; axial noise growing with
z^2; optional disparity quantisation. Quantisation to the PNG's unit happens when writing.
"""

from __future__ import annotations

import numpy as np

from zeropose.geometry.checks import check_shape
from zeropose.synth.config import DepthNoiseConfig

_NEIGHBOURS = ((0, 1), (1, 0), (0, -1), (-1, 0))


def _shifted(a: np.ndarray, dy: int, dx: int, fill) -> np.ndarray:
    """a[y + dy, x + dx] with ``fill`` outside."""
    out = np.full_like(a, fill)
    H, W = a.shape
    ys, yd = (slice(dy, H), slice(0, H - dy)) if dy >= 0 else (slice(0, H + dy), slice(-dy, H))
    xs, xd = (slice(dx, W), slice(0, W - dx)) if dx >= 0 else (slice(0, W + dx), slice(-dx, W))
    out[yd, xd] = a[ys, xs]
    return out


def depth_edges(depth_mm: np.ndarray, threshold_mm: float, relative: float = 0.02) -> np.ndarray:
    """(H, W) bool: valid pixels of ``depth_mm`` (H, W) float mm (0 = missing) next to a jump
    larger than max(threshold_mm, relative * z) or next to a missing pixel (inside the image)."""
    d = check_shape("depth_mm", depth_mm, (None, None)).astype(np.float32)
    valid = d > 0
    thr = np.maximum(np.float32(threshold_mm), np.float32(relative) * d)
    edge = np.zeros(d.shape, dtype=bool)
    for dy, dx in _NEIGHBOURS:
        nb = _shifted(d, dy, dx, np.float32(-1.0))  # -1 = outside the image: not an edge
        edge |= (nb == 0) | ((nb > 0) & (np.abs(nb - d) > thr))
    return edge & valid


def grazing_angles_deg(depth_mm: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(H, W) float32 angle (deg) between the surface normal (from central depth differences)
    and the viewing ray for ``depth_mm`` (H, W) float mm with intrinsics ``K`` (3, 3); 0 where
    the normal is undefined (a missing neighbour, the image border)."""
    d = check_shape("depth_mm", depth_mm, (None, None)).astype(np.float32)
    K = check_shape("K", K, (3, 3))
    H, W = d.shape
    ang = np.zeros((H, W), dtype=np.float32)
    if H < 3 or W < 3:
        return ang
    u = ((np.arange(W) - K[0, 2]) / K[0, 0]).astype(np.float32)[None, :]
    v = ((np.arange(H) - K[1, 2]) / K[1, 1]).astype(np.float32)[:, None]
    X, Y = u * d, v * d
    c = (slice(1, -1), slice(1, -1))

    def diff(a, axis):
        return (a[1:-1, 2:] - a[1:-1, :-2]) if axis == 1 else (a[2:, 1:-1] - a[:-2, 1:-1])

    ax, ay, az = diff(X, 1), diff(Y, 1), diff(d, 1)  # d P / du
    bx, by, bz = diff(X, 0), diff(Y, 0), diff(d, 0)  # d P / dv
    nx, ny, nz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
    px, py, pz = X[c], Y[c], d[c]
    dot = np.abs(nx * px + ny * py + nz * pz)
    den = np.sqrt((nx * nx + ny * ny + nz * nz) * (px * px + py * py + pz * pz))
    ok = (d[1:-1, 2:] > 0) & (d[1:-1, :-2] > 0) & (d[2:, 1:-1] > 0) & (d[:-2, 1:-1] > 0) & (den > 0)
    cos = np.where(ok, dot / np.where(ok, den, 1.0), 1.0)
    ang[c] = np.degrees(np.arccos(np.clip(cos, 0.0, 1.0)))
    return ang


def projector_shadow(depth_mm: np.ndarray, K: np.ndarray, baseline_mm: float, margin_px: float = 0.25) -> np.ndarray:
    """(H, W) bool: valid pixels that a projector (or second camera) displaced by
    ``baseline_mm`` along +x cannot see because nearer surfaces hide them.

    depth_mm: (H, W) float mm (0 = missing); K: (3, 3). A pixel at column u with disparity
    d = fx * b / z lands at u - d in the projector; it is hidden when a pixel to its right lands
    further left (by more than ``margin_px``).
    """
    d = check_shape("depth_mm", depth_mm, (None, None)).astype(np.float64)
    K = check_shape("K", K, (3, 3))
    if baseline_mm <= 0:
        return np.zeros(d.shape, dtype=bool)
    valid = d > 0
    u = np.arange(d.shape[1], dtype=np.float64)[None, :]
    xp = np.where(valid, u - K[0, 0] * baseline_mm / np.where(valid, d, 1.0), np.inf)
    suffix_min = np.minimum.accumulate(xp[:, ::-1], axis=1)[:, ::-1]
    right_min = np.full_like(xp, np.inf)
    right_min[:, :-1] = suffix_min[:, 1:]
    return valid & (xp > right_min + margin_px)


def _blob_mask(shape: tuple[int, int], cfg: DepthNoiseConfig, rng: np.random.Generator) -> np.ndarray:
    import cv2

    H, W = shape
    m = np.zeros((H, W), dtype=np.uint8)
    for _ in range(int(rng.integers(cfg.blobs[0], cfg.blobs[1] + 1))):
        c = (int(rng.integers(0, W)), int(rng.integers(0, H)))
        ax = (max(1, int(round(rng.uniform(*cfg.blob_radius_px)))), max(1, int(round(rng.uniform(*cfg.blob_radius_px)))))
        cv2.ellipse(m, c, ax, float(rng.uniform(0, 180)), 0, 360, 1, thickness=-1)
    return m.astype(bool)


def drop_probability(depth_mm: np.ndarray, K: np.ndarray, luminance: np.ndarray | None, cfg: DepthNoiseConfig) -> np.ndarray:
    """(H, W) float32 probability that each pixel of ``depth_mm`` (H, W) float mm returns no depth
    (edges, projector shadow = 1, dark surfaces, grazing angles); ``luminance`` (H, W) float in
    [0, 1] of the rendered colour image, or None to skip the dark-surface term."""
    import cv2

    d = check_shape("depth_mm", depth_mm, (None, None)).astype(np.float32)
    keep = np.ones(d.shape, dtype=np.float32)
    edges = depth_edges(d, cfg.edge_threshold_mm)
    if cfg.edge_width_px > 1:
        k = 2 * cfg.edge_width_px - 1
        edges = cv2.dilate(edges.astype(np.uint8), np.ones((k, k), np.uint8)).astype(bool) & (d > 0)
    keep[edges] *= 1.0 - cfg.edge_drop_prob
    keep[projector_shadow(d, K, cfg.shadow_baseline_mm)] = 0.0
    keep[grazing_angles_deg(d, K) > cfg.grazing_deg] *= 1.0 - cfg.grazing_drop_prob
    if luminance is not None and cfg.dark_threshold > 0:
        lum = check_shape("luminance", luminance, d.shape).astype(np.float32)
        keep *= 1.0 - cfg.dark_drop_prob * np.clip((cfg.dark_threshold - lum) / cfg.dark_threshold, 0.0, 1.0)
    return (1.0 - keep).astype(np.float32)


def degrade_depth(
    depth_mm: np.ndarray, K: np.ndarray, luminance: np.ndarray | None, cfg: DepthNoiseConfig, rng: np.random.Generator
) -> np.ndarray:
    """Sensor-like copy of the exact ``depth_mm`` (H, W) float32 mm (0 = missing).

    K: (3, 3) intrinsics; luminance: (H, W) float in [0, 1] (dark surfaces lose depth) or None.
    Returns (H, W) float32 mm, 0 = missing. ``cfg.enabled`` False returns a copy unchanged.
    """
    import cv2

    d = check_shape("depth_mm", depth_mm, (None, None)).astype(np.float32)
    K = check_shape("K", np.asarray(K, dtype=np.float64), (3, 3))
    if not cfg.enabled:
        return d.copy()
    H, W = d.shape
    p = drop_probability(d, K, luminance, cfg)
    out = np.where(rng.random((H, W), dtype=np.float32) < p, np.float32(0.0), d)
    out[_blob_mask((H, W), cfg, rng)] = 0.0
    if cfg.lateral_px > 0:
        gx, gy = np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32))
        mx = gx + rng.normal(0.0, cfg.lateral_px, (H, W)).astype(np.float32)
        my = gy + rng.normal(0.0, cfg.lateral_px, (H, W)).astype(np.float32)
        out = cv2.remap(out, mx, my, interpolation=cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE)
    valid = out > 0
    sigma = cfg.sigma_const_mm + cfg.sigma_quad * out.astype(np.float64) ** 2
    noisy = out + (rng.standard_normal((H, W)) * sigma).astype(np.float32)
    if cfg.disparity_step_px > 0 and cfg.shadow_baseline_mm > 0:
        fb = K[0, 0] * cfg.shadow_baseline_mm
        disp = np.round(fb / np.where(valid, noisy, 1.0) / cfg.disparity_step_px) * cfg.disparity_step_px
        noisy = np.where(disp > 0, fb / np.maximum(disp, 1e-9), 0.0).astype(np.float32)
    return np.where(valid & (noisy > 0), noisy, np.float32(0.0)).astype(np.float32)


__all__ = ["depth_edges", "grazing_angles_deg", "projector_shadow", "drop_probability", "degrade_depth"]
