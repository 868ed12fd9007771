"""Chamfer distance between point clouds (scipy cKDTree)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from zeropose.geometry.checks import check_shape


def nearest_distances(a: np.ndarray, b: np.ndarray | cKDTree) -> np.ndarray:
    """Distance (N,) float64 from each point of ``a`` (N, 3) to its nearest neighbour in ``b``.

    ``b`` is (M, 3) float with M >= 1, or a prebuilt ``cKDTree`` of such points.
    """
    a = check_shape("a", a, (None, 3))
    tree = b if isinstance(b, cKDTree) else cKDTree(check_shape("b", b, (None, 3)).astype(np.float64))
    if tree.n == 0:
        raise ValueError("b must have at least one point, got shape (0, 3)")
    d, _ = tree.query(np.asarray(a, dtype=np.float64), k=1)
    return d


def chamfer_distance(a: np.ndarray, b: np.ndarray, one_sided: bool = False) -> float:
    """Mean nearest-neighbour distance between clouds ``a`` (N, 3) and ``b`` (M, 3) float.

    ``one_sided``: mean over ``a`` of the distance to ``b``. Otherwise the symmetric average
    ``(mean_a d(a, b) + mean_b d(b, a)) / 2``. Same units as the points. Both clouds need at
    least one point (``ValueError`` otherwise).
    """
    a = check_shape("a", a, (None, 3))
    b = check_shape("b", b, (None, 3))
    if len(a) == 0 or len(b) == 0:
        raise ValueError(f"chamfer needs non-empty clouds, got shapes {a.shape} and {b.shape}")
    ab = float(nearest_distances(a, b).mean())
    if one_sided:
        return ab
    return 0.5 * (ab + float(nearest_distances(b, a).mean()))
