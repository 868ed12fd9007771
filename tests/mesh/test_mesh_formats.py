"""Each supported format loads, from a path and from bytes, in the file's own frame."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from PIL import Image

from zeropose.mesh import UnknownFormatError, load_mesh
from zeropose.mesh.formats import normalize_file_type, resolve_format, sniff_format

SIZE = np.array([30.0, 20.0, 10.0])
SHIFT = np.array([5.0, -3.0, 7.0])  # off-centre on purpose: the loader must not recentre


def _box(colored: bool = True, seed: int = 0) -> trimesh.Trimesh:
    box = trimesh.creation.box(SIZE)
    box.apply_translation(SHIFT)
    if colored:
        rng = np.random.default_rng(seed)
        colors = rng.integers(0, 256, (len(box.vertices), 4), dtype=np.uint8)
        colors[:, 3] = 255
        box.visual.vertex_colors = colors
    return box


@pytest.mark.parametrize("ext", ["ply", "obj", "stl", "glb", "off"])
def test_each_format_loads_from_path_and_bytes(tmp_path, ext):
    box = _box()
    path = tmp_path / f"box.{ext}"
    box.export(path)
    model = load_mesh(path, units="mm")
    assert model.source_format == ext
    assert model.num_faces == 12
    np.testing.assert_allclose(model.info.min, SHIFT - SIZE / 2, atol=1e-5)
    np.testing.assert_allclose(model.info.size, SIZE, atol=1e-5)
    from_bytes = load_mesh(path.read_bytes(), units="mm", file_type=ext)
    assert from_bytes.content_hash == model.content_hash
    # without file_type the format is sniffed from the content
    assert load_mesh(path.read_bytes(), units="mm").source_format == ext


@pytest.mark.parametrize("ext", ["ply", "obj", "glb"])
def test_vertex_colours_survive(tmp_path, ext):
    box = _box(seed=3)
    box.export(tmp_path / f"box.{ext}")
    model = load_mesh(tmp_path / f"box.{ext}", units="mm")
    assert model.has_color
    assert model.mesh.visual.kind == "vertex"
    # match colours by vertex position (formats may reorder vertices)
    want = {tuple(np.round(v, 4)): tuple(c) for v, c in zip(box.vertices, box.visual.vertex_colors)}
    got = {tuple(np.round(v, 4)): tuple(c) for v, c in zip(model.vertices, model.mesh.visual.vertex_colors)}
    assert got == want


def test_uncoloured_mesh_has_no_colour(tmp_path):
    _box(colored=False).export(tmp_path / "plain.ply")
    assert not load_mesh(tmp_path / "plain.ply", units="mm").has_color


def _textured_ply_text(box: trimesh.Trimesh, uv: np.ndarray, texture_name: str) -> str:
    lines = [
        "ply",
        "format ascii 1.0",
        f"comment TextureFile {texture_name}",
        f"element vertex {len(box.vertices)}",
        "property float x",
        "property float y",
        "property float z",
        "property float texture_u",
        "property float texture_v",
        f"element face {len(box.faces)}",
        "property list uchar int vertex_indices",
        "end_header",
    ]
    lines += [f"{x} {y} {z} {u} {v}" for (x, y, z), (u, v) in zip(box.vertices, uv)]
    lines += [f"3 {a} {b} {c}" for a, b, c in box.faces]
    return "\n".join(lines) + "\n"


def test_textured_ply_with_texture_file_beside_it(tmp_path):
    box = _box(colored=False)
    rng = np.random.default_rng(1)
    uv = rng.random((len(box.vertices), 2))
    Image.fromarray(rng.integers(0, 256, (8, 8, 3), dtype=np.uint8)).save(tmp_path / "tex.png")
    (tmp_path / "tex.ply").write_text(_textured_ply_text(box, uv, "tex.png"))
    model = load_mesh(tmp_path / "tex.ply", units="mm")
    assert model.mesh.visual.kind == "texture"
    assert model.has_color
    assert model.mesh.visual.material.image.size == (8, 8)
    assert model.warnings == ()


def test_textured_ply_with_missing_texture_still_loads(tmp_path):
    box = _box(colored=False)
    uv = np.random.default_rng(1).random((len(box.vertices), 2))
    (tmp_path / "tex.ply").write_text(_textured_ply_text(box, uv, "missing.png"))
    model = load_mesh(tmp_path / "tex.ply", units="mm")
    assert not model.has_color
    assert any("texture" in w for w in model.warnings)
    np.testing.assert_allclose(model.info.size, SIZE, atol=1e-5)


def test_textured_obj_with_mtl_and_image(tmp_path):
    box = _box(colored=False)
    rng = np.random.default_rng(2)
    image = Image.fromarray(rng.integers(0, 256, (16, 16, 3), dtype=np.uint8))
    box.visual = trimesh.visual.TextureVisuals(uv=rng.random((len(box.vertices), 2)), image=image)
    box.export(tmp_path / "t.obj")  # writes the .mtl and the image beside it
    model = load_mesh(tmp_path / "t.obj", units="mm")
    assert model.mesh.visual.kind == "texture"
    assert model.has_color
    np.testing.assert_allclose(model.info.min, SHIFT - SIZE / 2, atol=1e-6)


def test_scene_with_several_geometries_is_concatenated_with_colours(tmp_path):
    a = _box(seed=4)
    b = trimesh.creation.box((4.0, 4.0, 4.0))
    b.visual.face_colors = [0, 255, 0, 255]
    scene = trimesh.Scene()
    scene.add_geometry(a, node_name="a")
    scene.add_geometry(b, node_name="b", transform=trimesh.transformations.translation_matrix((50.0, 0.0, 0.0)))
    scene.export(tmp_path / "scene.glb")
    model = load_mesh(tmp_path / "scene.glb", units="mm")
    assert model.num_faces == 24
    assert model.has_color
    lo = np.minimum(SHIFT - SIZE / 2, [48.0, -2.0, -2.0])
    hi = np.maximum(SHIFT + SIZE / 2, [52.0, 2.0, 2.0])
    np.testing.assert_allclose(model.info.min, lo, atol=1e-5)
    np.testing.assert_allclose(model.info.size, hi - lo, atol=1e-5)
    green = np.all(model.mesh.visual.vertex_colors == [0, 255, 0, 255], axis=1)
    assert np.all(model.vertices[green][:, 0] > 40.0) and green.sum() > 0


def test_step_box_loads_in_mm_welded(step_box_path):
    model = load_mesh(step_box_path)
    assert model.source_format == "step"
    assert model.units == "m" and not model.units_inferred
    np.testing.assert_allclose(model.info.min, [-5.0, 0.0, 2.0], atol=1e-4)
    np.testing.assert_allclose(model.info.size, [30.0, 20.0, 10.0], atol=1e-4)
    assert len(model.vertices) == 8  # welded: cascadio splits vertices per B-rep face
    assert model.mesh.is_watertight
    assert model.info.diameter == pytest.approx(np.sqrt(30.0**2 + 20.0**2 + 10.0**2), abs=1e-4)


@pytest.mark.parametrize("unit, scale", [("mm", 1.0), ("cm", 0.1), ("m", 0.001)])
def test_step_units_in_file_are_honoured(make_step_box, unit, scale):
    lo, size = np.array([1.0, -2.0, 3.0]), np.array([12.0, 8.0, 6.0])
    text = make_step_box(lo * scale, size * scale, unit=unit)
    for units_arg in ("auto", "mm"):  # a declared unit does not apply to STEP
        model = load_mesh(text.encode(), units_arg, file_type=".STP")
        np.testing.assert_allclose(model.info.min, lo, atol=1e-4)
        np.testing.assert_allclose(model.info.size, size, atol=1e-4)
    assert "ignored" in model.units_reason


def test_unknown_format():
    with pytest.raises(UnknownFormatError) as e:
        load_mesh(b"whatever", file_type="fbx")
    assert e.value.code == "unknown_format"
    with pytest.raises(UnknownFormatError):
        load_mesh(b"\x00\x01\x02 not a mesh")  # bytes, no file_type, not sniffable
    with pytest.raises(UnknownFormatError):
        resolve_format("/tmp/no_extension", None)


def test_file_type_normalisation():
    assert normalize_file_type(".STP") == "step"
    assert normalize_file_type("part.Step") == "step"
    assert normalize_file_type("GLB") == "glb"
    assert sniff_format(b"ISO-10303-21;\nHEADER;") == "step"
    assert sniff_format(b"ply\nformat ascii 1.0\n") == "ply"


def test_gltf_with_external_buffer(tmp_path):
    files = trimesh.Scene([_box(seed=5)]).export(file_type="gltf")  # {name: bytes}
    for name, data in files.items():
        (tmp_path / name).write_bytes(data)
    model = load_mesh(tmp_path / "model.gltf", units="mm")
    assert model.source_format == "gltf" and model.has_color
    np.testing.assert_allclose(model.info.min, SHIFT - SIZE / 2, atol=1e-5)


def test_scene_graph_transforms_are_applied_not_undone(tmp_path):
    """A node rotation in a GLB is applied to the geometry; nothing is recentred afterwards."""
    scene = trimesh.Scene()
    R = trimesh.transformations.rotation_matrix(np.pi / 2, [0.0, 0.0, 1.0])
    R[:3, 3] = (100.0, 0.0, 0.0)
    scene.add_geometry(_box(colored=False), node_name="a", transform=R)
    scene.export(tmp_path / "rot.glb")
    model = load_mesh(tmp_path / "rot.glb", units="mm")
    expected = _box(colored=False)
    expected.apply_transform(R)
    np.testing.assert_allclose(model.info.min, expected.bounds[0], atol=1e-5)
    np.testing.assert_allclose(model.info.size, [20.0, 30.0, 10.0], atol=1e-5)
