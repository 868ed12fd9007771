"""Appearance of loaded meshes: drop unusable textures, merge parts, tell whether there is colour."""

from __future__ import annotations

import numpy as np


def texture_image(visual) -> object | None:
    """The base-colour image (PIL) of a texture visual, or None."""
    material = getattr(visual, "material", None)
    if material is None:
        return None
    image = getattr(material, "image", None)  # SimpleMaterial
    if image is None:
        image = getattr(material, "baseColorTexture", None)  # PBRMaterial
    return image


def _is_placeholder(image) -> bool:
    """trimesh stands in a 2x2 single-colour image when a texture file could not be loaded."""
    if image is None:
        return True
    w, h = image.size
    if w * h > 4:
        return False
    arr = np.asarray(image)
    pixels = arr.reshape(w * h, -1)
    return bool(np.all(pixels == pixels[0]))


def has_real_texture(mesh) -> bool:
    """True when ``mesh`` has UVs and a texture image that is not a stand-in."""
    visual = mesh.visual
    if getattr(visual, "kind", None) != "texture" or getattr(visual, "uv", None) is None:
        return False
    return not _is_placeholder(texture_image(visual))


def normalize_visual(mesh) -> tuple[object, list[str], bool]:
    """Replace a texture visual that has no usable image by the material's uniform colour.

    mesh: trimesh.Trimesh (modified in place and returned).
    Returns (mesh, warnings, dropped): ``dropped`` says UV-mapped texture was replaced (its
    image missing); a material without UVs just becomes its colour, without a warning.
    """
    import trimesh

    visual = mesh.visual
    if not isinstance(visual, trimesh.visual.TextureVisuals):
        return mesh, [], False
    if has_real_texture(mesh):
        return mesh, [], False
    material = getattr(visual, "material", None)
    color = None
    if material is not None:
        try:
            color = np.asarray(material.main_color, dtype=np.uint8).reshape(4)
        except (AttributeError, ValueError, TypeError):
            color = None
    if color is None:
        mesh.visual = trimesh.visual.ColorVisuals(mesh)
    else:
        mesh.visual = trimesh.visual.ColorVisuals(mesh, vertex_colors=np.tile(color, (len(mesh.vertices), 1)))
    if getattr(visual, "uv", None) is None:  # a plain material colour (e.g. glTF/STEP parts)
        return mesh, [], False
    note = "texture dropped: its image is missing or unreadable; the part gets its material's uniform colour"
    return mesh, [note], True


def _vertex_rgba(mesh) -> np.ndarray | None:
    """(V, 4) uint8 colours of a part's vertices, or None when it has no colour at all."""
    kind = getattr(mesh.visual, "kind", None)
    if kind == "texture":
        try:
            return np.asarray(mesh.visual.to_color().vertex_colors, dtype=np.uint8)
        except Exception:  # noqa: BLE001 - a texture that cannot be sampled: no colour
            return None
    if kind in ("vertex", "face"):
        return np.asarray(mesh.visual.vertex_colors, dtype=np.uint8)
    return None


def concatenate_meshes(meshes: list) -> tuple[object, list[str]]:
    """One trimesh from several parts, keeping their appearance where possible.

    meshes: trimesh.Trimesh parts (already in a common frame). When every part has a real
    texture, trimesh merges them into one textured mesh (texture atlas). Otherwise every
    part's colour (texture sampled at its vertices, face colours, vertex colours, or the
    default grey for uncoloured parts) becomes vertex colours of the result.
    Returns (mesh, warnings).
    """
    import trimesh

    if len(meshes) == 1:
        return meshes[0], []
    if all(has_real_texture(m) for m in meshes):
        merged = trimesh.util.concatenate(meshes)
        if has_real_texture(merged):
            return merged, []
    colours = [_vertex_rgba(m) for m in meshes]
    offsets = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
    vertices = np.concatenate([np.asarray(m.vertices, dtype=np.float64) for m in meshes])
    faces = np.concatenate([np.asarray(m.faces, dtype=np.int64) + o for m, o in zip(meshes, offsets)])
    merged = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
    warnings = []
    if any(c is not None for c in colours):
        default = np.array(trimesh.visual.DEFAULT_COLOR, dtype=np.uint8)
        rgba = np.concatenate(
            [c if c is not None else np.tile(default, (len(m.vertices), 1)) for c, m in zip(colours, meshes)]
        )
        merged.visual = trimesh.visual.ColorVisuals(merged, vertex_colors=rgba)
        if any(getattr(m.visual, "kind", None) == "texture" for m in meshes):
            warnings.append("parts with textures were merged with other parts: textures became vertex colours")
    return merged, warnings


def has_color(mesh) -> bool:
    """True when the mesh carries non-uniform vertex/face colours or a real texture image."""
    visual = mesh.visual
    kind = getattr(visual, "kind", None)
    if kind == "texture":
        return has_real_texture(mesh)
    if kind == "vertex":
        c = np.asarray(visual.vertex_colors)
    elif kind == "face":
        c = np.asarray(visual.face_colors)
    else:
        return False
    return bool(len(c) > 0 and np.any(c != c[0]))


__all__ = ["texture_image", "has_real_texture", "normalize_visual", "concatenate_meshes", "has_color"]
