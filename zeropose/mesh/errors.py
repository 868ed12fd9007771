"""Typed errors of CAD ingest: each has a machine-readable ``code`` and a human message.

All are ``ValueError`` subclasses, so callers that only know "bad input" can catch that.
"""

from __future__ import annotations


class MeshError(ValueError):
    """A CAD file that cannot become a usable model. ``code`` is stable and machine-readable."""

    code: str = "mesh_error"

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message

    def to_dict(self) -> dict:
        """``{"code": ..., "message": ...}`` for an API error body."""
        return {"code": self.code, "message": self.message}


class UnreadableMeshError(MeshError):
    """The file is missing, truncated or not valid in its declared format."""

    code = "unreadable"


class UnknownFormatError(MeshError):
    """The file type is not one of the supported formats, or cannot be determined."""

    code = "unknown_format"


class EmptyMeshError(MeshError):
    """The file holds no triangles (no vertices, no faces, or only points/lines)."""

    code = "empty"


class NonFiniteVerticesError(MeshError):
    """Some vertex coordinates are NaN or infinite."""

    code = "non_finite"


class DegenerateMeshError(MeshError):
    """No usable 3D extent: all vertices coincide, lie on a plane or line, or all faces have zero area."""

    code = "degenerate"


class AbsurdSizeError(MeshError):
    """After unit conversion the diameter is outside the supported range (1 mm .. 10 m)."""

    code = "absurd_size"


class TooManyFacesError(MeshError):
    """More faces than ``max_faces`` and decimation was not requested."""

    code = "too_many_faces"


__all__ = [
    "MeshError",
    "UnreadableMeshError",
    "UnknownFormatError",
    "EmptyMeshError",
    "NonFiniteVerticesError",
    "DegenerateMeshError",
    "AbsurdSizeError",
    "TooManyFacesError",
]
