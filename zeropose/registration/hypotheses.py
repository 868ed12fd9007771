"""Scoring pose hypotheses by geometric overlap (used to rank RANSAC samples and runners-up)."""

from __future__ import annotations

import numpy as np

from zeropose.geometry.checks import check_shape
from zeropose.geometry.transforms import invert_transform
from zeropose.registration._kernels import field_overlap
from zeropose.registration.distance_field import DistanceField
from zeropose.registration.neighbours import NeighbourGrid


class OverlapScorer:
    """Scorer for :func:`ransac_rigid`: overlap of posed model points with a scene distance field.

    For rotations (B, 3, 3) and translations (B, 3) mapping model to scene, ``scorer(R, t)``
    returns (B,) ``sum_p max(0, 1 - d_p^2 / thr^2)``, d the field's distance to the scene at
    each posed model point (P, 3). :func:`ransac_rigid` recognises it and runs its whole
    sampling loop compiled.
    """

    def __init__(self, field: DistanceField, model_pts: np.ndarray, thr: float) -> None:
        self.points = np.ascontiguousarray(check_shape("model_pts", model_pts, (None, 3)), dtype=np.float64)
        if not thr > 0:
            raise ValueError(f"thr must be > 0, got {thr}")
        self.padded = field.padded
        self.origin = np.ascontiguousarray(field.origin, dtype=np.float64)
        self.padded_shape = np.asarray(field.padded_shape, dtype=np.int64)
        self.inv_cell = 1.0 / field.cell
        self.inv_thr = 1.0 / thr

    def __call__(self, R: np.ndarray, t: np.ndarray) -> np.ndarray:
        return field_overlap(np.ascontiguousarray(R, dtype=np.float64), np.ascontiguousarray(t, dtype=np.float64),
                             self.points, self.padded, self.origin, self.inv_cell, self.padded_shape, self.inv_thr)


def overlap_scorer(field: DistanceField, model_pts: np.ndarray, thr: float) -> OverlapScorer:
    """An :class:`OverlapScorer` of model points (P, 3) float against ``field``, cut ``thr``."""
    return OverlapScorer(field, model_pts, thr)


def rank_by_overlap(
    scene_from_model: np.ndarray, scene_pts: np.ndarray, model_pts: np.ndarray, thr: float
) -> np.ndarray:
    """Order (H,) of hypotheses (H, 4, 4) by decreasing overlap of the scene with the posed model.

    Overlap: ``sum max(0, 1 - d^2 / thr^2)`` over scene points (S, 3) float, d the exact
    distance to the nearest model point (M, 3) float. Stable: ties keep the input order.
    """
    inv = np.stack([invert_transform(T) for T in scene_from_model])  # model_from_scene
    moved = np.einsum("hij,sj->hsi", inv[:, :3, :3], np.asarray(scene_pts, dtype=np.float64)) + inv[:, None, :3, 3]
    d, _ = NeighbourGrid(model_pts, thr).query(moved.reshape(-1, 3), 1, thr)
    d = d.reshape(len(inv), len(scene_pts))
    score = np.where(np.isfinite(d), 1.0 - (d / thr) ** 2, 0.0).sum(axis=1)
    return np.argsort(-score, kind="stable")
