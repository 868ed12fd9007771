"""Soft (linearly interpolated) histograms per grid cell, and box pooling over cells.

Helpers of the handcrafted visual backend. Every histogram is built with two
``np.bincount`` passes over the whole batch at once (no Python loop over pixels or cells).
"""

from __future__ import annotations

import numpy as np


def soft_bins(
    x: np.ndarray, nbins: int, *, period: float | None = None, lo: float = 0.0, hi: float = 1.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Linear interpolation of values into ``nbins`` bins.

    x: (...) float array. Circular when ``period`` is given (bin centres at
    ``(k + 0.5) * period / nbins``), else bin centres spread evenly over [lo, hi] with
    values clamped to that range. Returns ``(i0, i1, w1)``: (...) intp lower / upper bin
    index and (...) float32 weight of the upper bin (the lower one gets ``1 - w1``).
    """
    x = np.asarray(x, dtype=np.float32)
    if period is not None:
        pos = x * np.float32(nbins / period) - np.float32(0.5)
        f = np.floor(pos)
        w1 = pos - f
        # fold into [0, nbins): -1 -> nbins - 1 (and values a rounding error past the period)
        f[f < 0] += nbins
        f[f >= nbins] -= nbins
        i0 = f.astype(np.intp)
        i1 = i0 + 1
        i1[i1 == nbins] = 0
        return i0, i1, w1
    if nbins == 1:
        z = np.zeros(x.shape, dtype=np.intp)
        return z, z, np.zeros(x.shape, dtype=np.float32)
    pos = np.clip((x - np.float32(lo)) * np.float32((nbins - 1) / (hi - lo)), 0.0, nbins - 1)
    f = np.minimum(np.floor(pos), nbins - 2)
    w1 = (pos - f).astype(np.float32)
    i0 = f.astype(np.intp)
    return i0, i0 + 1, w1


def cell_histogram(
    values: np.ndarray,
    weight: np.ndarray,
    slot: np.ndarray,
    n_slots: int,
    nbins: int,
    **bin_kw,
) -> np.ndarray:
    """Soft histograms of ``values`` per slot (a slot is one cell of one crop).

    values, weight: (N,) float32 values and their weights; slot: (N,) intp slot of each
    value in [0, n_slots); bin_kw: :func:`soft_bins` options (``period`` or ``lo``/``hi``).
    Values of zero weight are skipped. Returns (n_slots, nbins) float32.
    """
    nz = np.flatnonzero(weight)
    size = n_slots * nbins
    if nz.size == 0:
        return np.zeros((n_slots, nbins), np.float32)
    w = weight[nz]
    i0, i1, w1 = soft_bins(values[nz], nbins, **bin_kw)
    base = slot[nz] * nbins
    w_hi = w * w1
    h = np.bincount(base + i0, w - w_hi, minlength=size)
    h += np.bincount(base + i1, w_hi, minlength=size)
    return h.reshape(n_slots, nbins).astype(np.float32)


def box_pool(h: np.ndarray, radius: int) -> np.ndarray:
    """Sum of non-negative (b, G, G, K) cell values over (2 radius + 1)^2 neighbourhoods (zero outside)."""
    if radius == 0:
        return h
    k = 2 * radius + 1
    p = np.pad(h, ((0, 0), (radius + 1, radius), (radius + 1, radius), (0, 0)))
    c = p.cumsum(axis=1, dtype=np.float64).cumsum(axis=2)
    out = c[:, k:, k:] - c[:, :-k, k:] - c[:, k:, :-k] + c[:, :-k, :-k]
    return np.maximum(out, 0.0).astype(np.float32)  # sums of non-negative values; drop rounding



def normalise_block(v: np.ndarray, eps: float) -> np.ndarray:
    """v / sqrt(|v|^2 + eps^2) along the last axis: unit norm for strong blocks, shrunk weak ones."""
    n2 = (v * v).sum(axis=-1)
    return (v / np.sqrt(n2 + np.float32(eps * eps))[..., None]).astype(np.float32)
