"""Pixel masks: the bounding box of a mask (pixel conventions as in :mod:`zeropose.geometry`)."""

from __future__ import annotations

import numpy as np


def mask_bounds(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    """(x0, y0, x1, y1) of a mask (H, W) bool, x1 / y1 exclusive; None when the mask is empty.

    Reads row and column ``any`` only (cheaper than ``nonzero`` on a full-frame mask)."""
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if len(rows) == 0:
        return None
    return int(cols[0]), int(rows[0]), int(cols[-1]) + 1, int(rows[-1]) + 1
