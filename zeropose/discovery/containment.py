"""Suppressing part proposals: a mask mostly inside a better-scored mask is a part of it.

Mask NMS at IoU 0.25 (the paper) keeps a small part lying inside a large whole, since their
IoU is small; over-segmenting proposal backends produce exactly such pairs.
"""

from __future__ import annotations

import numpy as np


def suppress_contained(masks: np.ndarray, scores: np.ndarray, max_inside: float = 0.7) -> np.ndarray:
    """Indices (best first) of masks (M, H, W) bool kept after dropping every mask whose area
    lies more than ``max_inside`` inside an already kept, higher-scored mask (scores (M,))."""
    masks = np.asarray(masks, dtype=bool)
    scores = np.asarray(scores, dtype=np.float64)
    if masks.ndim != 3 or scores.shape != (masks.shape[0],):
        raise ValueError(f"masks must be (M, H, W) and scores (M,), got {masks.shape} and {scores.shape}")
    order = np.argsort(-scores, kind="stable")
    areas = masks.reshape(len(masks), -1).sum(axis=1)
    kept: list[int] = []
    for i in order:
        if areas[i] == 0:
            continue
        inside = any((masks[i] & masks[j]).sum() > max_inside * areas[i] for j in kept)
        if not inside:
            kept.append(int(i))
    return np.array(kept, dtype=np.int64)
