"""Exact diameter (largest pairwise distance) of a point set."""

from __future__ import annotations

import numpy as np

from zeropose.geometry.checks import check_finite, check_shape

_BRUTE_FORCE_MAX = 2048


def _exact_sq(a: np.ndarray, b: np.ndarray) -> float:
    """Largest squared distance between rows of a and b, by explicit differences (no cancellation)."""
    best = 0.0
    for s in range(0, len(a), 256):
        d = a[s : s + 256, None, :] - b[None, :, :]
        best = max(best, float(np.einsum("ijk,ijk->ij", d, d).max()))
    return best


def _hull_vertices(points: np.ndarray) -> np.ndarray:
    if len(points) <= 4:
        return points
    try:
        from scipy.spatial import ConvexHull, QhullError

        try:
            return points[ConvexHull(points).vertices]
        except QhullError:  # flat or degenerate: fall back to all points
            return points
    except ImportError:  # pragma: no cover - scipy is a core dependency
        return points


def _farthest_pair_lower_bound(p: np.ndarray) -> tuple[float, int, int]:
    """A realised squared distance (a lower bound of the diameter squared) by farthest sweeps."""
    i = int(np.argmax(np.einsum("ij,ij->i", p - p.mean(0), p - p.mean(0))))
    best, pair = 0.0, (i, i)
    for _ in range(4):
        d = np.einsum("ij,ij->i", p - p[i], p - p[i])
        j = int(np.argmax(d))
        if d[j] <= best:
            break
        best, pair, i = float(d[j]), (i, j), j
    return best, pair[0], pair[1]


def max_pairwise_distance(points: np.ndarray) -> float:
    """Exact largest distance between any two rows of ``points``.

    points: (N, 3) float, N >= 1, finite. Works on the convex hull's vertices; large hulls are
    split into grid cells and only cell pairs whose bounding boxes can beat the best distance
    found so far are compared point by point.
    """
    p = check_finite("points", check_shape("points", points, (None, 3))).astype(np.float64)
    if len(p) == 0:
        raise ValueError("points must have at least one row, got shape (0, 3)")
    p = np.unique(_hull_vertices(p), axis=0)
    if len(p) <= _BRUTE_FORCE_MAX:
        return float(np.sqrt(_exact_sq(p, p)))
    return float(np.sqrt(_cell_pruned(p)))


def _cell_pruned(p: np.ndarray) -> float:
    best, _, _ = _farthest_pair_lower_bound(p)
    # point-level bound: |a - b| <= |a - c| + max_q |q - c| for any centre c; a point whose
    # bound cannot beat ``best`` is in no better pair.
    keep = np.ones(len(p), dtype=bool)
    for c in (0.5 * (p.min(0) + p.max(0)), p.mean(0)):
        r = np.sqrt(np.einsum("ij,ij->i", p - c, p - c))
        keep &= (r + r.max()) ** 2 > best
    p = p[keep]
    if len(p) < 2:
        return best
    lo, hi = p.min(0), p.max(0)
    g = max(2, int(np.ceil(np.sqrt(len(p) / 128.0))))
    span = np.where(hi - lo > 0, hi - lo, 1.0)
    key = np.minimum((((p - lo) / span) * g).astype(np.int64), g - 1)
    flat = (key[:, 0] * g + key[:, 1]) * g + key[:, 2]
    order = np.argsort(flat, kind="stable")
    flat_sorted = flat[order]
    cells, starts = np.unique(flat_sorted, return_index=True)
    ends = np.append(starts[1:], len(p))
    pts = p[order]
    cmin = np.minimum.reduceat(pts, starts, axis=0)
    cmax = np.maximum.reduceat(pts, starts, axis=0)
    # upper bound of the distance between any two points of cells i and j
    ub = np.zeros((len(cells), len(cells)))
    for k in range(3):
        ub += np.maximum(cmax[:, None, k] - cmin[None, :, k], cmax[None, :, k] - cmin[:, None, k]) ** 2
    sq = np.einsum("ij,ij->i", pts, pts)
    row_order = np.argsort(-ub.max(1), kind="stable")
    for i in row_order:
        js = np.nonzero(ub[i, i:] > best)[0] + i
        if len(js) == 0:
            continue
        a = slice(starts[i], ends[i])
        idx = np.concatenate([np.arange(starts[j], ends[j]) for j in js])
        # |a - b|^2 by the matmul identity; float64 cancellation is ~1e-16 of |p|^2
        d2 = sq[a, None] + sq[None, idx] - 2.0 * (pts[a] @ pts[idx].T)
        best = max(best, float(d2.max()))
    return best


__all__ = ["max_pairwise_distance"]
