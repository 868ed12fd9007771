"""Pose verification beyond the paper: near-symmetric flips, ICP, depth and colour agreement.

Box-like and basket-like objects look almost the same turned 180 degrees about one of their
axes; Chamfer distance from the scene to the model cannot tell the two apart. Each flip of the
registered pose about the model's bounding-box axes (through its centre) is refined by ICP of
the scene points onto the model surface (point-to-point, point-to-plane on the normals of the
model's surface samples, or both ways) and scored by how well it explains the observation:
the depth fit, plus colour agreement when the model has colours, less the depth residual (the
mean depth disagreement, which still sees the few mm by which a turn differs inside the tolerance).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from zeropose.geometry.checks import check_shape
from zeropose.geometry.transforms import invert_transform
from zeropose.pipeline.fit import PosedModel, depth_fit, depth_residual, pose_model
from zeropose.registration.icp import icp
from zeropose.registration.neighbours import NeighbourGrid
from zeropose.registration.pointcloud import estimate_normals


@dataclass(frozen=True)
class Hypothesis:
    cam_from_model: np.ndarray
    depth_fit: float
    colour: float  # -1..1 agreement of model and observed colours (0 when unknown)
    quality: float  # depth fit + colour_weight x colour - residual_weight x depth residual: what verification ranks by
    posed: PosedModel | None = None  # the model z-buffered at this pose (reusable by other fit measures)


def flips_about_center(center: np.ndarray) -> list[np.ndarray]:
    """The three 180-degree ``model_from_model`` turns (4, 4) about the bbox axes through ``center``."""
    c = np.asarray(center, dtype=np.float64).reshape(3)
    out = []
    for axis in range(3):
        R = -np.eye(3)
        R[axis, axis] = 1.0
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = c - R @ c
        out.append(T)
    return out


_ICP_WAYS = {"point_to_point": ("point_to_point",), "point_to_plane": ("point_to_plane",),
             "both": ("point_to_point", "point_to_plane")}

MARGIN = 0.02  # how much better (depth fit + colour) another pose must be to replace the one in hand

_DARK = 30.0  # added to r + g + b before dividing: the chromaticity of dark pixels is mostly noise


def chromaticity(colours: np.ndarray) -> np.ndarray:
    """(N, 3) float64 ``rgb / (r + g + b + 30)`` of colours (N, 3) in 0..255: the colour without
    how brightly it is lit (the +30 damps dark pixels, whose ratios are noise)."""
    c = check_shape("colours", colours, (None, 3)).astype(np.float64)
    return c / (c.sum(axis=1, keepdims=True) + _DARK)


def colour_agreement(
    cam_from_model: np.ndarray, model_points: np.ndarray, model_colors: np.ndarray, rgb: np.ndarray, depth_mm: np.ndarray,
    K: np.ndarray, tol_mm: float, *, posed: PosedModel | None = None,
) -> float:
    """Correlation (-1..1) of the :func:`chromaticity` of model colours (N, 3) uint8 and of the
    observed colours at the visible, depth-agreeing points, after removing each side's mean; 0
    when fewer than 20 points can be compared or the model's colours there are flat.
    Chromaticity, not raw colour: an observed surface is shaded (brighter facing the light),
    its texture colours are not, and on bop_synth the shading swamped the raw correlation (0.36
    on average at the true pose of the textured bottle) and picked the wrong side of textured
    near-symmetric parts. ``posed``: this pose already made by
    :func:`~zeropose.pipeline.fit.pose_model`."""
    check_shape("model_colors", model_colors, (len(model_points), 3))
    H, W = depth_mm.shape
    pm = posed if posed is not None else pose_model(cam_from_model, model_points, (W, H), K, tol_mm)
    pts, vis, uv = pm.points_cam, pm.visible, pm.pixels
    if vis.sum() < 20:
        return 0.0
    u, v = uv[vis, 0], uv[vis, 1]
    z_obs = depth_mm[v, u]
    ok = (z_obs > 0) & (np.abs(z_obs - pts[vis, 2]) <= tol_mm)
    if ok.sum() < 20:
        return 0.0
    mod_rgb = model_colors[vis][ok].astype(np.float64)
    if np.sqrt(((mod_rgb - mod_rgb.mean(axis=0)) ** 2).mean()) < 4.0:
        return 0.0  # flat colours there: nothing to compare
    obs = chromaticity(rgb[v[ok], u[ok]])
    mod = chromaticity(mod_rgb)
    obs -= obs.mean(axis=0)
    mod -= mod.mean(axis=0)
    den = np.sqrt((obs**2).sum() * (mod**2).sum())
    if den < 1e-12:
        return 0.0
    return float((obs * mod).sum() / den)


def model_normals(model_points: np.ndarray, radius_factor: float = 3.0, max_nn: int = 30) -> np.ndarray:
    """Unit normals (M, 3) float64 of a model's surface samples (M, 3) float mm, M >= 3: PCA of
    up to ``max_nn`` neighbours within ``radius_factor`` x the samples' median spacing (distance
    to the nearest other sample), as :func:`~zeropose.registration.pointcloud.estimate_normals`
    makes them (a sample with fewer than 3 there, in a sparse spot of random samples, gets the
    whole cloud's plane normal). The sign is arbitrary: a point-to-plane step does not use it."""
    pts = check_shape("model_points", model_points, (None, 3)).astype(np.float64)
    if len(pts) < 3:
        raise ValueError(f"model_normals needs at least 3 points, got shape {pts.shape}")
    if not radius_factor > 0:
        raise ValueError(f"radius_factor must be > 0, got {radius_factor}")
    d, _ = cKDTree(pts).query(pts, 2)
    return estimate_normals(pts, radius_factor * max(float(np.median(d[:, 1])), 1e-6), max_nn)


def refine_to_scene(cam_from_model: np.ndarray, scene_pts: np.ndarray, model_pts: np.ndarray, cut_mm: float,
                    model_grid: NeighbourGrid | None = None, model_normals: np.ndarray | None = None) -> np.ndarray:
    """ICP of the scene points (N, 3) mm onto the model surface samples (M, 3) mm from a pose
    (``model_grid``: a :class:`NeighbourGrid` of ``model_pts``, when the caller already has one).
    With ``model_normals`` (M, 3) the step is point-to-plane: the scene then slides along the
    surface between the samples instead of snapping to them (samples a few mm apart left
    point-to-point poses a few mm off)."""
    cuts = [cut_mm * f for f in (2.0, 1.5, 1.0, 0.7, 0.5, 0.5, 0.5, 0.5)]
    if model_grid is None:
        model_grid = NeighbourGrid(model_pts, max(cut_mm, 1e-3))  # the cell sets speed only
    res = icp(np.asarray(scene_pts, np.float64), np.asarray(model_pts, np.float64), invert_transform(cam_from_model), cuts,
              target_grid=model_grid, target_normals=model_normals)
    return invert_transform(res.target_from_source)


def verify_pose(
    cam_from_model: np.ndarray,
    scene_pts: np.ndarray,
    model_points: np.ndarray,
    model_colors: np.ndarray | None,
    center: np.ndarray,
    rgb: np.ndarray,
    depth_mm: np.ndarray,
    K: np.ndarray,
    tol_mm: float,
    colour_weight: float = 0.5,
    margin: float = MARGIN,
    residual_weight: float = 3.0,
    model_normals: np.ndarray | None = None,
    icp: str = "point_to_point",
) -> Hypothesis:
    """The best of the pose and its three flips, by depth fit + colour (- ``residual_weight`` x
    :func:`~zeropose.pipeline.fit.depth_residual`); a flip replaces the best so far when it
    scores more than ``margin`` above it. Each flip is ICP-refined ``icp``: "point_to_point",
    "point_to_plane" (on ``model_normals`` (M, 3), see :func:`model_normals`) or "both" (each
    flip refined both ways, six hypotheses: point-to-plane lands between the samples of a solid
    part, point-to-point holds better where the normals are noisy, as on a woven basket). The
    default needs no normals; the estimator passes ``PipelineConfig.verify_icp`` ("both")."""
    if icp not in _ICP_WAYS:
        raise ValueError(f"icp must be one of {sorted(_ICP_WAYS)}, got {icp!r}")
    if icp != "point_to_point":
        if model_normals is None:
            raise ValueError(f"icp {icp!r} needs model_normals (see model_normals()), got None")
        check_shape("model_normals", model_normals, (len(model_points), 3))

    H, W = depth_mm.shape

    def score(T: np.ndarray) -> Hypothesis:
        pm = pose_model(T, model_points, (W, H), K, tol_mm)  # one z-buffer for both measures
        fit = depth_fit(T, model_points, depth_mm, K, tol_mm, posed=pm)
        col = 0.0
        if model_colors is not None:
            col = colour_agreement(T, model_points, model_colors, rgb, depth_mm, K, tol_mm, posed=pm)
        q = fit + colour_weight * col
        if residual_weight:
            q -= residual_weight * depth_residual(T, model_points, depth_mm, K, tol_mm, posed=pm)
        return Hypothesis(T, fit, col, q, pm)

    base = score(cam_from_model)
    best = base
    grid = NeighbourGrid(model_points, max(tol_mm, 1e-3))  # one grid for the three flips' ICP
    ways = [None if w == "point_to_point" else model_normals for w in _ICP_WAYS[icp]]
    for F in flips_about_center(center):
        for normals in ways:
            try:
                T = refine_to_scene(cam_from_model @ F, scene_pts, model_points, tol_mm, grid, normals)
            except (ValueError, np.linalg.LinAlgError):
                continue
            h = score(T)
            if h.quality > best.quality + margin:
                best = h
    return best
