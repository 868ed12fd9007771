"""Exact mask IoU (packed bits, pairs culled by row extent) and greedy mask NMS."""

from __future__ import annotations

import numpy as np


def _as_masks(name: str, masks: np.ndarray) -> np.ndarray:
    masks = np.asarray(masks)
    if masks.ndim != 3:
        raise ValueError(f"{name} must have shape (N, H, W), got {tuple(masks.shape)}")
    if masks.dtype != np.bool_:
        masks = masks != 0
    return masks


def _pack(masks: np.ndarray) -> np.ndarray:
    """(N, H, W) bool -> (N, H, ceil(W / 64)) uint64 row bit-sets."""
    n, h, w = masks.shape
    wp = -(-w // 64) * 64
    if wp != w:
        masks = np.concatenate([masks, np.zeros((n, h, wp - w), dtype=bool)], axis=2)
    return np.packbits(masks, axis=2).view(np.uint64)


def _row_ranges(masks: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per mask: first row, one past the last row (0, 0 when empty), and the pixel count."""
    rows = masks.any(axis=2)  # (N, H)
    has = rows.any(axis=1)
    first = np.where(has, rows.argmax(axis=1), 0)
    last = np.where(has, rows.shape[1] - rows[:, ::-1].argmax(axis=1), 0)
    area = masks.reshape(masks.shape[0], -1).sum(axis=1)
    return first, last, area


def mask_iou(masks_a: np.ndarray, masks_b: np.ndarray) -> np.ndarray:
    """Exact pairwise IoU between two sets of masks.

    masks_a (A, H, W) bool, masks_b (B, H, W) bool (same H, W) -> (A, B) float64 IoU.
    Two empty masks have IoU 0. Masks are packed to 64-bit row sets and only pairs whose row
    ranges overlap are intersected, over the shared rows only, so the work grows with the
    overlap of the masks' extents, not with A * B * H * W.
    """
    masks_a = _as_masks("masks_a", masks_a)
    masks_b = _as_masks("masks_b", masks_b)
    if masks_a.shape[1:] != masks_b.shape[1:]:
        raise ValueError(
            f"masks_a and masks_b must share (H, W), got {tuple(masks_a.shape)} and {tuple(masks_b.shape)}"
        )
    n_a, n_b = masks_a.shape[0], masks_b.shape[0]
    out = np.zeros((n_a, n_b), dtype=np.float64)
    if n_a == 0 or n_b == 0:
        return out
    same = masks_b is masks_a
    pa = _pack(masks_a)
    pb = pa if same else _pack(masks_b)
    y0a, y1a, area_a = _row_ranges(masks_a)
    y0b, y1b, area_b = (y0a, y1a, area_a) if same else _row_ranges(masks_b)
    for i in range(n_a):
        if area_a[i] == 0:
            continue
        lo, hi = y0a[i], y1a[i]
        cand = np.flatnonzero((y0b < hi) & (y1b > lo) & (area_b > 0))
        if same:
            cand = cand[cand >= i]
        if len(cand) == 0:
            continue
        inter = np.bitwise_count(pb[cand, lo:hi] & pa[i, lo:hi][None]).sum(axis=(1, 2), dtype=np.int64)
        union = area_a[i] + area_b[cand] - inter
        out[i, cand] = inter / union
        if same:
            out[cand, i] = out[i, cand]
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
