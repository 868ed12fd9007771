"""The square object crop used for templates and scene proposals alike.

The window is a square centred on the mask's bounding-box centre, its side the long side of
the box times ``1 + margin``; it is resized to ``size`` px. For a template the object centre
lies on the optical axis, so the window is centred on it; a scene proposal is cropped the
same way, so both reach the visual backend framed identically. Pixels off the mask are set to
``background`` so that clutter does not enter the embedding (resizing
happens before masking, so edge pixels blend with their true neighbours, not the background).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from zeropose.geometry.checks import check_shape


@dataclass(frozen=True)
class Crop:
    """rgb (S, S, 3) uint8, mask (S, S) bool; ``window`` = (x0, y0, side) in source pixels."""

    rgb: np.ndarray
    mask: np.ndarray
    window: tuple[float, float, float]

    @property
    def scale(self) -> float:
        """Crop pixels per source pixel."""
        return self.rgb.shape[0] / self.window[2]


def mask_bounds(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    """(x0, y0, x1, y1) of a mask (H, W) bool, x1 / y1 exclusive; None when the mask is empty.

    Reads row and column ``any`` only (cheaper than ``nonzero`` on a full-frame mask)."""
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if len(rows) == 0:
        return None
    return int(cols[0]), int(rows[0]), int(cols[-1]) + 1, int(rows[-1]) + 1


def crop_square(
    rgb: np.ndarray, mask: np.ndarray, size: int = 224, margin: float = 0.1, background: int = 0
) -> Crop:
    """Crop ``rgb`` (H, W, 3) uint8 around ``mask`` (H, W) bool and resize to (size, size)."""
    rgb = check_shape("rgb", rgb, (None, None, 3))
    mask = check_shape("mask", mask, rgb.shape[:2]).astype(bool, copy=False)
    bounds = mask_bounds(mask)
    if bounds is None:
        raise ValueError("crop_square: mask is empty")
    x_min, y_min, x_max, y_max = bounds
    side = float(max(x_max - x_min, y_max - y_min)) * (1.0 + margin)
    side = max(side, 2.0)
    cx, cy = (x_min + x_max) / 2.0, (y_min + y_max) / 2.0
    side_i = int(np.ceil(side))
    x0 = int(np.floor(cx - side_i / 2.0))
    y0 = int(np.floor(cy - side_i / 2.0))
    H, W = mask.shape
    win_rgb = np.full((side_i, side_i, 3), background, dtype=np.uint8)
    win_mask = np.zeros((side_i, side_i), dtype=bool)
    sx0, sy0 = max(x0, 0), max(y0, 0)
    sx1, sy1 = min(x0 + side_i, W), min(y0 + side_i, H)
    win_rgb[sy0 - y0 : sy1 - y0, sx0 - x0 : sx1 - x0] = rgb[sy0:sy1, sx0:sx1]
    win_mask[sy0 - y0 : sy1 - y0, sx0 - x0 : sx1 - x0] = mask[sy0:sy1, sx0:sx1]
    interp = cv2.INTER_AREA if side_i > size else cv2.INTER_LINEAR
    out_rgb = cv2.resize(win_rgb, (size, size), interpolation=interp)
    out_mask = cv2.resize(win_mask.astype(np.uint8), (size, size), interpolation=cv2.INTER_NEAREST).astype(bool)
    out_rgb[~out_mask] = background
    return Crop(out_rgb, out_mask, (float(x0), float(y0), float(side_i)))
