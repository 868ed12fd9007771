"""Mesh simplification (quadric edge collapse) that keeps vertex colours."""

from __future__ import annotations

import numpy as np


def decimate_mesh(mesh, target_faces: int):
    """Simplify ``mesh`` to at most ``target_faces`` triangles with open3d's quadric decimation.

    mesh: trimesh.Trimesh. Vertex/face colours are kept as vertex colours; a texture is first
    baked into vertex colours (UVs cannot survive the edge collapses). The frame is unchanged.
    Returns (new trimesh.Trimesh, warnings list).
    """
    import trimesh

    target_faces = int(target_faces)
    if target_faces < 4:
        raise ValueError(f"target_faces must be >= 4, got {target_faces}")
    if len(mesh.faces) <= target_faces:
        return mesh, []
    try:
        import open3d as o3d
    except ImportError as exc:  # pragma: no cover - open3d is a core dependency
        raise ImportError("decimation needs open3d: pip install open3d-cpu==0.20.0") from exc

    warnings: list[str] = []
    colors = None
    kind = getattr(mesh.visual, "kind", None)
    if kind == "texture":
        try:
            colors = np.asarray(mesh.visual.to_color().vertex_colors)
            warnings.append("decimation baked the texture into vertex colours")
        except Exception as exc:  # noqa: BLE001 - keep geometry even if baking fails
            warnings.append(f"decimation dropped the texture (could not bake it: {exc})")
    elif kind in ("vertex", "face"):
        colors = np.asarray(mesh.visual.vertex_colors)

    om = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(np.asarray(mesh.vertices, dtype=np.float64)),
        o3d.utility.Vector3iVector(np.asarray(mesh.faces, dtype=np.int32)),
    )
    if colors is not None:
        om.vertex_colors = o3d.utility.Vector3dVector(colors[:, :3].astype(np.float64) / 255.0)
    out = om.simplify_quadric_decimation(target_number_of_triangles=target_faces)
    out.remove_unreferenced_vertices()
    v = np.asarray(out.vertices, dtype=np.float64)
    f = np.asarray(out.triangles, dtype=np.int64)
    result = trimesh.Trimesh(vertices=v, faces=f, process=False)
    if colors is not None and out.has_vertex_colors():
        rgb = np.clip(np.round(np.asarray(out.vertex_colors) * 255.0), 0, 255).astype(np.uint8)
        rgba = np.concatenate([rgb, np.full((len(rgb), 1), 255, np.uint8)], axis=1)
        result.visual = trimesh.visual.ColorVisuals(result, vertex_colors=rgba)
    warnings.append(f"decimated from {len(mesh.faces)} to {len(f)} faces")
    return result, warnings


__all__ = ["decimate_mesh"]
