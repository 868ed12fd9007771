"""Fit measures of a pose against the observed depth."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from zeropose.geometry.camera import project
from zeropose.geometry.checks import check_shape
from zeropose.geometry.transforms import apply_transform


def visible_points(points_cam: np.ndarray, K: np.ndarray, size: tuple[int, int], tol_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """Which camera-frame model points (N, 3) mm are visible (not self-occluded), by a point z-buffer.

    The buffer is coarsened until each cell holds several points, so sparse surface samples
    do not leak through the front surface. Returns (visible (N,) bool, pixels (N, 2) int64).
    """
    pts = check_shape("points_cam", points_cam, (None, 3))
    W, H = size
    front = pts[:, 2] > 1e-3
    uv = np.full((len(pts), 2), -1, dtype=np.int64)
    if not front.any():
        return np.zeros(len(pts), bool), uv
    uvf = project(pts[front], K)
    uvi = np.round(uvf).astype(np.int64)
    inside = (uvi[:, 0] >= 0) & (uvi[:, 0] < W) & (uvi[:, 1] >= 0) & (uvi[:, 1] < H)
    idx_front = np.nonzero(front)[0]
    uv[idx_front] = uvi
    vis = np.zeros(len(pts), bool)
    if not inside.any():
        return vis, uv
    sel = idx_front[inside]
    p_uv = uvi[inside]
    z = pts[sel, 2]
    span = np.ptp(p_uv, axis=0) + 1
    area = float(span[0] * span[1])
    cell = max(1, int(np.ceil(np.sqrt(4.0 * area / max(len(sel), 1)))))
    cu, cv = p_uv[:, 0] // cell, p_uv[:, 1] // cell
    ncols = W // cell + 1
    key = cv * ncols + cu
    zbuf = np.full((H // cell + 1) * ncols, np.inf)
    np.minimum.at(zbuf, key, z)
    vis[sel] = z <= zbuf[key] + tol_mm
    return vis, uv


@dataclass(frozen=True, eq=False)
class PosedModel:
    """Model points posed in the camera and z-buffered once, shared by the fit measures.

    points_cam (N, 3) float64 mm; visible (N,) bool (in the image, not self-occluded);
    pixels (N, 2) int64 (u, v; -1 behind the camera). Made by :func:`pose_model`.
    """

    cam_from_model: np.ndarray
    points_cam: np.ndarray
    visible: np.ndarray
    pixels: np.ndarray


def pose_model(cam_from_model: np.ndarray, model_points: np.ndarray, size: tuple[int, int], K: np.ndarray, tol_mm: float) -> PosedModel:
    """Pose model_points (N, 3) float mm by cam_from_model (4, 4) and z-buffer them in an
    image of ``size`` (W, H) px with intrinsics K (3, 3)."""
    T = check_shape("cam_from_model", cam_from_model, (4, 4))
    pts = apply_transform(T, np.asarray(model_points, dtype=np.float64))
    vis, uv = visible_points(pts, K, size, tol_mm)
    return PosedModel(np.asarray(T, np.float64), pts, vis, uv)


def _posed(posed: PosedModel | None, cam_from_model, model_points, depth: np.ndarray, K, tol_mm) -> PosedModel:
    if posed is not None:
        if posed.points_cam.shape != (len(model_points), 3):
            raise ValueError(f"posed holds {posed.points_cam.shape[0]} points, model_points has {len(model_points)}")
        if not np.array_equal(posed.cam_from_model, np.asarray(cam_from_model, np.float64)):
            raise ValueError("posed was made at another cam_from_model than the one given")
        return posed
    return pose_model(cam_from_model, model_points, (depth.shape[1], depth.shape[0]), K, tol_mm)


def _judged_depths(pm: PosedModel, depth: np.ndarray, tol_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """(model z, observed z), each (J,) float mm, of the posed model's visible points that the
    depth measures judge: observed depth known (> 0) and not in front of the model by more than
    ``tol_mm`` (an occluder hides the model there)."""
    pts, vis, uv = pm.points_cam, pm.visible, pm.pixels
    z_model = pts[vis, 2]
    z_obs = depth[uv[vis, 1], uv[vis, 0]]
    judged = (z_obs > 0) & (z_obs >= z_model - tol_mm)
    return z_model[judged], z_obs[judged]


def _judged(cam_from_model: np.ndarray, model_points: np.ndarray, depth_mm: np.ndarray, K: np.ndarray, tol_mm: float,
            posed: PosedModel | None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_judged_depths` of the pose (``posed``, or z-buffered here), the inputs checked:
    what :func:`depth_fit` and :func:`depth_residual` both measure."""
    check_shape("cam_from_model", cam_from_model, (4, 4))
    depth = check_shape("depth_mm", depth_mm, (None, None))
    return _judged_depths(_posed(posed, cam_from_model, model_points, depth, K, tol_mm), depth, tol_mm)


def depth_fit(
    cam_from_model: np.ndarray,
    model_points: np.ndarray,
    depth_mm: np.ndarray,
    K: np.ndarray,
    tol_mm: float,
    *,
    posed: PosedModel | None = None,
) -> float:
    """Fraction (0..1) of the model's visible points at the pose whose observed depth agrees.

    cam_from_model (4, 4); model_points (N, 3) float32 mm; depth_mm (H, W) float32 (0 =
    missing); points with missing observed depth, or hidden behind something closer than
    the model (occlusion), are left out of the fraction. 0 when nothing can be judged.
    ``posed``: the same pose already made by :func:`pose_model` (saves the z-buffer).
    """
    z_model, z_obs = _judged(cam_from_model, model_points, depth_mm, K, tol_mm, posed)
    if len(z_model) == 0:
        return 0.0
    return float((np.abs(z_obs - z_model) <= tol_mm).sum() / len(z_model))


def depth_residual(
    cam_from_model: np.ndarray,
    model_points: np.ndarray,
    depth_mm: np.ndarray,
    K: np.ndarray,
    tol_mm: float,
    *,
    posed: PosedModel | None = None,
) -> float:
    """Mean depth disagreement (0..1) of the model's visible points at the pose: |observed -
    model depth| / ``tol_mm``, capped at 1, over the points :func:`depth_fit` judges (observed,
    not hidden behind something closer). A finer measure than the agreeing fraction: two poses
    that both lie within the tolerance almost everywhere (a box and its 180-degree turn, whose
    surfaces differ by a few mm) still differ in it. 1 when nothing can be judged.

    cam_from_model (4, 4); model_points (N, 3) float32 mm; depth_mm (H, W) float32 (0 = missing).
    """
    if not tol_mm > 0:
        raise ValueError(f"tol_mm must be > 0, got {tol_mm}")
    z_model, z_obs = _judged(cam_from_model, model_points, depth_mm, K, tol_mm, posed)
    if len(z_model) == 0:
        return 1.0
    return float(np.minimum(np.abs(z_obs - z_model) / tol_mm, 1.0).mean())


def _silhouette(pm: PosedModel, size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, int] | None:
    """(model depth image (H, W) float32 mm, 0 = none; silhouette (H, W) uint8; the sampling gap
    px it was closed over) of a posed model in an image of ``size`` (W, H); None when fewer
    than 10 points are visible."""
    import cv2

    W, H = size
    pts, vis, uv = pm.points_cam, pm.visible, pm.pixels
    if vis.sum() < 10:
        return None
    u, v, z = uv[vis, 0], uv[vis, 1], pts[vis, 2]
    zimg = np.zeros((H, W), np.float32)
    order = np.argsort(-z)  # nearest written last
    zimg[v[order], u[order]] = z[order]
    occ = (zimg > 0).astype(np.uint8)
    span = np.ptp(np.stack([u, v], 1), axis=0) + 1
    gap = max(1, int(np.ceil(np.sqrt(span[0] * span[1] / max(len(u), 1)))))
    kernel = np.ones((2 * gap + 1, 2 * gap + 1), np.uint8)
    return zimg, cv2.morphologyEx(occ, cv2.MORPH_CLOSE, kernel), gap


def model_silhouette(posed: PosedModel, size: tuple[int, int]) -> np.ndarray:
    """(H, W) bool: the pixels a posed model covers (made by :func:`pose_model` for an image of
    ``size`` (W, H)): its visible points' pixels, closed over their sampling gap. All False
    when fewer than 10 points are visible. The silhouette :func:`silhouette_support` judges."""
    W, H = size
    uv = posed.pixels[posed.visible]
    if len(uv) and (uv[:, 0].max() >= W or uv[:, 1].max() >= H):
        raise ValueError(f"posed was made for a larger image than size {(W, H)} (W, H): its pixels reach "
                         f"{(int(uv[:, 0].max()), int(uv[:, 1].max()))}")
    drawn = _silhouette(posed, (W, H))
    return np.zeros((H, W), bool) if drawn is None else drawn[1].astype(bool)


def silhouette_support(
    cam_from_model: np.ndarray,
    model_points: np.ndarray,
    depth_mm: np.ndarray,
    K: np.ndarray,
    tol_mm: float,
    ring_px: int = 3,
    mask: np.ndarray | None = None,
    *,
    posed: PosedModel | None = None,
) -> float | tuple[float, float]:
    """Fraction (0..1) of the posed model's outer silhouette ring where the observation shows a
    depth jump (background behind, an occluder in front, or missing depth), as a real object's
    outline does; a pose fitted into the middle of a larger surface (a box face laid into a
    table top) has no jump around it and scores low. 0 when nothing projects into the image.
    With ``mask`` (H, W) bool (the instance's mask) it also returns the mask coverage: the
    fraction of the mask's pixels that the posed model's silhouette covers.

    cam_from_model (4, 4); model_points (N, 3) float32 mm; depth_mm (H, W) float32 (0 = missing).
    """
    import cv2

    depth = check_shape("depth_mm", depth_mm, (None, None))
    H, W = depth.shape
    pm = _posed(posed, cam_from_model, model_points, depth, K, tol_mm)
    drawn = _silhouette(pm, (W, H))
    if drawn is None:
        return (0.0, 0.0) if mask is not None else 0.0
    zimg, sil, gap = drawn
    # model depth spread over the silhouette and just beyond it (max over -z = nearest surface)
    neg = np.where(zimg > 0, -zimg, -np.float32(1e9))
    near = -cv2.dilate(neg, np.ones((2 * (gap + ring_px) + 1,) * 2, np.uint8))
    ring = cv2.dilate(sil, np.ones((2 * ring_px + 1,) * 2, np.uint8)).astype(bool) & ~sil.astype(bool)
    ring &= near < 1e8
    coverage = 0.0
    if mask is not None:
        m = np.asarray(mask, bool)
        coverage = float((m & sil.astype(bool)).sum() / max(m.sum(), 1))
    if ring.sum() < 10:
        return (0.0, coverage) if mask is not None else 0.0
    obs = depth[ring]
    zm = near[ring]
    jump = (obs <= 0) | (np.abs(obs - zm) > tol_mm)
    return (float(jump.mean()), coverage) if mask is not None else float(jump.mean())
