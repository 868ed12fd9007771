"""``CadModel``: a loaded CAD model in millimetres with its derived facts."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field, replace

import numpy as np

from zeropose.mesh.info import ModelInfo
from zeropose.mesh.sampling import sample_triangles


def mesh_content_hash(vertices: np.ndarray, faces: np.ndarray) -> str:
    """sha256 hex of the geometry: vertices as little-endian float64 (mm), then faces as int64.

    vertices: (V, 3) float; faces: (F, 3) int. Visuals are not part of the hash.
    """
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(vertices, dtype="<f8").tobytes())
    h.update(np.ascontiguousarray(faces, dtype="<i8").tobytes())
    return h.hexdigest()


@dataclass(frozen=True, eq=False)
class CadModel:
    """A CAD model ready for onboarding, in mm and in the CAD file's own frame.

    mesh: trimesh.Trimesh in mm, its visual (vertex colours or texture) kept.
    info: size/symmetry facts (``ModelInfo``).
    units: unit the file was read in ("mm", "cm", "m", "in"), declared or inferred.
    units_inferred: True when ``units`` was inferred from the extent (units="auto").
    units_reason: why that unit was used, one human sentence.
    source_format: normalised file format ("ply", "obj", "stl", "glb", "gltf", "off", "step").
    num_faces: triangles in ``mesh``.
    has_color: True when the mesh has non-uniform vertex/face colours or a real texture.
    content_hash: sha256 of the canonical geometry (see ``mesh_content_hash``).
    scale_to_mm: factor applied to the file's coordinates.
    num_faces_original: triangles in the file before any decimation.
    warnings: human notes from loading (dropped texture, decimation, ...).
    """

    mesh: object
    info: ModelInfo
    units: str
    units_inferred: bool
    units_reason: str
    source_format: str
    num_faces: int
    has_color: bool
    content_hash: str
    scale_to_mm: float = 1.0
    num_faces_original: int = 0
    warnings: tuple[str, ...] = field(default=())

    @property
    def vertices(self) -> np.ndarray:
        """(V, 3) float64 vertices in mm."""
        return np.asarray(self.mesh.vertices)

    @property
    def faces(self) -> np.ndarray:
        """(F, 3) int64 triangle indices."""
        return np.asarray(self.mesh.faces)

    def without_colour(self) -> "CadModel":
        """A copy whose mesh is uniform grey (trimesh's default colour, as for a CAD file without
        colours or texture), ``has_color`` False; geometry, frame and ``content_hash`` unchanged.
        For measuring what untextured CAD meets on coloured real parts."""
        import trimesh

        mesh = self.mesh.copy()
        mesh.visual = trimesh.visual.ColorVisuals(mesh)
        return replace(self, mesh=mesh, has_color=False,
                       warnings=self.warnings + ("colours removed: the model is onboarded as grey CAD",))

    def sample_surface(self, n: int, seed: int = 0) -> np.ndarray:
        """``n`` points uniform over the surface (by area), (n, 3) float32 mm; same seed, same points."""
        return sample_triangles(self.vertices, self.faces, n, seed).astype(np.float32)


__all__ = ["CadModel", "mesh_content_hash"]
