"""CAD ingest: load CAD/mesh files in millimetres, validate them, derive size and symmetry facts.

Entry point: ``load_mesh(source, units="auto", *, file_type=None, max_faces=500_000,
decimate=False, target_faces=None, detect_symmetry=False) -> CadModel``. The model stays in
the CAD file's own frame (never recentred or reoriented); units are millimetres.
"""

from zeropose.mesh.errors import (
    AbsurdSizeError,
    DegenerateMeshError,
    EmptyMeshError,
    MeshError,
    NonFiniteVerticesError,
    TooManyFacesError,
    UnknownFormatError,
    UnreadableMeshError,
)
from zeropose.mesh.formats import FORMATS
from zeropose.mesh.info import ModelInfo, compute_model_info, write_models_info
from zeropose.mesh.load import load_mesh
from zeropose.mesh.model import CadModel, mesh_content_hash
from zeropose.mesh.symmetry import SymmetryConfig, detect_symmetries
from zeropose.mesh.units import UNIT_TO_MM, infer_units

__all__ = [
    "load_mesh",
    "CadModel",
    "ModelInfo",
    "compute_model_info",
    "write_models_info",
    "mesh_content_hash",
    "detect_symmetries",
    "SymmetryConfig",
    "FORMATS",
    "UNIT_TO_MM",
    "infer_units",
    "MeshError",
    "UnreadableMeshError",
    "UnknownFormatError",
    "EmptyMeshError",
    "NonFiniteVerticesError",
    "DegenerateMeshError",
    "AbsurdSizeError",
    "TooManyFacesError",
]
