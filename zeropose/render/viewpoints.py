"""Template viewpoints on an icosphere around the model centre.

Counts: 6 (the axis views), 12, 42, 162, 642 (icosphere subdivision 0..3). The camera sits at
``center + distance * direction`` looking at the centre; the in-plane rotation is fixed by an
up vector (model +z, or +y for views along z), so each direction gives exactly one pose.
"""

from __future__ import annotations

import numpy as np

from zeropose.geometry.rotations import look_at

_ICO_LEVEL = {12: 0, 42: 1, 162: 2, 642: 3}
SUPPORTED_COUNTS = (6, 12, 42, 162, 642)


def viewpoint_directions(count: int) -> np.ndarray:
    """Unit directions (count, 3) float64 from the model centre to the camera."""
    if count == 6:
        return np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float64)
    if count not in _ICO_LEVEL:
        raise ValueError(f"number of templates must be one of {SUPPORTED_COUNTS}, got {count}")
    import trimesh

    verts = np.asarray(trimesh.creation.icosphere(subdivisions=_ICO_LEVEL[count], radius=1.0).vertices, dtype=np.float64)
    return verts / np.linalg.norm(verts, axis=1, keepdims=True)


def template_poses(count: int, center: np.ndarray, distance: float) -> np.ndarray:
    """``cam_from_model`` (count, 4, 4) float64 of cameras looking at ``center`` (3,) mm from ``distance`` mm."""
    center = np.asarray(center, dtype=np.float64).reshape(3)
    if not distance > 0:
        raise ValueError(f"distance must be > 0, got {distance}")
    dirs = viewpoint_directions(count)
    out = np.empty((len(dirs), 4, 4))
    for i, d in enumerate(dirs):
        up = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.99 else np.array([0.0, 1.0, 0.0])
        out[i] = look_at(center + distance * d, center, up)
    return out
