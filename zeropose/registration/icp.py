"""ICP (deterministic, compiled): point-to-point or point-to-plane, optionally feature-guided.

Convention: ``source`` points are mapped onto ``target`` points; the returned transform is
``target_from_source``. Correspondences farther than the current distance cut are dropped and
the rest are down-weighted smoothly (Tukey-like ``(1 - (d / cut)^2)^2``), which tolerates
partial overlap and outliers. The whole loop (correspondences from a
:class:`~zeropose.registration.neighbours.NeighbourGrid`, the weighted step) runs in one numba
kernel: registration calls it ~300 times per frame, and per-iteration numpy overhead was half
of its cost.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from zeropose.geometry.checks import check_shape
from zeropose.registration._kernels import icp_loop
from zeropose.registration.neighbours import NeighbourGrid


@dataclass(frozen=True)
class IcpResult:
    """``target_from_source`` (4, 4) float64; ``fitness``: fraction of source points with a
    correspondence under the cut at the last matching step, ``rmse`` over those (both measured
    before that step's update); ``iterations`` run."""

    target_from_source: np.ndarray
    fitness: float
    rmse: float
    iterations: int


def icp(
    source: np.ndarray,
    target: np.ndarray,
    init_target_from_source: np.ndarray,
    cuts: Sequence[float],
    *,
    target_normals: np.ndarray | None = None,
    target_grid: NeighbourGrid | None = None,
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
    ``target_grid``: a :class:`NeighbourGrid` of ``target`` to reuse across calls (built
    here, with the smallest cut as its cell, when None).
    """
    src = np.ascontiguousarray(check_shape("source", source, (None, 3)), dtype=np.float64)
    tgt = np.ascontiguousarray(check_shape("target", target, (None, 3)), dtype=np.float64)
    T = check_shape("init_target_from_source", init_target_from_source, (4, 4)).astype(np.float64).copy()
    if len(tgt) == 0 or len(src) == 0:
        raise ValueError(f"icp needs non-empty clouds, got source {src.shape} and target {tgt.shape}")
    cuts_a = np.asarray(list(cuts), dtype=np.float64)
    if cuts_a.ndim != 1 or not np.all(cuts_a > 0):
        raise ValueError(f"cuts must be lengths > 0, got {list(cuts)}")
    nrm = np.zeros((0, 3))
    if target_normals is not None:
        nrm = np.ascontiguousarray(check_shape("target_normals", target_normals, (len(tgt), 3)), dtype=np.float64)
    use_feat = source_features is not None and target_features is not None
    fs = ft = np.zeros((0, 1), dtype=np.float32)
    if use_feat:
        fs = np.ascontiguousarray(check_shape("source_features", source_features, (len(src), None)), dtype=np.float32)
        ft = np.ascontiguousarray(check_shape("target_features", target_features, (len(tgt), fs.shape[1])), dtype=np.float32)
    if target_grid is None:
        target_grid = NeighbourGrid(tgt, float(cuts_a.min()) if len(cuts_a) else 1.0)
    elif len(target_grid) != len(tgt):
        raise ValueError(f"target_grid holds {len(target_grid)} points, target has {len(tgt)}")
    if len(cuts_a) == 0:
        return IcpResult(T, 0.0, float("inf"), 0)
    kk = int(min(k if use_feat else 1, len(tgt)))
    g = target_grid
    fitness, rmse, it = icp_loop(src, g.points, nrm, fs, ft, g.sorted_points, g.order, g.starts, g.dims, g.origin,
                                  g.cell, cuts_a, T, kk, bool(use_feat), float(feature_sigma), float(tolerance))
    return IcpResult(target_from_source=T, fitness=float(fitness), rmse=float(rmse), iterations=int(it))
