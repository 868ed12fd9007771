"""ICP in numpy (deterministic): point-to-point or point-to-plane, optionally feature-guided.

Convention: ``source`` points are mapped onto ``target`` points; the returned transform is
``target_from_source``. Correspondences farther than the current distance cut are dropped and
the rest are down-weighted smoothly (Tukey-like ``(1 - (d / cut)^2)^2``), which tolerates
partial overlap and outliers.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from zeropose.geometry.checks import check_shape
from zeropose.registration.rigid import rigid_weighted_unchecked


@dataclass(frozen=True)
class IcpResult:
    """``target_from_source`` (4, 4) float64; ``fitness``: fraction of source points with a
    correspondence under the cut at the last matching step, ``rmse`` over those (both measured
    before that step's update); ``iterations`` run."""

    target_from_source: np.ndarray
    fitness: float
    rmse: float
    iterations: int


def _point_to_plane_step(s: np.ndarray, q: np.ndarray, n: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Linearised point-to-plane step: (4, 4) increment for current source ``s``, targets ``q``."""
    a = np.empty((len(s), 6))  # [s x n, n] (M, 6); the cross product written out (np.cross's
    a[:, 0] = s[:, 1] * n[:, 2] - s[:, 2] * n[:, 1]  # per-call overhead is most of its cost here)
    a[:, 1] = s[:, 2] * n[:, 0] - s[:, 0] * n[:, 2]
    a[:, 2] = s[:, 0] * n[:, 1] - s[:, 1] * n[:, 0]
    a[:, 3:] = n
    b = -np.einsum("ij,ij->i", s - q, n)
    aw = (a * w[:, None]).T
    A = aw @ a
    rhs = aw @ b
    A += 1e-9 * np.trace(A) * np.eye(6) + 1e-12 * np.eye(6)
    x = np.linalg.solve(A, rhs)
    wx, wy, wz = x[:3]
    theta = np.linalg.norm(x[:3])
    K = np.array([[0, -wz, wy], [wz, 0, -wx], [-wy, wx, 0]])
    if theta > 1e-12:
        R = np.eye(3) + np.sin(theta) / theta * K + (1 - np.cos(theta)) / theta**2 * K @ K
    else:
        R = np.eye(3) + K
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, x[3:]
    return T


def icp(
    source: np.ndarray,
    target: np.ndarray,
    init_target_from_source: np.ndarray,
    cuts: Sequence[float],
    *,
    target_normals: np.ndarray | None = None,
    target_tree: cKDTree | None = None,
    source_features: np.ndarray | None = None,
    target_features: np.ndarray | None = None,
    feature_sigma: float = 0.5,
    k: int = 8,
    tolerance: float = 1e-6,
) -> IcpResult:
    """Align ``source`` (N, 3) float to ``target`` (M, 3) float from an initial (4, 4) guess.

    ``cuts`` gives the correspondence distance cut of each iteration (its length is the
    maximum number of iterations; it stops early once the update is below ``tolerance`` and
    the cut has stopped shrinking). With ``target_normals`` (M, 3) the step is point-to-plane,
    else point-to-point. With ``source_features`` (N, D) and ``target_features`` (M, D) each
    source point picks, among its ``k`` nearest targets within the cut, the one minimising
    ``d^2 / cut^2 + |f_s - f_t|^2 / feature_sigma^2`` (feature-guided matching).
    """
    src = check_shape("source", source, (None, 3)).astype(np.float64)
    tgt = check_shape("target", target, (None, 3)).astype(np.float64)
    T = check_shape("init_target_from_source", init_target_from_source, (4, 4)).astype(np.float64).copy()
    if len(tgt) == 0 or len(src) == 0:
        raise ValueError(f"icp needs non-empty clouds, got source {src.shape} and target {tgt.shape}")
    if target_normals is not None:
        target_normals = check_shape("target_normals", target_normals, (len(tgt), 3)).astype(np.float64)
    use_feat = source_features is not None and target_features is not None
    if use_feat:
        fs = check_shape("source_features", source_features, (len(src), None)).astype(np.float32)
        ft = check_shape("target_features", target_features, (len(tgt), fs.shape[1])).astype(np.float32)
        fs2 = (fs * fs).sum(axis=1)
        ft2 = (ft * ft).sum(axis=1)
    tree = target_tree if target_tree is not None else cKDTree(tgt)
    kk = int(min(k if use_feat else 1, len(tgt)))
    fitness, rmse, it = 0.0, float("inf"), 0
    last: tuple[np.ndarray, np.ndarray] | None = None
    prev_cut = None
    for it, cut in enumerate(cuts, start=1):
        cur = src @ T[:3, :3].T + T[:3, 3]
        dist, idx = tree.query(cur, k=kk, distance_upper_bound=cut)
        dist = dist.reshape(len(src), kk)
        idx = idx.reshape(len(src), kk)
        valid = np.isfinite(dist)
        if use_feat:
            safe = np.where(valid, idx, 0)
            fd = fs2[:, None] + ft2[safe] - 2.0 * np.einsum("nd,nkd->nk", fs, ft[safe])
            cost = np.where(valid, dist**2 / cut**2 + fd / feature_sigma**2, np.inf)
            pick = np.argmin(cost, axis=1)
        else:
            pick = np.zeros(len(src), dtype=np.int64)
        rows = np.arange(len(src))
        d = dist[rows, pick]
        j = idx[rows, pick]
        ok = np.isfinite(d)
        if ok.sum() < 6:
            break
        d, j, c_ok = d[ok], j[ok], cur[ok]
        w = (1.0 - (d / cut) ** 2) ** 2 + 1e-9
        last = (ok, d)  # fitness and rmse are those of the last matching step (computed once, below)
        if target_normals is not None:
            dT = _point_to_plane_step(c_ok, tgt[j], target_normals[j], w)
            T = dT @ T
        else:
            dT = rigid_weighted_unchecked(c_ok, tgt[j], w)
            T = dT @ T
        step = np.linalg.norm(dT[:3, 3]) + np.arccos(np.clip((np.trace(dT[:3, :3]) - 1) / 2, -1, 1))
        if prev_cut is not None and cut >= prev_cut and step < tolerance:
            break
        prev_cut = cut
    if last is not None:
        fitness, rmse = float(last[0].mean()), float(np.sqrt(np.mean(last[1] ** 2)))
    return IcpResult(target_from_source=T, fitness=fitness, rmse=rmse, iterations=it)
