"""Shape and dtype checks shared by public functions (raise ``ValueError`` with what was got)."""

from __future__ import annotations

import numpy as np


def check_shape(name: str, arr: np.ndarray, shape: tuple) -> np.ndarray:
    """Check ``arr.shape`` against ``shape`` (``None`` = any size on that axis).

    Returns ``np.asarray(arr)``; raises ``ValueError`` naming ``name``, expected and got.
    """
    arr = np.asarray(arr)
    ok = arr.ndim == len(shape) and all(s is None or s == g for s, g in zip(shape, arr.shape))
    if not ok:
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{name} must have shape {want}, got {tuple(arr.shape)}")
    return arr


def check_finite(name: str, arr: np.ndarray) -> np.ndarray:
    """Raise ``ValueError`` if ``arr`` has NaN or inf."""
    arr = np.asarray(arr)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or inf values")
    return arr
