"""Outlier removal by centroid clustering: flat-kernel mean shift, keep the strongest mode."""

from __future__ import annotations

import numpy as np

from zeropose.geometry.checks import check_finite, check_shape
from zeropose.registration.pointcloud import subsample_indices


def _shift(seeds: np.ndarray, data: np.ndarray, bandwidth: float, max_iter: int) -> tuple[np.ndarray, np.ndarray]:
    """Run flat-kernel mean shift from ``seeds`` (S, 3) over ``data`` (M, 3).

    Returns the converged modes (S, 3) and their support (S,) (data points within bandwidth).
    """
    modes = seeds.copy()
    bw2 = bandwidth * bandwidth
    dn = (data * data).sum(axis=1)
    active = np.ones(len(modes), dtype=bool)
    for _ in range(max_iter):
        m = modes[active]
        d2 = (m * m).sum(axis=1)[:, None] + dn[None, :] - 2.0 * m @ data.T
        inside = (d2 <= bw2).astype(np.float64)
        cnt = inside.sum(axis=1)
        new = np.where(cnt[:, None] > 0, inside @ data / np.maximum(cnt, 1)[:, None], m)
        moved = np.linalg.norm(new - m, axis=1)
        modes[active] = new
        still = moved > 1e-3 * bandwidth
        idx = np.flatnonzero(active)
        active[idx[~still]] = False
        if not active.any():
            break
    d2 = (modes * modes).sum(axis=1)[:, None] + dn[None, :] - 2.0 * modes @ data.T
    support = (d2 <= bw2).sum(axis=1)
    return modes, support


def meanshift_inliers(
    points: np.ndarray,
    bandwidth: float,
    *,
    keep_radius: float | None = None,
    max_seeds: int = 128,
    max_data: int = 1024,
    max_iter: int = 50,
    seed: int = 0,
    merge_fraction: float = 0.9,
) -> np.ndarray:
    """Mask (N,) bool of the points in the most supported mean-shift cluster.

    ``points`` (N, 3) float. Modes are found by flat-kernel mean shift (``bandwidth``, same
    units as the points) from up to ``max_seeds`` seeds over up to ``max_data`` points (seeded
    subsamples, so the cost is bounded whatever N); modes closer than ``bandwidth`` merge, the
    stronger one winning; each point joins the cluster of its nearest mode. The strongest
    cluster is kept, together with every other cluster lying (for at least ``merge_fraction``
    of its points) within ``keep_radius`` of the strongest mode, since an elongated or L-shaped
    object can split into several modes; of those, the points within ``keep_radius`` of the
    strongest mode are kept. ``keep_radius`` defaults to ``2 * bandwidth`` (with bandwidth
    r_O: the object's diameter, the farthest an object point can lie from a mode inside it).
    Deterministic for a given ``seed``.
    """
    pts = check_shape("points", points, (None, 3)).astype(np.float64)
    check_finite("points", pts)
    if not bandwidth > 0:
        raise ValueError(f"bandwidth must be > 0, got {bandwidth}")
    n = len(pts)
    if n == 0:
        return np.zeros(0, dtype=bool)
    keep_radius = 2.0 * bandwidth if keep_radius is None else float(keep_radius)
    data = pts[subsample_indices(n, max_data, seed)]
    seeds = data[subsample_indices(len(data), max_seeds, seed + 1)]
    modes, support = _shift(seeds, data, bandwidth, max_iter)
    # merge: strongest first (ties broken by seed order, deterministic)
    order = np.lexsort((np.arange(len(modes)), -support))
    kept: list[int] = []
    for i in order:
        if all(np.linalg.norm(modes[i] - modes[j]) >= bandwidth for j in kept):
            kept.append(i)
    centers = modes[kept]
    d = np.linalg.norm(pts[:, None, :] - centers[None, :, :], axis=2)  # (N, K)
    nearest = np.argmin(d, axis=1)
    within = d[:, 0] <= keep_radius
    keep_cluster = np.zeros(len(centers), dtype=bool)
    keep_cluster[0] = True
    for j in range(1, len(centers)):
        members = nearest == j
        if members.any() and within[members].mean() >= merge_fraction:
            keep_cluster[j] = True
    return keep_cluster[nearest] & within
