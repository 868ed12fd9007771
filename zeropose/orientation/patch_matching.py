"""Patch-level matching: S_p^T = mean_j max_i cos(f_s,j, f_t,i) over valid patches."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from zeropose.geometry.checks import check_shape


def patch_scores(
    query_patches: np.ndarray,
    query_valid: np.ndarray,
    template_patches: np.ndarray,
    template_valid: np.ndarray,
) -> np.ndarray:
    """S_p of one proposal against each of R templates.

    query_patches (P, C) float (L2-normalised rows), query_valid (P,) bool; template_patches
    (R, P', C) float, template_valid (R, P') bool. Returns (R,) float32: for each template the
    mean over the query's valid patches of the max cosine over the template's valid patches
    (-1 where either side has no valid patch).
    """
    q = check_shape("query_patches", query_patches, (None, None))
    qv = check_shape("query_valid", query_valid, (q.shape[0],)).astype(bool)
    t = check_shape("template_patches", template_patches, (None, None, q.shape[1]))
    tv = check_shape("template_valid", template_valid, t.shape[:2]).astype(bool)
    R, P, C = t.shape
    out = np.full(R, -1.0, dtype=np.float32)
    qs = np.ascontiguousarray(q[qv], dtype=np.float32)
    if len(qs) == 0:
        return out
    flat = t.reshape(R * P, C).astype(np.float32, copy=False)
    sims = qs @ flat.T  # (Nq, R*P)
    sims = sims.reshape(len(qs), R, P)
    sims = np.where(tv[None], sims, -np.inf)
    best = sims.max(axis=2)  # (Nq, R)
    has = tv.any(axis=1)
    out[has] = best[:, has].mean(axis=0)
    return out


@dataclass(frozen=True, eq=False)
class PatchIndex:
    """The valid template patches of one object, packed for repeated :func:`indexed_patch_scores`.

    patches (V, C) float32: the valid patches of all R templates, template by template;
    starts (R',) int64: where each template with at least one valid patch begins in
    ``patches``; owners (R',) int64: which template that is; num_templates R.
    """

    patches: np.ndarray
    starts: np.ndarray
    owners: np.ndarray
    num_templates: int

    @classmethod
    def build(cls, template_patches: np.ndarray, template_valid: np.ndarray) -> "PatchIndex":
        """From template_patches (R, P, C) float and template_valid (R, P) bool."""
        t = check_shape("template_patches", template_patches, (None, None, None))
        tv = check_shape("template_valid", template_valid, t.shape[:2]).astype(bool)
        counts = tv.sum(axis=1)
        owners = np.flatnonzero(counts > 0).astype(np.int64)
        starts = np.concatenate([[0], np.cumsum(counts[owners])[:-1]]).astype(np.int64)
        packed = np.ascontiguousarray(t[tv], dtype=np.float32)
        return cls(packed, starts, owners, int(t.shape[0]))


def indexed_patch_scores(query_patches: np.ndarray, query_valid: np.ndarray, index: PatchIndex) -> np.ndarray:
    """:func:`patch_scores` against a prebuilt :class:`PatchIndex` (same result, less work:
    only valid template patches are compared). query_patches (P, C), query_valid (P,) bool."""
    q = check_shape("query_patches", query_patches, (None, index.patches.shape[1]))
    qv = check_shape("query_valid", query_valid, (q.shape[0],)).astype(bool)
    out = np.full(index.num_templates, -1.0, dtype=np.float32)
    qs = np.ascontiguousarray(q[qv], dtype=np.float32)
    if len(qs) == 0 or len(index.owners) == 0:
        return out
    sims = qs @ index.patches.T  # (Nq, V)
    best = np.maximum.reduceat(sims, index.starts, axis=1)  # (Nq, R')
    out[index.owners] = best.mean(axis=0)
    return out


def top_k(scores: np.ndarray, k: int) -> np.ndarray:
    """Indices (min(k, R),) int64 of the k highest scores, best first (ties: lower index)."""
    scores = check_shape("scores", scores, (None,))
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    order = np.argsort(-scores, kind="stable")
    return order[: min(k, len(order))].astype(np.int64)
