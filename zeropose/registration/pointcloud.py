"""Deterministic point-cloud primitives: voxel grid averaging, capped subsampling, normals."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from zeropose.geometry.checks import check_shape


def voxel_downsample(points: np.ndarray, voxel: float) -> np.ndarray:
    """Average the points (N, 3) float of each occupied voxel of side ``voxel``.

    Returns (M, 3) float64, one point per voxel, in lexicographic voxel order (deterministic).
    """
    pts = check_shape("points", points, (None, 3)).astype(np.float64)
    if not voxel > 0:
        raise ValueError(f"voxel must be > 0, got {voxel}")
    if len(pts) == 0:
        return np.zeros((0, 3))
    keys = np.floor(pts / voxel).astype(np.int64)
    keys -= keys.min(axis=0)
    span = keys.max(axis=0) + 1
    if np.prod(span.astype(np.float64)) < 2**62:  # one int64 per voxel, same lexicographic order
        flat = (keys[:, 0] * span[1] + keys[:, 1]) * span[2] + keys[:, 2]
        _, inverse, counts = np.unique(flat, return_inverse=True, return_counts=True)
    else:  # pragma: no cover - absurd extents
        _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    out = np.zeros((len(counts), 3))
    for d in range(3):
        out[:, d] = np.bincount(inverse, weights=pts[:, d], minlength=len(counts))
    return out / counts[:, None]


def subsample_indices(n: int, max_points: int, seed: int) -> np.ndarray:
    """Sorted indices (min(n, max_points),) int64 of a seeded uniform subsample of ``range(n)``."""
    if n <= max_points:
        return np.arange(n)
    rng = np.random.default_rng(seed)
    return np.sort(rng.choice(n, size=max_points, replace=False))


def subsample_rows(points: np.ndarray, max_points: int, seed: int) -> np.ndarray:
    """At most ``max_points`` rows of ``points`` (N, ...), the :func:`subsample_indices` ones in
    input order when there are more (``points`` itself, not a copy, when there are not)."""
    if len(points) <= max_points:
        return points
    return points[subsample_indices(len(points), max_points, seed)]


def estimate_normals(points: np.ndarray, radius: float, max_nn: int) -> np.ndarray:
    """Unit normals (N, 3) float64 by PCA of up to ``max_nn`` neighbours within ``radius``.

    ``points`` (N, 3) float. open3d's estimator (multi-threaded C++, each point on its own, so
    deterministic); points with fewer than 3 neighbours get the normal of the whole cloud's
    best-fit plane. The sign is arbitrary; see :func:`orient_normals_towards`.
    """
    pts = check_shape("points", points, (None, 3)).astype(np.float64)
    n = len(pts)
    if n == 0:
        return np.zeros((0, 3))
    from zeropose.registration._open3d import require_open3d

    o3d = require_open3d()
    pcd = o3d.geometry.PointCloud()
    pcd.points = o3d.utility.Vector3dVector(np.ascontiguousarray(pts))
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=float(radius), max_nn=int(max_nn)))
    normals = np.asarray(pcd.normals, dtype=np.float64).copy()
    # open3d leaves (0, 0, 1) where fewer than 3 neighbours were found: find those points
    suspect = np.flatnonzero((normals[:, 0] == 0.0) & (normals[:, 1] == 0.0))
    if len(suspect):
        counts = cKDTree(pts).query_ball_point(pts[suspect], r=radius, return_length=True)
        few = suspect[np.asarray(counts) < 3]  # the point itself counts, as in open3d's search
        if len(few):
            c = pts - pts.mean(axis=0)
            _, gv = np.linalg.eigh(c.T @ c)
            normals[few] = gv[:, 0]
    return normals / np.linalg.norm(normals, axis=1, keepdims=True)


def orient_normals_towards(points: np.ndarray, normals: np.ndarray, viewpoint: np.ndarray) -> np.ndarray:
    """Flip normals (N, 3) so that each faces ``viewpoint`` (3,): ``n . (viewpoint - p) >= 0``."""
    pts = check_shape("points", points, (None, 3))
    nrm = check_shape("normals", normals, (len(pts), 3)).astype(np.float64)
    vp = np.asarray(viewpoint, dtype=np.float64).reshape(-1)
    check_shape("viewpoint", vp, (3,))
    flip = np.einsum("ij,ij->i", nrm, vp - pts) < 0
    out = nrm.copy()
    out[flip] *= -1.0
    return out


def orient_normals_outward(points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Flip normals (N, 3) to point away from the centroid of ``points`` (N, 3) (heuristic)."""
    pts = check_shape("points", points, (None, 3)).astype(np.float64)
    nrm = check_shape("normals", normals, (len(pts), 3)).astype(np.float64)
    flip = np.einsum("ij,ij->i", nrm, pts - pts.mean(axis=0)) < 0
    out = nrm.copy()
    out[flip] *= -1.0
    return out
