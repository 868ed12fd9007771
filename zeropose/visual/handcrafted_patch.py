"""Patch descriptors of the handcrafted visual backend (a G x G grid of cells, row-major).

Each patch vector concatenates weighted, separately normalised blocks:

* ``grad1/3/5``: unsigned intensity gradient-orientation histograms (HOG-like) of the cell
  and of its 3 x 3 and 5 x 5 cell neighbourhoods (spatial context);
* ``edge3/7``: signed silhouette-normal histograms (8 bins) over the 3 x 3 and 7 x 7
  neighbourhoods (where, and which way, the outline runs near the patch);
* ``colour1/3``: hue histogram (chromatic pixels) + 3 relative-brightness bins (achromatic
  pixels) of the cell and of its 3 x 3 neighbourhood, square-rooted (Hellinger);
* ``position``: Fourier encoding of the patch centre in the mask frame (relative to the
  centroid, in RMS radii); the dot product of two encodings is a smooth function of the
  distance between the two positions (1 at distance 0), whatever the positions.

Orientations and positions are measured in the mask frame
(:mod:`zeropose.visual.handcrafted_frame`): the crop's own axes when ``canonical_roll`` is
off, the mask's major axis when it is on. Either way the descriptors are not rotation
invariant as a whole: what lies where on the object, and which way its edges run, differs
between viewpoints.
"""

from __future__ import annotations

import numpy as np

from zeropose.visual.handcrafted_bins import box_pool, normalise_block
from zeropose.visual.handcrafted_cells import CellHistograms
from zeropose.visual.handcrafted_frame import MaskFrame

PATCH_BLOCKS = ("grad1", "grad3", "grad5", "edge3", "edge7", "colour1", "colour3", "position")


def position_frequencies(n_dirs: int, scales: tuple[float, ...]) -> np.ndarray:
    """(n_dirs * len(scales), 2) float32 frequency vectors (radians per RMS radius),
    directions evenly over [0, pi)."""
    ang = np.arange(n_dirs) * np.pi / n_dirs
    dirs = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    return np.concatenate([dirs * s for s in scales]).astype(np.float32)


def position_code(centres: np.ndarray, frame: MaskFrame, freqs: np.ndarray) -> np.ndarray:
    """Encode patch centres (P, 2) (x, y) in the mask frame -> (b, P, 2F) float32.

    Positions are relative to the centroid, rotated by -roll, in RMS radii. freqs: (F, 2)
    float32. Unit norm: the dot product of two codes is the mean over the frequencies of
    cos(freq . (u1 - u2)).
    """
    rel = centres[None, :, :] - frame.centroid[:, None, :]  # (b, P, 2)
    c = np.cos(frame.roll)[:, None]
    s = np.sin(frame.roll)[:, None]
    inv = (1.0 / frame.rms)[:, None]
    u = np.stack([(rel[..., 0] * c + rel[..., 1] * s) * inv, (rel[..., 1] * c - rel[..., 0] * s) * inv], axis=2)
    phase = u[..., :1] * freqs[:, 0] + u[..., 1:] * freqs[:, 1]  # (b, P, F), no BLAS
    scale = np.float32(1.0 / np.sqrt(freqs.shape[0]))
    return np.concatenate([np.cos(phase), np.sin(phase)], axis=2).astype(np.float32) * scale


def patch_blocks(
    cells: CellHistograms,
    frame: MaskFrame,
    centres: np.ndarray,
    freqs: np.ndarray,
    grad_eps: float,
    edge_eps: float,
) -> dict[str, np.ndarray]:
    """Named descriptor blocks, each (b, P, k) float32 with norm <= 1 (P = G^2).

    centres: (P, 2) float32 patch centres (x, y) in crop pixels; freqs: (F, 2) float32
    position frequencies (radians per RMS radius).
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

    return {
        "grad1": hog(cells.grad, 0, grad_eps),
        "grad3": hog(cells.grad, 1, grad_eps),
        "grad5": hog(cells.grad, 2, grad_eps),
        "edge3": hog(edge8, 1, edge_eps),
        "edge7": hog(edge8, 3, edge_eps),
        "colour1": colour(0),
        "colour3": colour(1),
        "position": position_code(centres, frame, freqs),
    }
