"""COCO compressed run-length encoding of binary masks (JSON-friendly: counts as ``str``)."""

from __future__ import annotations

import warnings

import numpy as np


def _mask_utils():
    try:
        from pycocotools import mask as mask_utils
    except ImportError as exc:  # pragma: no cover - pycocotools is a core dependency
        raise ImportError("zeropose.bop.rle needs pycocotools: pip install pycocotools==2.0.11") from exc
    return mask_utils


def mask_to_rle(mask: np.ndarray) -> dict:
    """Encode a mask (H, W) bool (any dtype; nonzero = on) as ``{"size": [H, W], "counts": str}``.

    The counts are COCO's compressed RLE string, column-major as in pycocotools.
    """
    mask = np.asarray(mask)
    if mask.ndim != 2:
        raise ValueError(f"mask must have shape (H, W), got {tuple(mask.shape)}")
    rle = _mask_utils().encode(np.asfortranarray(mask != 0, dtype=np.uint8))
    counts = rle["counts"]
    if isinstance(counts, bytes):
        counts = counts.decode("ascii")
    return {"size": [int(rle["size"][0]), int(rle["size"][1])], "counts": counts}


def rle_to_mask(rle: dict) -> np.ndarray:
    """Decode an RLE dict (compressed ``str``/``bytes`` counts, or uncompressed ``list``) to (H, W) bool."""
    if not isinstance(rle, dict) or "size" not in rle or "counts" not in rle:
        raise ValueError(f"rle must be a dict with 'size' and 'counts', got {type(rle).__name__}")
    size = [int(s) for s in rle["size"]]
    if len(size) != 2:
        raise ValueError(f"rle size must be [H, W], got {rle['size']!r}")
    mu = _mask_utils()
    counts = rle["counts"]
    if isinstance(counts, list):
        if sum(int(c) for c in counts) != size[0] * size[1]:
            raise ValueError(f"uncompressed rle counts sum to {sum(counts)}, expected {size[0] * size[1]}")
        coded = mu.frPyObjects({"size": size, "counts": [int(c) for c in counts]}, size[0], size[1])
    elif isinstance(counts, (str, bytes)):
        coded = {"size": size, "counts": counts.encode("ascii") if isinstance(counts, str) else counts}
    else:
        raise ValueError(f"rle counts must be str, bytes or list, got {type(counts).__name__}")
    with warnings.catch_warnings():
        # pycocotools 2.0.x trips numpy 2's __array__ copy-keyword deprecation inside decode.
        warnings.simplefilter("ignore", DeprecationWarning)
        return mu.decode(coded).astype(bool)
