"""The object's own 2D frame in a crop, from the moments of its mask.

Centroid, RMS radius, elongation, area and an in-plane reference angle ``roll``: the major
axis of the mask's second moments, pointed (0..2 pi) towards the heavier tail of the mask
(sign of the third moment along the axis). The handcrafted backend measures patch positions
and gradient orientations relative to this frame (when ``canonical_roll`` is on), so a view
of the object rotated in the image plane gets nearly the same descriptors, while different
viewpoints (other silhouettes, other surfaces) still get different ones.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class MaskFrame:
    """Per-crop facts of b masks (arrays float32)."""

    centroid: np.ndarray  # (b, 2) (x, y) in crop pixels
    rms: np.ndarray  # (b,) RMS distance of mask pixels from the centroid, crop pixels (>= 1)
    elongation: np.ndarray  # (b,) sqrt(minor / major second moment) in [0, 1]
    area: np.ndarray  # (b,) mask area in crop pixels^2
    roll: np.ndarray  # (b,) reference angle, radians in [0, 2 pi); 0 where not canonical


def mask_frame(mask: np.ndarray, coords: np.ndarray, *, canonical_roll: bool) -> MaskFrame:
    """Frame of coverage maps mask (b, W, W) float32; coords (W,) float32 pixel centres
    (crop pixels) of the working grid. ``canonical_roll=False`` gives roll 0 everywhere."""
    b = mask.shape[0]
    c0 = float(coords.mean())
    c = coords.astype(np.float64) - c0  # centred coordinates: better conditioned moments
    m = mask.astype(np.float64)
    col = m.sum(axis=1)  # (b, W): mass per column (x)
    row = m.sum(axis=2)  # (b, W): mass per row (y)
    # explicit multiply-and-sum (not BLAS) so each crop's result is independent of the batch
    dot = lambda a, v: (a * v).sum(axis=-1)  # noqa: E731
    row_x = dot(m, c)  # (b, H): sum_x m[y, x] x
    row_x2 = dot(m, c * c)
    m00 = np.maximum(col.sum(axis=1), 1e-3)
    mx, my = dot(col, c) / m00, dot(row, c) / m00
    mxx, myy, mxy = dot(col, c**2) / m00, dot(row, c**2) / m00, dot(row_x, c) / m00
    sxx, syy, sxy = mxx - mx**2, myy - my**2, mxy - mx * my
    tr, det = sxx + syy, sxx * syy - sxy * sxy
    disc = np.sqrt(np.maximum(tr * tr / 4 - det, 0.0))
    elong = np.sqrt(np.maximum(tr / 2 - disc, 0.0) / np.maximum(tr / 2 + disc, 1e-9))
    rms = np.sqrt(np.maximum(tr, 1.0))
    step = float(c[1] - c[0]) if c.size > 1 else 1.0
    area = m00 * step * step
    if canonical_roll:
        roll = 0.5 * np.arctan2(2 * sxy, sxx - syy)  # major axis, image frame (y down)
        # third central moments -> skew along the axis, to point it (0 .. 2 pi)
        mxxx, myyy = dot(col, c**3) / m00, dot(row, c**3) / m00
        mxxy, mxyy = dot(row_x2, c) / m00, dot(row_x, c**2) / m00
        u30 = mxxx - 3 * mx * mxx + 2 * mx**3
        u03 = myyy - 3 * my * myy + 2 * my**3
        u21 = mxxy - 2 * mx * mxy - my * mxx + 2 * mx**2 * my
        u12 = mxyy - 2 * my * mxy - mx * myy + 2 * my**2 * mx
        ca, sa = np.cos(roll), np.sin(roll)
        skew = ca**3 * u30 + 3 * ca**2 * sa * u21 + 3 * ca * sa**2 * u12 + sa**3 * u03
        roll = np.where(skew < 0, roll + np.pi, roll) % (2 * np.pi)
    else:
        roll = np.zeros(b)
    cx, cy = mx + c0, my + c0
    f32 = lambda a: np.asarray(a, dtype=np.float32)  # noqa: E731
    return MaskFrame(
        centroid=f32(np.stack([cx, cy], axis=1)), rms=f32(rms), elongation=f32(elong), area=f32(area), roll=f32(roll)
    )
