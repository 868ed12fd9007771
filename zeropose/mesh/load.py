"""``load_mesh``: any supported CAD/mesh file -> a validated ``CadModel`` in millimetres."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from zeropose.mesh.decimate import decimate_mesh
from zeropose.mesh.diameter import max_pairwise_distance
from zeropose.mesh.errors import AbsurdSizeError, TooManyFacesError
from zeropose.mesh.formats import resolve_format
from zeropose.mesh.info import compute_model_info
from zeropose.mesh.model import CadModel, mesh_content_hash
from zeropose.mesh.reader import read_geometries
from zeropose.mesh.symmetry import SymmetryConfig, detect_symmetries
from zeropose.mesh.units import (
    MAX_DIAMETER_MM,
    MIN_DIAMETER_MM,
    UNIT_TO_MM,
    UnitDecision,
    decide_units,
    normalize_units,
    suggest_units,
)
from zeropose.mesh.validate import check_nondegenerate, check_structure
from zeropose.mesh.visuals import concatenate_meshes, has_color, normalize_visual


def _check_int(name: str, value, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} must be an int >= {minimum}, got {value!r}")
    return int(value)


def _absurd_size_message(diameter_mm: float, decision: UnitDecision) -> str:
    d_file = diameter_mm / decision.scale_to_mm
    msg = (
        f"the model's diameter is {diameter_mm:.4g} mm after reading the file in {decision.unit!r} "
        f"({decision.reason}); supported diameters are {MIN_DIAMETER_MM:g} mm .. {MAX_DIAMETER_MM / 1000:g} m."
    )
    options = [u for u in suggest_units(d_file) if u != decision.unit]
    if options:
        hints = ", ".join(f"units={u!r} ({d_file * UNIT_TO_MM[u]:.4g} mm)" for u in options)
        return msg + f" The file is likely in another unit: try {hints}."
    return msg + " No supported unit makes it a plausible part size (5 mm .. 3 m); check the file."


def load_mesh(
    source: str | Path | bytes,
    units: str = "auto",
    *,
    file_type: str | None = None,
    max_faces: int = 500_000,
    decimate: bool = False,
    target_faces: int | None = None,
    detect_symmetry: bool = False,
    symmetry_config: SymmetryConfig | None = None,
) -> CadModel:
    """Load a CAD/mesh file as a ``CadModel`` in millimetres, in the file's own frame.

    source: a file path, or the file's bytes (then pass ``file_type``, e.g. the upload's
      extension; without it the format is sniffed from the content where possible).
      Formats: PLY (vertex colours, or a texture named by a ``TextureFile`` comment beside the
      file), OBJ (+MTL/texture), STL, glTF/GLB, OFF, STEP/STP (through cascadio; metres,
      vertices welded). Several geometries are concatenated into one mesh, with visuals kept
      where trimesh can merge them. The model is never recentred or reoriented.
    units: "mm", "cm", "m", "in" for the file's coordinates, or "auto" (mm vs m from the
      largest bbox extent; see ``zeropose.mesh.units``). STEP is always metres.
    max_faces: more faces than this raise ``TooManyFacesError`` unless ``decimate``.
    decimate: simplify meshes with more than ``target_faces`` faces (quadric decimation,
      colours kept as vertex colours).
    target_faces: face budget of decimation (default ``max_faces``; needs ``decimate``).
    detect_symmetry: run ``detect_symmetries`` and store the result in ``info``.
    symmetry_config: settings for that detection.

    Raises a ``MeshError`` subclass (see ``zeropose.mesh.errors``) for bad files, and
    ``ValueError`` for bad arguments.
    """
    units = normalize_units(units)
    max_faces = _check_int("max_faces", max_faces, 1)
    if target_faces is not None:
        if not decimate:
            raise ValueError("target_faces is only used with decimate=True")
        target_faces = _check_int("target_faces", target_faces, 4)
        if target_faces > max_faces:
            raise ValueError(f"target_faces ({target_faces}) must not exceed max_faces ({max_faces})")
    budget = target_faces if target_faces is not None else max_faces

    fmt = resolve_format(source, file_type)
    parts, warnings = read_geometries(source, fmt)
    dropped = False
    for part in parts:
        _, notes, was_dropped = normalize_visual(part)
        dropped |= was_dropped
        warnings.extend(notes)
    mesh, notes = concatenate_meshes(parts)
    warnings = list(dict.fromkeys(warnings + notes))
    check_structure(np.asarray(mesh.vertices), np.asarray(mesh.faces))
    if fmt == "step" or (dropped and getattr(mesh.visual, "kind", None) != "texture"):
        # STEP arrives split per face; a dropped texture leaves UV seams: weld both
        mesh.merge_vertices(merge_tex=True, merge_norm=True)
    check_nondegenerate(np.asarray(mesh.vertices), np.asarray(mesh.faces))

    extent = float(np.ptp(np.asarray(mesh.vertices), axis=0).max())
    decision = decide_units(units, extent, fmt)
    if decision.scale_to_mm != 1.0:
        mesh.apply_scale(decision.scale_to_mm)

    num_faces_original = int(len(mesh.faces))
    if num_faces_original > max_faces and not decimate:
        raise TooManyFacesError(
            f"the mesh has {num_faces_original} faces, more than max_faces={max_faces}; pass "
            f"decimate=True to simplify it (to target_faces, default max_faces)"
        )
    diameter = max_pairwise_distance(np.asarray(mesh.vertices))
    if not (MIN_DIAMETER_MM <= diameter <= MAX_DIAMETER_MM):
        raise AbsurdSizeError(_absurd_size_message(diameter, decision))

    if decimate and num_faces_original > budget:
        mesh, notes = decimate_mesh(mesh, budget)
        warnings.extend(notes)
        check_nondegenerate(np.asarray(mesh.vertices), np.asarray(mesh.faces))
        diameter = None  # the vertices changed

    info = compute_model_info(np.asarray(mesh.vertices), diameter=diameter)
    if detect_symmetry:
        discrete, continuous = detect_symmetries(mesh, symmetry_config, diameter=info.diameter)
        info = info.with_symmetries(discrete, continuous)

    return CadModel(
        mesh=mesh,
        info=info,
        units=decision.unit,
        units_inferred=decision.inferred,
        units_reason=decision.reason,
        source_format=fmt,
        num_faces=int(len(mesh.faces)),
        has_color=has_color(mesh),
        content_hash=mesh_content_hash(np.asarray(mesh.vertices), np.asarray(mesh.faces)),
        scale_to_mm=decision.scale_to_mm,
        num_faces_original=num_faces_original,
        warnings=tuple(warnings),
    )


__all__ = ["load_mesh"]
