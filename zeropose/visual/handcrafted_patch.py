"""Patch descriptors of the handcrafted visual backend (a G x G grid of cells, row-major).

Each patch vector concatenates weighted, separately normalised blocks:

* ``grad1/3/5``: unsigned intensity gradient-orientation histograms (HOG-like) of the cell
  and of its 3 x 3 and 5 x 5 cell neighbourhoods (spatial context);
* ``edge3/7``: signed silhouette-normal histograms (8 bins) over the 3 x 3 and 7 x 7
  neighbourhoods (where, and which way, the outline runs near the patch);
* ``colour1/3``: hue histogram (chromatic pixels) + 2 relative-brightness bins (achromatic
  pixels) of the cell and of its 3 x 3 neighbourhood, square-rooted (Hellinger);
* ``position``: Fourier encoding of the patch centre relative to the mask centroid in
  units of the mask's RMS radius; the dot product of two encodings is a smooth function
  of the distance between the two positions (1 at distance 0), whatever the positions.

Nothing here is rotation invariant: orientations are measured in the crop's frame.
"""

from __future__ import annotations

import numpy as np

from zeropose.visual.handcrafted_bins import box_pool, normalise_block
from zeropose.visual.handcrafted_cells import CellHistograms

PATCH_BLOCKS = ("grad1", "grad3", "grad5", "edge3", "edge7", "colour1", "colour3", "position")


def position_frequencies(n_dirs: int, scales: tuple[float, ...]) -> np.ndarray:
    """(n_dirs * len(scales), 2) float32 frequency vectors (radians per RMS radius),
    directions evenly over [0, pi)."""
    ang = np.arange(n_dirs) * np.pi / n_dirs
    dirs = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    return np.concatenate([dirs * s for s in scales]).astype(np.float32)


def mask_frame(mask: np.ndarray, coords: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centroid (b, 2) as (x, y) and RMS radius (b,) of coverage maps mask (b, W, W) float32.

    coords: (W,) float32 pixel-centre coordinates in crop pixels.
    """
    msum = np.maximum(mask.sum(axis=(1, 2)), 1e-3)
    px = mask.sum(axis=1)  # (b, W): profile along x
    py = mask.sum(axis=2)
    cx = px @ coords / msum
    cy = py @ coords / msum
    vx = px @ (coords**2) / msum - cx**2
    vy = py @ (coords**2) / msum - cy**2
    rms = np.sqrt(np.maximum(vx + vy, 1.0))
    return np.stack([cx, cy], axis=1).astype(np.float32), rms.astype(np.float32)


def position_code(centres: np.ndarray, centroid: np.ndarray, rms: np.ndarray, freqs: np.ndarray) -> np.ndarray:
    """Encode patch centres (P, 2) (x, y) relative to centroid (b, 2) / rms (b,) -> (b, P, 2F).

    freqs: (F, 2) float32. Unit norm: the dot product of two codes is the mean over the
    frequencies of cos(freq . (u1 - u2)).
    """
    u = (centres[None, :, :] - centroid[:, None, :]) / rms[:, None, None]  # (b, P, 2)
    phase = u @ freqs.T  # (b, P, F)
    scale = np.float32(1.0 / np.sqrt(freqs.shape[0]))
    return np.concatenate([np.cos(phase), np.sin(phase)], axis=2).astype(np.float32) * scale


def patch_blocks(
    cells: CellHistograms,
    mask: np.ndarray,
    centres: np.ndarray,
    coords: np.ndarray,
    freqs: np.ndarray,
    grad_eps: float,
    edge_eps: float,
) -> dict[str, np.ndarray]:
    """Named descriptor blocks, each (b, P, k) float32 with norm <= 1 (P = G^2).

    mask: (b, W, W) float32 coverage; centres: (P, 2) patch centres (x, y) in crop pixels;
    coords: (W,) working pixel centres in crop pixels; freqs: (F, 2) position frequencies.
    """
    b, g = cells.grad.shape[:2]
    n = g * g
    edge8 = cells.edge[..., 0::2] + cells.edge[..., 1::2]
    col = np.concatenate([cells.hue, cells.achro_rel], axis=3)

    def hog(h: np.ndarray, radius: int, eps: float) -> np.ndarray:
        pooled = box_pool(h, radius)
        return normalise_block(pooled, eps * (2 * radius + 1)).reshape(b, n, -1)

    def colour(radius: int) -> np.ndarray:
        pooled = box_pool(col, radius).reshape(b, n, -1)
        tot = pooled.sum(axis=2, keepdims=True)
        return np.sqrt(pooled / np.maximum(tot, 1e-6)) * (tot > 1e-6)

    centroid, rms = mask_frame(mask, coords)
    return {
        "grad1": hog(cells.grad, 0, grad_eps),
        "grad3": hog(cells.grad, 1, grad_eps),
        "grad5": hog(cells.grad, 2, grad_eps),
        "edge3": hog(edge8, 1, edge_eps),
        "edge7": hog(edge8, 3, edge_eps),
        "colour1": colour(0),
        "colour3": colour(1),
        "position": position_code(centres, centroid, rms, freqs),
    }
