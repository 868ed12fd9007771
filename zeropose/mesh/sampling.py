"""Deterministic, area-weighted sampling of points on a triangle surface."""

from __future__ import annotations

import numpy as np

from zeropose.geometry.checks import check_shape


def sample_triangles(vertices: np.ndarray, faces: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    """``n`` points uniformly distributed over the surface (by area), reproducible from ``seed``.

    vertices: (V, 3) float; faces: (F, 3) int indices into ``vertices``; n >= 0.
    Returns (n, 3) float64. Raises ValueError for bad shapes or a surface of zero area.
    """
    v = check_shape("vertices", vertices, (None, 3)).astype(np.float64)
    f = check_shape("faces", faces, (None, 3)).astype(np.int64)
    n = int(n)
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    tri = v[f]
    areas = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    total = float(areas.sum())
    if not total > 0.0:
        raise ValueError("cannot sample a surface of zero area")
    if n == 0:
        return np.zeros((0, 3))
    rng = np.random.default_rng(seed)
    cdf = np.cumsum(areas) / total
    idx = np.minimum(np.searchsorted(cdf, rng.random(n), side="right"), len(f) - 1)
    uv = rng.random((n, 2))
    flip = uv.sum(1) > 1.0
    uv[flip] = 1.0 - uv[flip]
    t = tri[idx]
    return t[:, 0] + uv[:, :1] * (t[:, 1] - t[:, 0]) + uv[:, 1:] * (t[:, 2] - t[:, 0])


def surface_moments(vertices: np.ndarray, faces: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Exact area, area centroid (3,) and second central moment (3, 3) of a triangle surface.

    vertices: (V, 3) float; faces: (F, 3) int. The moment is normalised by area
    (a covariance of the uniform distribution over the surface).
    """
    v = check_shape("vertices", vertices, (None, 3)).astype(np.float64)
    f = check_shape("faces", faces, (None, 3)).astype(np.int64)
    tri = v[f]
    areas = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    total = float(areas.sum())
    if not total > 0.0:
        raise ValueError("surface has zero area")
    centroid = (areas[:, None] * tri.mean(1)).sum(0) / total
    t = tri - centroid
    s = t.sum(1)
    # E[x x^T] over a triangle = (sum_i v_i v_i^T + s s^T) / 12
    second = np.einsum("f,fki,fkj->ij", areas, t, t) + np.einsum("f,fi,fj->ij", areas, s, s)
    return total, centroid, second / (12.0 * total)


__all__ = ["sample_triangles", "surface_moments"]
