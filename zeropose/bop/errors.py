"""Pose error functions, as defined by the BOP toolkit (``bop_toolkit_lib/pose_error.py``).

Poses are given as ``R`` (3, 3) and ``t`` (3,) mm of ``cam_from_model``. Symmetries are
(4, 4) ``model_from_model`` transforms (see :func:`zeropose.bop.symmetries.symmetry_transforms`);
``None`` means the identity only. Errors are in mm (MSSD, ADD, ADI), px (MSPD) or a
fraction of pixels (VSD); any normalisation happens in :mod:`zeropose.bop.scores`.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np
from scipy.spatial import cKDTree

from zeropose.geometry.checks import check_shape

# Symmetries processed per batch (bounds memory at about 24 * batch * N bytes).
_SYM_BATCH = 32

RenderDepth = Callable[[np.ndarray, np.ndarray, tuple[int, int]], np.ndarray]


def _Rt(R: np.ndarray, t: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    R = check_shape(f"R_{name}", R, (3, 3)).astype(np.float64)
    t = np.asarray(t, dtype=np.float64)
    if t.size != 3:
        raise ValueError(f"t_{name} must have 3 values ((3,) or (3, 1)), got shape {t.shape}")
    return R, t.reshape(3)


def _points(pts: np.ndarray) -> np.ndarray:
    pts = check_shape("pts", pts, (None, 3)).astype(np.float64)
    if len(pts) == 0:
        raise ValueError("pts must hold at least one point, got shape (0, 3)")
    return pts


def _syms(syms) -> np.ndarray:
    if syms is None:
        return np.eye(4)[None]
    S = np.asarray(syms, dtype=np.float64)
    if S.ndim == 2:
        S = S[None]
    if S.ndim != 3 or S.shape[1:] != (4, 4) or S.shape[0] == 0:
        raise ValueError(f"syms must be a non-empty sequence of (4, 4) transforms, got shape {S.shape}")
    return S


def _gt_sym_poses(R_g: np.ndarray, t_g: np.ndarray, S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Poses ``T_g @ S_k`` as in the toolkit: rotations (S, 3, 3), translations (S, 3, 1)."""
    Rs = np.matmul(R_g, S[:, :3, :3])
    ts = S[:, :3, 3] @ R_g.T + t_g
    return Rs, ts[:, :, None]


def _max_dist_sq_per_sym(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a (3, N) or (C, 3, N), b (C, 3, N) coordinates-first -> (C,) max squared distance."""
    d = b - a
    d2 = d[:, 0] ** 2
    d2 += d[:, 1] ** 2
    if d.shape[1] == 3:
        d2 += d[:, 2] ** 2
    return d2.max(axis=1)


def mssd(R_e, t_e, R_g, t_g, pts: np.ndarray, syms=None) -> float:
    """Maximum Symmetry-aware Surface Distance, mm.

    min over symmetries S of max over model points p of ``|T_e p - T_g S p|``.
    R_* (3, 3), t_* (3,) mm; pts (N, 3) model points mm; syms (S, 4, 4) or list, or None.
    """
    R_e, t_e = _Rt(R_e, t_e, "e")
    R_g, t_g = _Rt(R_g, t_g, "g")
    P = np.ascontiguousarray(_points(pts).T)  # (3, N)
    S = _syms(syms)
    pe = R_e @ P + t_e[:, None]
    Rs, ts = _gt_sym_poses(R_g, t_g, S)
    best = np.inf
    for k in range(0, len(S), _SYM_BATCH):
        pg = np.matmul(Rs[k : k + _SYM_BATCH], P) + ts[k : k + _SYM_BATCH]
        best = min(best, float(_max_dist_sq_per_sym(pe, pg).min()))
    return float(np.sqrt(best))


def _project(cam: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Camera points coordinates-first (..., 3, N) -> pixels (..., 2, N), like the toolkit
    (full K, no z > 0 check)."""
    h = np.matmul(K, cam)
    return h[..., :2, :] / h[..., 2:3, :]


def mspd(R_e, t_e, R_g, t_g, K: np.ndarray, pts: np.ndarray, syms=None) -> float:
    """Maximum Symmetry-aware Projection Distance, px.

    min over symmetries S of max over model points p of ``|proj(T_e p) - proj(T_g S p)|``.
    K (3, 3); other arguments as in :func:`mssd`.
    """
    R_e, t_e = _Rt(R_e, t_e, "e")
    R_g, t_g = _Rt(R_g, t_g, "g")
    K = check_shape("K", K, (3, 3)).astype(np.float64)
    P = np.ascontiguousarray(_points(pts).T)
    S = _syms(syms)
    uv_e = _project(R_e @ P + t_e[:, None], K)
    Rs, ts = _gt_sym_poses(R_g, t_g, S)
    best = np.inf
    for k in range(0, len(S), _SYM_BATCH):
        uv_g = _project(np.matmul(Rs[k : k + _SYM_BATCH], P) + ts[k : k + _SYM_BATCH], K)
        best = min(best, float(_max_dist_sq_per_sym(uv_e, uv_g).min()))
    return float(np.sqrt(best))


def add(R_e, t_e, R_g, t_g, pts: np.ndarray) -> float:
    """ADD: mean distance between corresponding model points (N, 3) in the two poses, mm."""
    R_e, t_e = _Rt(R_e, t_e, "e")
    R_g, t_g = _Rt(R_g, t_g, "g")
    pts = _points(pts)
    return float(np.linalg.norm(pts @ R_e.T + t_e - (pts @ R_g.T + t_g), axis=1).mean())


def adi(R_e, t_e, R_g, t_g, pts: np.ndarray) -> float:
    """ADI (ADD-S): mean distance from each GT-posed point to the nearest estimate-posed point, mm."""
    R_e, t_e = _Rt(R_e, t_e, "e")
    R_g, t_g = _Rt(R_g, t_g, "g")
    pts = _points(pts)
    dists, _ = cKDTree(pts @ R_e.T + t_e).query(pts @ R_g.T + t_g, k=1)
    return float(dists.mean())


def depth_to_dist(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Depth (H, W) mm -> distance from the camera centre (H, W) float64 mm (0 stays 0)."""
    depth = check_shape("depth", depth, (None, None)).astype(np.float64)
    K = check_shape("K", K, (3, 3))
    h, w = depth.shape
    x = (np.arange(w, dtype=np.float64) - K[0, 2]) / K[0, 0]
    y = (np.arange(h, dtype=np.float64) - K[1, 2]) / K[1, 1]
    return depth * np.sqrt(x[None, :] ** 2 + y[:, None] ** 2 + 1.0)


def _visib_mask(d_test: np.ndarray, d_model: np.ndarray, delta: float) -> np.ndarray:
    """BOP19 visibility: model pixel visible where it is not behind the scene by > delta, or
    where the scene depth is missing."""
    # float32 difference, as the toolkit, so pixels right at delta fall the same way.
    diff = d_model.astype(np.float32) - d_test.astype(np.float32)
    return (d_model > 0) & ((diff <= delta) | (d_test == 0))


def vsd(
    depth_est: np.ndarray,
    depth_gt: np.ndarray,
    depth_test: np.ndarray,
    K: np.ndarray,
    delta: float,
    taus: Sequence[float],
    normalized_by_diameter: bool,
    diameter: float,
    cost_type: str = "step",
) -> list[float]:
    """Visible Surface Discrepancy (BOP19 visibility), one error in [0, 1] per tau.

    depth_est, depth_gt: (H, W) float mm renders of the model at the estimated and GT pose
    (0 = no model); depth_test: (H, W) float mm scene depth (0 = missing); K (3, 3);
    delta: visibility tolerance mm; taus: misalignment tolerances (fractions of the
    diameter if ``normalized_by_diameter``, else mm); cost_type "step" or "tlinear".
    """
    d_est = check_shape("depth_est", depth_est, (None, None))
    d_gt = check_shape("depth_gt", depth_gt, d_est.shape)
    d_test = check_shape("depth_test", depth_test, d_est.shape)
    K = check_shape("K", K, (3, 3)).astype(np.float64)
    taus = [float(x) for x in taus]
    if not taus or min(taus) <= 0:
        raise ValueError(f"taus must be a non-empty list of values > 0, got {taus}")
    if cost_type not in ("step", "tlinear"):
        raise ValueError(f"cost_type must be 'step' or 'tlinear', got {cost_type!r}")
    if normalized_by_diameter and not diameter > 0:
        raise ValueError(f"diameter must be > 0 when normalized_by_diameter, got {diameter}")

    dist_test = depth_to_dist(d_test, K)
    dist_gt = depth_to_dist(d_gt, K)
    dist_est = depth_to_dist(d_est, K)
    visib_gt = _visib_mask(dist_test, dist_gt, delta)
    visib_est = _visib_mask(dist_test, dist_est, delta) | (visib_gt & (dist_est > 0))
    inter = visib_gt & visib_est
    union_count = int((visib_gt | visib_est).sum())
    if union_count == 0:
        return [1.0] * len(taus)
    comp_count = union_count - int(inter.sum())
    dists = np.abs(dist_gt[inter] - dist_est[inter])
    if normalized_by_diameter:
        dists = dists / float(diameter)
    errors = []
    for tau in taus:
        if cost_type == "step":
            cost = float(np.count_nonzero(dists >= tau))
        else:
            cost = float(np.minimum(dists / tau, 1.0).sum())
        errors.append((cost + comp_count) / float(union_count))
    return errors


def vsd_from_poses(
    cam_from_model_est: np.ndarray,
    cam_from_model_gt: np.ndarray,
    depth_test: np.ndarray,
    K: np.ndarray,
    render_depth: RenderDepth,
    delta: float,
    taus: Sequence[float],
    normalized_by_diameter: bool,
    diameter: float,
    cost_type: str = "step",
) -> list[float]:
    """VSD of two poses (4, 4): renders both with ``render_depth(cam_from_model, K, (W, H))
    -> (H, W) float mm`` and calls :func:`vsd`. depth_test (H, W) float mm; K (3, 3)."""
    T_e = check_shape("cam_from_model_est", cam_from_model_est, (4, 4))
    T_g = check_shape("cam_from_model_gt", cam_from_model_gt, (4, 4))
    d_test = check_shape("depth_test", depth_test, (None, None))
    size = (int(d_test.shape[1]), int(d_test.shape[0]))
    d_est = check_shape("rendered depth (est)", render_depth(T_e, K, size), d_test.shape)
    d_gt = check_shape("rendered depth (gt)", render_depth(T_g, K, size), d_test.shape)
    return vsd(d_est, d_gt, d_test, K, delta, taus, normalized_by_diameter, diameter, cost_type)


def viewpoint_error_deg(cam_from_model_a: np.ndarray, cam_from_model_b: np.ndarray, center: np.ndarray) -> float:
    """Angle in degrees between the viewing directions of two poses.

    The viewing direction of a pose (4, 4) is the unit vector from the camera centre to the
    object centre ``center`` (3,) mm, expressed in the model frame. Rotations about that
    line (in-plane rotations) and distance changes do not count.
    """
    dirs = []
    c = np.asarray(center, dtype=np.float64).reshape(-1)
    if c.shape != (3,):
        raise ValueError(f"center must have shape (3,), got {np.asarray(center).shape}")
    for name, T in (("cam_from_model_a", cam_from_model_a), ("cam_from_model_b", cam_from_model_b)):
        T = check_shape(name, T, (4, 4)).astype(np.float64)
        cam_in_model = -T[:3, :3].T @ T[:3, 3]
        v = c - cam_in_model
        n = np.linalg.norm(v)
        if n == 0:
            raise ValueError(f"{name}: the camera is at the object centre")
        dirs.append(v / n)
    return float(np.degrees(np.arccos(np.clip(dirs[0] @ dirs[1], -1.0, 1.0))))
