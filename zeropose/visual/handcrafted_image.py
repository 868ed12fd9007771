"""Image-level descriptors of the handcrafted visual backend.

Weighted, separately normalised blocks (each with norm <= 1), all invariant to in-plane
rotation of the crop (discovery compares a proposal with templates rendered at one fixed
in-plane angle, so the object's identity must not depend on it):

* ``colour``: masked hue histogram of chromatic pixels + 3 brightness bins (relative to
  the object's mean) of achromatic pixels, square-rooted (Hellinger); saturation and
  absolute brightness are left out (lighting, speculars and exposure change them far
  more than they change hue);
* ``layout``: the silhouette's mass about its centroid: radial distribution (in RMS radii)
  and, per ring, the magnitudes of the angular Fourier harmonics 1..4 (lopsided, elongated,
  triangular, square);
* ``outline``: Fourier magnitudes 1..8 of the signed silhouette-normal histogram;
* ``texture``: Fourier magnitudes 1..4 of the intensity gradient-orientation histogram,
  plus soft bins of the mean relative gradient energy (textureless vs busy);
* ``shape``: soft bins of the elongation and of the compactness (area / (2 pi rms^2),
  1 for a disc).

Scalar shape facts are soft-binned so that the cosine of two encodings is a similarity of
the values (1 when equal, falling to 0 as they part), not a product of magnitudes.
"""

from __future__ import annotations

import numpy as np

from zeropose.visual.handcrafted_bins import normalise_block, soft_bins
from zeropose.visual.handcrafted_cells import CellHistograms
from zeropose.visual.handcrafted_frame import MaskFrame

IMAGE_BLOCKS = ("colour", "layout", "outline", "texture", "shape")
RINGS = 6  # radial bins over 0 .. 2.2 RMS radii
SECTORS = 16  # angular bins of the polar mass histogram


def _hellinger(h: np.ndarray) -> np.ndarray:
    """Square root of the normalised histogram (..., k); all-zero rows stay zero."""
    tot = h.sum(axis=-1, keepdims=True)
    return (np.sqrt(np.maximum(h, 0.0) / np.maximum(tot, 1e-9)) * (tot > 1e-9)).astype(np.float32)


def _scalar_code(x: np.ndarray, nbins: int, lo: float, hi: float) -> np.ndarray:
    """Soft one-hot (b, nbins) float32 of values x (b,), Hellinger-normalised (unit norm)."""
    i0, i1, w1 = soft_bins(x, nbins, lo=lo, hi=hi)
    rows = np.arange(x.shape[0]) * nbins
    size = x.shape[0] * nbins
    out = np.bincount(rows + i0, 1.0 - w1, minlength=size) + np.bincount(rows + i1, w1, minlength=size)
    return _hellinger(out.reshape(x.shape[0], nbins))


def _harmonics(h: np.ndarray, kmax: int) -> np.ndarray:
    """|DFT_k| / DFT_0, k = 1..kmax, of circular histograms h (..., n) -> (..., kmax) float32."""
    f = np.abs(np.fft.rfft(h, axis=-1))
    return (f[..., 1 : kmax + 1] / np.maximum(f[..., :1], 1e-9)).astype(np.float32)


def _polar_mass(mask: np.ndarray, coords: np.ndarray, frame: MaskFrame) -> np.ndarray:
    """Soft polar histogram (b, RINGS, SECTORS) of the mask about its centroid (radius in RMS
    radii), on the mask pooled to at most 56 x 56 px (plenty for 6 x 16 bins)."""
    b, w = mask.shape[:2]
    p = max(1, w // 56)
    if p > 1 and w % p == 0:
        mask = mask.reshape(b, w // p, p, w // p, p).sum(axis=4).sum(axis=2)
        coords = coords.reshape(-1, p).mean(axis=1)
    dx = coords[None, None, :] - frame.centroid[:, 0, None, None]
    dy = coords[None, :, None] - frame.centroid[:, 1, None, None]
    r = np.sqrt(dx * dx + dy * dy) / frame.rms[:, None, None]
    a = np.arctan2(dy, dx) % np.float32(2 * np.pi)
    ri0, ri1, rw = soft_bins(r.reshape(b, -1), RINGS, lo=0.0, hi=2.2)
    ai0, ai1, aw = soft_bins(a.reshape(b, -1), SECTORS, period=2 * np.pi)
    m = mask.reshape(b, -1)
    base = np.arange(b, dtype=np.intp)[:, None] * (RINGS * SECTORS)
    size = b * RINGS * SECTORS
    out = np.zeros(size)
    for ri, rwt in ((ri0, 1.0 - rw), (ri1, rw)):
        for ai, awt in ((ai0, 1.0 - aw), (ai1, aw)):
            out += np.bincount((base + ri * SECTORS + ai).ravel(), (m * rwt * awt).ravel(), minlength=size)
    return out.reshape(b, RINGS, SECTORS)


def image_blocks(
    cells: CellHistograms, mask: np.ndarray, coords: np.ndarray, frame: MaskFrame, texture_eps: float, spectrum_eps: float
) -> dict[str, np.ndarray]:
    """Named image-level blocks, each (b, k) float32 with norm <= 1.

    mask: (b, W, W) float32 coverage; coords: (W,) working pixel centres in crop pixels;
    texture_eps: mean relative gradient below which texture orientation fades out;
    spectrum_eps: noise floor of the Fourier-magnitude blocks.
    """
    b = mask.shape[0]
    total = lambda h: h.sum(axis=(1, 2))  # noqa: E731  (b, G, G, k) -> (b, k)
    half = np.float32(np.sqrt(0.5))

    colour = _hellinger(np.concatenate([total(cells.hue), total(cells.achro_rel)], axis=1))

    polar = _polar_mass(mask, coords, frame)
    ring_mass = polar.sum(axis=2)
    ring_share = ring_mass / np.maximum(ring_mass.sum(axis=1, keepdims=True), 1e-9)
    angular = _harmonics(polar, 4) * np.sqrt(ring_share)[..., None].astype(np.float32)
    layout = np.concatenate([_hellinger(ring_mass), normalise_block(angular.reshape(b, -1), spectrum_eps)], axis=1)
    layout = layout * half

    outline = normalise_block(_harmonics(total(cells.edge), 8), spectrum_eps)

    msum = np.maximum(mask.sum(axis=(1, 2)), 1e-3)
    grad = total(cells.grad) / msum[:, None]  # mean relative gradient per orientation bin
    energy = grad.sum(axis=1)
    fade = np.minimum(energy / np.float32(texture_eps), 1.0)[:, None]
    tex = normalise_block(_harmonics(grad, 4) * fade, spectrum_eps)
    energy_code = _scalar_code(np.log10(np.maximum(energy, 1e-4)), 5, -2.5, -0.5)
    texture = np.concatenate([tex, energy_code], axis=1) * half

    compact = frame.area / (2 * np.pi * frame.rms**2)
    shape = np.concatenate([_scalar_code(frame.elongation, 6, 0.0, 1.0), _scalar_code(compact, 6, 0.3, 1.0)], axis=1)
    shape = shape * half
    return {"colour": colour, "layout": layout, "outline": outline, "texture": texture, "shape": shape}
