"""Checks that a loaded mesh is usable for 6D pose: finite, indexed correctly, truly 3D."""

from __future__ import annotations

import numpy as np

from zeropose.mesh.errors import (
    DegenerateMeshError,
    EmptyMeshError,
    NonFiniteVerticesError,
    UnreadableMeshError,
)

# Relative thickness (of the largest extent) below which a vertex set counts as planar.
PLANAR_REL_TOL = 1e-9


def check_structure(vertices: np.ndarray, faces: np.ndarray) -> None:
    """Raise for no triangles, non-finite coordinates or out-of-range face indices.

    vertices: (V, 3) float; faces: (F, 3) int.
    """
    if len(vertices) == 0 or len(faces) == 0:
        raise EmptyMeshError(f"the mesh has no triangles ({len(vertices)} vertices, {len(faces)} faces)")
    bad = ~np.isfinite(vertices).all(axis=1)
    if bad.any():
        raise NonFiniteVerticesError(
            f"{int(bad.sum())} of {len(vertices)} vertices have NaN or infinite coordinates "
            f"(first at index {int(np.argmax(bad))})"
        )
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise UnreadableMeshError(
            f"face indices must be in [0, {len(vertices) - 1}], got [{int(faces.min())}, {int(faces.max())}]"
        )


def check_nondegenerate(vertices: np.ndarray, faces: np.ndarray) -> None:
    """Raise ``DegenerateMeshError`` when the mesh has no 3D extent or no area.

    Degenerate: all vertices coincide (largest extent 0); the vertices lie on one plane or
    line (in any orientation, thickness <= 1e-9 of the largest extent); or every face has
    zero area. vertices: (V, 3) float; faces: (F, 3) int.
    """
    extent = vertices.max(0) - vertices.min(0)
    largest = float(extent.max())
    if largest == 0.0:
        raise DegenerateMeshError("all vertices coincide (the bounding box has zero extent)")
    centred = (vertices - vertices.mean(0)) / largest
    # smallest principal direction of the vertex cloud, thickness along it
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    thickness = float(np.ptp(centred @ vt[-1]))
    if thickness <= PLANAR_REL_TOL:
        raise DegenerateMeshError(
            f"the mesh is flat: all vertices lie on one plane (bbox extents {np.round(extent, 6).tolist()}); "
            "a 6D pose needs a 3D shape"
        )
    tri = vertices[faces]
    area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    if float(area2.max()) <= 1e-12 * largest * largest:
        raise DegenerateMeshError(f"all {len(faces)} faces have zero area")


__all__ = ["check_structure", "check_nondegenerate", "PLANAR_REL_TOL"]
