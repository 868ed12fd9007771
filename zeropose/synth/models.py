"""The dataset's objects: load the CAD files, write ``models/`` (PLY in mm + models_info.json)."""

from __future__ import annotations

import re
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from zeropose.synth.stable import RestingPoses, resting_poses

_TEXTURE_RE = re.compile(rb"^comment\s+TextureFile\s+(\S+)\s*$", re.MULTILINE)


@dataclass(frozen=True, eq=False)
class SynthObject:
    """One dataset object: ``model`` (CadModel, mesh in mm), surface ``points`` (N, 3) float64
    mm plus hull vertices for placement, hull-vertex array ``hull`` (M, 3) float64 mm (exact
    extremes for projections), and its stable resting poses."""

    obj_id: int
    model: object
    source: Path
    points: np.ndarray
    hull: np.ndarray
    resting: RestingPoses

    @property
    def diameter(self) -> float:
        return float(self.model.info.diameter)


def load_object(
    obj_id: int, path: str | Path, units: str = "mm", target_faces: int | None = None, detect_symmetry: bool = False
) -> SynthObject:
    """Load ``path`` as object ``obj_id`` (>= 1) with ``zeropose.mesh.load_mesh`` (decimated to
    ``target_faces`` when it has more; symmetries detected with ``detect_symmetry``)."""
    import trimesh

    from zeropose.mesh import load_mesh

    if int(obj_id) < 1:
        raise ValueError(f"object ids must be >= 1 (BOP), got {obj_id}")
    path = Path(path)
    kw = {}
    if target_faces:
        kw = {"decimate": True, "target_faces": int(target_faces), "max_faces": max(int(target_faces), 500_000)}
    model = load_mesh(path, units=units, detect_symmetry=detect_symmetry, **kw)
    hull = np.asarray(trimesh.convex.convex_hull(model.vertices).vertices, dtype=np.float64)
    area = float(model.mesh.area)
    n = int(np.clip(area / (model.info.diameter / 40.0) ** 2, 500, 6000))
    points = np.concatenate([hull, model.sample_surface(n, seed=int(obj_id)).astype(np.float64)])
    return SynthObject(int(obj_id), model, path, points, hull, resting_poses(model.vertices))


def _is_plain_copy(obj: SynthObject) -> bool:
    m = obj.model
    return obj.source.suffix.lower() == ".ply" and m.scale_to_mm == 1.0 and m.num_faces == m.num_faces_original


def export_model(obj: SynthObject, models_dir: str | Path) -> Path:
    """Write ``models_dir/obj_XXXXXX.ply``: a byte copy of a PLY file in mm (plus the texture it
    names), else the loaded mesh (mm, decimated if asked; textures baked to vertex colours)."""
    models_dir = Path(models_dir)
    models_dir.mkdir(parents=True, exist_ok=True)
    dst = models_dir / f"obj_{obj.obj_id:06d}.ply"
    if _is_plain_copy(obj):
        shutil.copyfile(obj.source, dst)
        header = obj.source.read_bytes()[:4096]
        for name in _TEXTURE_RE.findall(header):
            tex = obj.source.parent / name.decode("utf-8", "replace")
            if tex.is_file() and "/" not in name.decode("utf-8", "replace"):
                shutil.copyfile(tex, models_dir / tex.name)
        return dst
    mesh = obj.model.mesh.copy()
    if getattr(mesh.visual, "kind", None) == "texture":
        mesh.visual = mesh.visual.to_color()
    dst.write_bytes(mesh.export(file_type="ply", encoding="binary"))
    return dst


def bop_info(obj: SynthObject):
    """The object's ``ModelInfo`` for models_info.json: detected (geometric) symmetries are kept
    only for models without colour variation, since in BOP a texture breaks a shape symmetry."""
    info = obj.model.info
    return info.with_symmetries() if getattr(obj.model, "has_color", False) else info


def write_models(objects: list[SynthObject], models_dir: str | Path) -> Path:
    """Export every object and write ``models_info.json``; returns the models folder."""
    from zeropose.mesh import write_models_info

    models_dir = Path(models_dir)
    for obj in objects:
        export_model(obj, models_dir)
    write_models_info({o.obj_id: bop_info(o) for o in objects}, models_dir / "models_info.json")
    return models_dir


__all__ = ["SynthObject", "load_object", "export_model", "bop_info", "write_models"]
