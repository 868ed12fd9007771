"""Image-level descriptors of the handcrafted visual backend.

Weighted, separately normalised blocks (each with norm <= 1):

* ``colour``: masked hue histogram of chromatic pixels + 3 absolute brightness bins of
  achromatic pixels, square-rooted (Hellinger); saturation itself is left out (lighting,
  speculars and exposure change it far more than they change hue);
* ``layout``: the object's coverage on a coarse grid of the crop (square-rooted): the
  silhouette's overall shape;
* ``outline``: signed silhouette-normal orientation histogram (16 bins) over the whole mask;
* ``texture``: pooled unsigned intensity gradient-orientation histogram, plus soft bins of
  the mean relative gradient energy (textureless vs busy);
* ``shape``: soft bins of the elongation (eigenvalue ratio of the mask's second moments)
  and of the fill ratio (mask area / crop area).

Scalar shape facts are soft-binned so that the cosine of two encodings is a similarity of
the values (1 when equal, falling to 0 as they part), not a product of magnitudes.
"""

from __future__ import annotations

import numpy as np

from zeropose.visual.handcrafted_bins import normalise_block, soft_bins
from zeropose.visual.handcrafted_cells import CellHistograms

IMAGE_BLOCKS = ("colour", "layout", "outline", "texture", "shape")


def _hellinger(h: np.ndarray) -> np.ndarray:
    """Square root of the normalised histogram (..., k); all-zero rows stay zero."""
    tot = h.sum(axis=-1, keepdims=True)
    return (np.sqrt(h / np.maximum(tot, 1e-6)) * (tot > 1e-6)).astype(np.float32)


def _scalar_code(x: np.ndarray, nbins: int, lo: float, hi: float) -> np.ndarray:
    """Soft one-hot (b, nbins) float32 of values x (b,), Hellinger-normalised (unit norm)."""
    i0, i1, w1 = soft_bins(x, nbins, lo=lo, hi=hi)
    out = np.zeros((x.shape[0], nbins), np.float32)
    rows = np.arange(x.shape[0])
    np.add.at(out, (rows, i0), 1.0 - w1)
    np.add.at(out, (rows, i1), w1)
    return _hellinger(out)


def image_blocks(
    cells: CellHistograms, mask: np.ndarray, coords: np.ndarray, layout_grid: int, texture_eps: float
) -> dict[str, np.ndarray]:
    """Named image-level blocks, each (b, k) float32 with norm <= 1.

    mask: (b, W, W) float32 coverage; coords: (W,) working pixel centres in crop pixels.
    """
    b, w = mask.shape[:2]
    total = lambda h: h.sum(axis=(1, 2))  # noqa: E731  (b, G, G, k) -> (b, k)

    colour = _hellinger(np.concatenate([total(cells.hue), total(cells.achro_abs)], axis=1))

    f = w // layout_grid
    s = f * layout_grid
    cov = mask[:, :s, :s].reshape(b, layout_grid, f, layout_grid, f).sum(axis=4).sum(axis=2) / (f * f)
    layout = np.sqrt(cov.reshape(b, -1))
    layout = layout / np.maximum(np.linalg.norm(layout, axis=1, keepdims=True), 1e-6)

    outline = _hellinger(total(cells.edge))

    msum = np.maximum(mask.sum(axis=(1, 2)), 1e-3)
    grad = total(cells.grad) / msum[:, None]
    tex = normalise_block(grad, texture_eps)
    energy = grad.sum(axis=1)
    energy_code = _scalar_code(np.log10(np.maximum(energy, 1e-4)), 5, -2.5, -0.5)
    texture = np.concatenate([tex, energy_code], axis=1) * np.float32(np.sqrt(0.5))

    # second moments of the mask -> elongation; area -> fill ratio
    px = mask.sum(axis=1)
    py = mask.sum(axis=2)
    cx = px @ coords / msum
    cy = py @ coords / msum
    sxx = px @ (coords**2) / msum - cx**2
    syy = py @ (coords**2) / msum - cy**2
    sxy = np.einsum("bhw,h,w->b", mask, coords, coords) / msum - cx * cy
    tr, det = sxx + syy, sxx * syy - sxy * sxy
    disc = np.sqrt(np.maximum(tr * tr / 4 - det, 0.0))
    elong = np.sqrt(np.maximum(tr / 2 - disc, 0.0) / np.maximum(tr / 2 + disc, 1e-6))
    fill = msum / (w * w)
    shape = np.concatenate([_scalar_code(elong, 6, 0.0, 1.0), _scalar_code(fill, 6, 0.0, 0.9)], axis=1)
    shape = shape * np.float32(np.sqrt(0.5))
    return {"colour": colour, "layout": layout, "outline": outline, "texture": texture, "shape": shape}
