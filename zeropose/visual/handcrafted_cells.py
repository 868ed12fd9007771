"""Per-cell histograms of the handcrafted backend, shared by patch and image descriptors.

One soft histogram per grid cell and kind, computed once per batch from
:class:`~zeropose.visual.handcrafted_maps.PixelMaps`; patch descriptors pool them over cell
neighbourhoods, image descriptors sum them over the whole crop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from zeropose.visual.handcrafted_bins import cell_histogram
from zeropose.visual.handcrafted_frame import MaskFrame
from zeropose.visual.handcrafted_maps import PixelMaps

GRAD_BINS = 9  # unsigned intensity gradient orientation, over [0, pi)
EDGE_BINS = 16  # signed silhouette normal, over [0, 2 pi)
HUE_BINS = 12  # hue angle, over [0, 360)
REL_BINS = 3  # achromatic pixels: darker / as bright as / brighter than the object's mean (0.5 .. 1.5)


@dataclass(frozen=True)
class CellHistograms:
    """Histograms of b crops on a G x G grid; every array float32 (b, G, G, bins)."""

    grad: np.ndarray  # (b, G, G, GRAD_BINS) gradient-magnitude weighted
    edge: np.ndarray  # (b, G, G, EDGE_BINS) silhouette-gradient weighted
    hue: np.ndarray  # (b, G, G, HUE_BINS) chromatic-weight weighted
    achro_rel: np.ndarray  # (b, G, G, REL_BINS) achromatic-weight weighted


def cell_histograms(maps: PixelMaps, frame: MaskFrame, cell_index: np.ndarray, grid: int) -> CellHistograms:
    """Histograms per cell; cell_index (W*W,) intp gives each working pixel's cell.

    Orientations are measured from the frame's roll angle (0 unless canonical).
    """
    b = maps.mask.shape[0]
    n = grid * grid
    slot = (np.arange(b, dtype=np.intp)[:, None] * n + cell_index[None, :]).ravel()

    def hist(values, weight, nbins, **kw) -> np.ndarray:
        h = cell_histogram(values.ravel(), weight.ravel(), slot, b * n, nbins, **kw)
        return h.reshape(b, grid, grid, nbins)

    roll = frame.roll[:, None, None]
    grad = hist((maps.grad_ori - roll) % np.float32(np.pi), maps.grad_mag, GRAD_BINS, period=np.pi)
    edge = hist((maps.edge_ori - roll) % np.float32(2 * np.pi), maps.edge_mag, EDGE_BINS, period=2 * np.pi)
    hue = hist(maps.hue, maps.chroma_w, HUE_BINS, period=360.0)
    achro_rel = hist(maps.value_rel, maps.achro_w, REL_BINS, lo=0.5, hi=1.5)
    return CellHistograms(grad=grad, edge=edge, hue=hue, achro_rel=achro_rel)
