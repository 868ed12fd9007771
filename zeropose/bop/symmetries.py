"""Symmetry transformations of an object from its BOP ``models_info`` entry.

Follows the BOP toolkit's ``get_symmetry_transformations``: the identity plus the discrete
symmetries, each combined with every step of the discretised continuous symmetries.
"""

from __future__ import annotations

import numpy as np


def axis_angle_matrix(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation (3, 3) float64 by ``angle`` radians about ``axis`` (3,) (normalised here)."""
    axis = np.asarray(axis, dtype=np.float64).reshape(-1)
    if axis.shape != (3,):
        raise ValueError(f"axis must have shape (3,), got {axis.shape}")
    n = np.linalg.norm(axis)
    if not np.isfinite(n) or n == 0:
        raise ValueError(f"axis must be a non-zero finite vector, got {axis.tolist()}")
    a = axis / n
    c, s = np.cos(angle), np.sin(angle)
    cross = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return c * np.eye(3) + (1.0 - c) * np.outer(a, a) + s * cross


def symmetry_transforms(model_info: dict, max_sym_disc_step: float = 0.01) -> list[np.ndarray]:
    """Symmetry transforms (each (4, 4) float64, ``model_from_model``) of one object.

    ``model_info``: a BOP models_info entry; optional ``symmetries_discrete`` (list of 16
    values, row-major 4x4, mm) and ``symmetries_continuous`` (list of ``{"axis": [3],
    "offset": [3]}``). ``max_sym_disc_step``: largest fraction of the diameter the point
    farthest from a continuous axis may travel between consecutive discrete steps; the
    number of steps is ``ceil(pi / max_sym_disc_step)``. The first transform is the identity.
    """
    if not max_sym_disc_step > 0:
        raise ValueError(f"max_sym_disc_step must be > 0, got {max_sym_disc_step}")
    disc = [np.eye(4)]
    for i, sym in enumerate(model_info.get("symmetries_discrete", []) or []):
        T = np.asarray(sym, dtype=np.float64).reshape(-1)
        if T.shape != (16,):
            raise ValueError(f"symmetries_discrete[{i}] must have 16 values, got {T.shape[0]}")
        disc.append(T.reshape(4, 4).copy())

    cont: list[np.ndarray] = []
    for i, sym in enumerate(model_info.get("symmetries_continuous", []) or []):
        offset = np.asarray(sym.get("offset", [0.0, 0.0, 0.0]), dtype=np.float64).reshape(-1)
        if offset.shape != (3,):
            raise ValueError(f"symmetries_continuous[{i}].offset must have 3 values, got {offset.shape}")
        n_steps = int(np.ceil(np.pi / max_sym_disc_step))
        step = 2.0 * np.pi / n_steps
        for k in range(n_steps):
            R = axis_angle_matrix(np.asarray(sym["axis"]), k * step)
            T = np.eye(4)
            T[:3, :3] = R
            T[:3, 3] = offset - R @ offset
            cont.append(T)

    if not cont:
        return disc
    return [Tc @ Td for Td in disc for Tc in cont]
