"""Exact mask IoU (sparse, so cost follows mask overlap, not image size) and greedy mask NMS."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp


def _as_masks(name: str, masks: np.ndarray) -> np.ndarray:
    masks = np.asarray(masks)
    if masks.ndim != 3:
        raise ValueError(f"{name} must have shape (N, H, W), got {tuple(masks.shape)}")
    if masks.dtype != np.bool_:
        masks = masks != 0
    return masks


def _to_sparse(masks: np.ndarray) -> sp.csr_matrix:
    """(N, H, W) bool -> (N, H*W) CSR float32 of ones (one row per mask)."""
    n = masks.shape[0]
    flat = masks.reshape(n, -1)
    rows, cols = np.nonzero(flat)
    data = np.ones(len(rows), dtype=np.float32)
    return sp.csr_matrix((data, (rows, cols)), shape=flat.shape)


def mask_iou(masks_a: np.ndarray, masks_b: np.ndarray) -> np.ndarray:
    """Exact pairwise IoU between two sets of masks.

    masks_a (A, H, W) bool, masks_b (B, H, W) bool (same H, W) -> (A, B) float64 IoU.
    Two empty masks have IoU 0. The intersection counts come from a sparse product, so the
    work grows with how much the masks overlap, not with A * B * H * W.
    """
    masks_a = _as_masks("masks_a", masks_a)
    masks_b = _as_masks("masks_b", masks_b)
    if masks_a.shape[1:] != masks_b.shape[1:]:
        raise ValueError(
            f"masks_a and masks_b must share (H, W), got {tuple(masks_a.shape)} and {tuple(masks_b.shape)}"
        )
    n_a, n_b = masks_a.shape[0], masks_b.shape[0]
    if n_a == 0 or n_b == 0:
        return np.zeros((n_a, n_b), dtype=np.float64)
    sa = _to_sparse(masks_a)
    sb = sa if masks_b is masks_a else _to_sparse(masks_b)
    inter = (sa @ sb.T).toarray().astype(np.float64)
    area_a = masks_a.reshape(n_a, -1).sum(axis=1).astype(np.float64)
    area_b = masks_b.reshape(n_b, -1).sum(axis=1).astype(np.float64)
    union = area_a[:, None] + area_b[None, :] - inter
    out = np.zeros_like(inter)
    np.divide(inter, union, out=out, where=union > 0)
    return out


def mask_nms(masks: np.ndarray, scores: np.ndarray, iou_threshold: float = 0.25) -> np.ndarray:
    """Greedy mask NMS.

    masks (M, H, W) bool, scores (M,) float -> kept indices (K,) int64, by score descending
    (ties keep the lower index first). A mask is suppressed when its IoU with an already kept
    mask is strictly greater than ``iou_threshold``.
    """
    masks = _as_masks("masks", masks)
    scores = np.asarray(scores, dtype=np.float64)
    if scores.shape != (masks.shape[0],):
        raise ValueError(f"scores must have shape ({masks.shape[0]},), got {tuple(scores.shape)}")
    if not np.all(np.isfinite(scores)):
        raise ValueError("scores contains NaN or inf values")
    if not 0.0 <= iou_threshold <= 1.0:
        raise ValueError(f"iou_threshold must be in [0, 1], got {iou_threshold}")
    m = masks.shape[0]
    if m == 0:
        return np.zeros(0, dtype=np.int64)
    order = np.argsort(-scores, kind="stable")
    iou = mask_iou(masks, masks)
    suppressed = np.zeros(m, dtype=bool)
    keep: list[int] = []
    for i in order:
        if suppressed[i]:
            continue
        keep.append(int(i))
        suppressed |= iou[i] > iou_threshold
    return np.asarray(keep, dtype=np.int64)
