"""Proposal -> object association by cosine similarity to templates (ZeroPose Discovery).

``O_id = argmax_n max_T cos(f_s^c, f_{t,n,T}^c)``: each proposal takes the object, template
and score of its most similar template over all prompted objects.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np


@dataclass(frozen=True)
class Association:
    """Per-proposal association over M proposals and N objects.

    object_index (M,) int64: best object n; template_index (M,) int64: best template of that
    object (index into its template array); score (M,) float32: the cosine of that pair.
    object_scores (M, N) float32: per object, the max cosine over its templates (lets a caller
    fall back to the second-best object); object_template_index (M, N) int64: the argmax
    template per object.
    """

    object_index: np.ndarray
    template_index: np.ndarray
    score: np.ndarray
    object_scores: np.ndarray
    object_template_index: np.ndarray

    @property
    def num_proposals(self) -> int:
        return int(self.object_index.shape[0])

    def ranked_objects(self, proposal: int, baseline: np.ndarray | None = None) -> np.ndarray:
        """Object indices for one proposal, best first (N,) int64 (ties: lower index first);
        ranked by ``object_scores - baseline`` when a baseline (N,) is given (see
        :func:`frame_baseline`)."""
        s = self.object_scores[proposal]
        if baseline is not None:
            s = s - baseline
        return np.argsort(-s, kind="stable").astype(np.int64)


def frame_baseline(object_scores: np.ndarray, min_proposals: int = 8) -> np.ndarray | None:
    """Each object's typical score against this frame's proposals: the median over proposals
    of ``object_scores`` (M, N) float, (N,) float32; None with fewer than ``min_proposals``.

    Beyond the paper. Most proposals of a frame are clutter or other objects, so the median is
    how much an object resembles arbitrary stuff under this frame's light and sensor. An
    object whose templates resemble everything (plain, grey, dark) has a high baseline; ranking
    a proposal's ids by ``score - baseline`` stops such an object from claiming the proposals of
    the others, while the score threshold still applies to the raw cosine.
    """
    s = np.asarray(object_scores, dtype=np.float32)
    if s.ndim != 2:
        raise ValueError(f"object_scores must have shape (M, N), got {s.shape}")
    if s.shape[0] < min_proposals:
        return None
    return np.median(s, axis=0).astype(np.float32)


def _l2_normalise(x: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(x, axis=1, keepdims=True)
    return x / np.maximum(norm, 1e-12)


def _proposals(proposal_emb, n: int) -> list[np.ndarray]:
    """One L2-normalised (M, C) float32 array per object (shared when one array is given)."""
    several = isinstance(proposal_emb, (list, tuple))
    arrays = [np.asarray(a) for a in proposal_emb] if several else [np.asarray(proposal_emb)]
    if several and len(arrays) != n:
        raise ValueError(f"proposal_emb needs one (M, C) array per object ({n}), got {len(arrays)}")
    shape = arrays[0].shape
    for j, a in enumerate(arrays):
        what = f"proposal_emb[{j}]" if several else "proposal_emb"
        if a.ndim != 2 or a.shape != shape:
            raise ValueError(f"{what} must have shape (M, C) (the same for every object), got {tuple(a.shape)}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{what} contains NaN or inf values")
    out = [_l2_normalise(a.astype(np.float32)) for a in arrays]
    return out if several else out * n


def associate(proposal_emb: np.ndarray | Sequence[np.ndarray], template_embs: Sequence[np.ndarray]) -> Association:
    """Associate each proposal with its best object and template by cosine similarity.

    proposal_emb (M, C) float32 image-level embeddings of the proposals, or a list of N such
    arrays, one per object (the proposals as compared with that object, e.g. without colour
    for an object whose CAD has none); template_embs, one (R_n, C) float32 array per prompted
    object (R_n >= 1 templates). Embeddings are L2-normalised here again (zero vectors get
    cosine 0), so scaling any row changes nothing. Ties go to the lower object / template index.
    """
    if len(template_embs) == 0:
        raise ValueError("template_embs must hold at least one object, got 0")
    n = len(template_embs)
    qs = _proposals(proposal_emb, n)
    m, c = qs[0].shape
    obj_scores = np.empty((m, n), dtype=np.float32)
    obj_tmpl = np.empty((m, n), dtype=np.int64)
    for j, t in enumerate(template_embs):
        t = np.asarray(t)
        if t.ndim != 2 or t.shape[1] != c or t.shape[0] == 0:
            raise ValueError(f"template_embs[{j}] must have shape (R, {c}) with R >= 1, got {tuple(t.shape)}")
        if not np.all(np.isfinite(t)):
            raise ValueError(f"template_embs[{j}] contains NaN or inf values")
        sim = qs[j] @ _l2_normalise(t.astype(np.float32)).T  # (M, R_j)
        if m:
            best = np.argmax(sim, axis=1)
            obj_tmpl[:, j] = best
            obj_scores[:, j] = sim[np.arange(m), best]
    obj_idx = np.argmax(obj_scores, axis=1).astype(np.int64) if m else np.zeros(0, dtype=np.int64)
    rows = np.arange(m)
    return Association(
        object_index=obj_idx,
        template_index=obj_tmpl[rows, obj_idx],
        score=obj_scores[rows, obj_idx].astype(np.float32),
        object_scores=obj_scores,
        object_template_index=obj_tmpl,
    )
