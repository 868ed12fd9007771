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
from zeropose.geometry.masks import mask_bounds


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
    return _crop_box(rgb, mask[y_min:y_max, x_min:x_max], x_min, y_min, size, margin, background)


def crop_square_box(
    rgb: np.ndarray, box: np.ndarray, offset: tuple[int, int], size: int = 224, margin: float = 0.1, background: int = 0
) -> Crop:
    """:func:`crop_square` of a mask given as its bounding box's part ``box`` (h, w) bool, whose
    top-left pixel in ``rgb`` (H, W, 3) uint8 is ``offset`` = (x0, y0): the same crop, without
    a frame-size mask (the box must be tight: its first and last rows and columns hold mask)."""
    rgb = check_shape("rgb", rgb, (None, None, 3))
    box = check_shape("box", box, (None, None)).astype(bool, copy=False)
    bx0, by0 = int(offset[0]), int(offset[1])
    H, W = rgb.shape[:2]
    h, w = box.shape
    if bx0 < 0 or by0 < 0 or bx0 + w > W or by0 + h > H:
        raise ValueError(f"box of shape {box.shape} at offset {(bx0, by0)} does not fit in a {W}x{H} image")
    if h == 0 or w == 0 or not (box[0].any() and box[-1].any() and box[:, 0].any() and box[:, -1].any()):
        raise ValueError(f"box of shape {box.shape} is not the tight bounding box of a non-empty mask")
    return _crop_box(rgb, box, bx0, by0, size, margin, background)


def _crop_box(rgb: np.ndarray, box: np.ndarray, bx0: int, by0: int, size: int, margin: float, background: int) -> Crop:
    """The square crop around a mask's tight bounding box ``box`` (h, w) bool at (bx0, by0)."""
    h, w = box.shape
    x_min, y_min, x_max, y_max = bx0, by0, bx0 + w, by0 + h
    side = float(max(x_max - x_min, y_max - y_min)) * (1.0 + margin)
    side = max(side, 2.0)
    cx, cy = (x_min + x_max) / 2.0, (y_min + y_max) / 2.0
    side_i = int(np.ceil(side))
    x0 = int(np.floor(cx - side_i / 2.0))
    y0 = int(np.floor(cy - side_i / 2.0))
    H, W = rgb.shape[:2]
    win_rgb = np.full((side_i, side_i, 3), background, dtype=np.uint8)
    win_mask = np.zeros((side_i, side_i), dtype=bool)
    sx0, sy0 = max(x0, 0), max(y0, 0)
    sx1, sy1 = min(x0 + side_i, W), min(y0 + side_i, H)
    win_rgb[sy0 - y0 : sy1 - y0, sx0 - x0 : sx1 - x0] = rgb[sy0:sy1, sx0:sx1]
    # the mask is all False outside its box: copy the part of the box inside the window
    ix0, iy0 = max(x0, x_min), max(y0, y_min)
    ix1, iy1 = min(x0 + side_i, x_max), min(y0 + side_i, y_max)
    win_mask[iy0 - y0 : iy1 - y0, ix0 - x0 : ix1 - x0] = box[iy0 - y_min : iy1 - y_min, ix0 - x_min : ix1 - x_min]
    interp = cv2.INTER_AREA if side_i > size else cv2.INTER_LINEAR
    out_rgb = cv2.resize(win_rgb, (size, size), interpolation=interp)
    out_mask = cv2.resize(win_mask.astype(np.uint8), (size, size), interpolation=cv2.INTER_NEAREST).astype(bool)
    # off-mask pixels to the background (a multiply for 0: several times cheaper than a boolean index)
    if background == 0:
        np.multiply(out_rgb, out_mask[..., None], out=out_rgb, casting="unsafe")
    else:
        out_rgb[~out_mask] = background
    return Crop(out_rgb, out_mask, (float(x0), float(y0), float(side_i)))
