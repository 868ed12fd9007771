"""CadModel: deterministic surface sampling, content hash, the CAD frame is kept."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from zeropose.mesh import CadModel, load_mesh

SIZE = np.array([30.0, 20.0, 10.0])


@pytest.fixture
def box_model() -> CadModel:
    box = trimesh.creation.box(SIZE)
    box.apply_translation((50.0, 60.0, 70.0))
    return load_mesh(box.export(file_type="ply"), "mm", file_type="ply")


def test_sample_surface_is_deterministic_and_float32(box_model):
    a = box_model.sample_surface(500, seed=3)
    b = box_model.sample_surface(500, seed=3)
    c = box_model.sample_surface(500, seed=4)
    assert a.shape == (500, 3) and a.dtype == np.float32
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert box_model.sample_surface(0).shape == (0, 3)
    with pytest.raises(ValueError):
        box_model.sample_surface(-1)


def test_samples_lie_on_the_surface_uniformly(box_model):
    p = box_model.sample_surface(20000, seed=0).astype(np.float64)
    lo, hi = box_model.info.min, box_model.info.max
    # every point is on one of the six faces
    on_face = np.isclose(p, lo, atol=1e-4) | np.isclose(p, hi, atol=1e-4)
    assert np.all(on_face.any(axis=1))
    assert np.all((p >= lo - 1e-4) & (p <= hi + 1e-4))
    # area-weighted: the fraction on the two x-faces is their share of the area
    ax = 2 * SIZE[1] * SIZE[2] / (2 * (SIZE[0] * SIZE[1] + SIZE[1] * SIZE[2] + SIZE[0] * SIZE[2]))
    frac = np.mean(on_face[:, 0])
    assert abs(frac - ax) < 4 * np.sqrt(ax * (1 - ax) / len(p))


def test_frame_is_not_recentred(box_model):
    np.testing.assert_allclose(box_model.info.center, (50.0, 60.0, 70.0), atol=1e-5)


def test_content_hash_is_geometry_only(box_model):
    box = trimesh.creation.box(SIZE)
    box.apply_translation((50.0, 60.0, 70.0))
    box.visual.vertex_colors = [255, 0, 0, 255]
    colored = load_mesh(box.export(file_type="ply"), "mm", file_type="ply")
    assert colored.content_hash == box_model.content_hash
    box.apply_translation((0.001, 0.0, 0.0))
    moved = load_mesh(box.export(file_type="ply"), "mm", file_type="ply")
    assert moved.content_hash != box_model.content_hash
    assert len(box_model.content_hash) == 64


def test_model_fields(box_model):
    assert box_model.num_faces == len(box_model.faces) == 12
    assert box_model.vertices.dtype == np.float64
    assert box_model.units == "mm" and box_model.source_format == "ply"
    assert box_model.warnings == ()


def test_without_colour_keeps_the_geometry_and_greys_the_mesh():
    from zeropose.mesh.visuals import has_color

    box = trimesh.creation.box(SIZE)
    box.visual.vertex_colors = np.random.default_rng(0).integers(0, 255, (len(box.vertices), 4), dtype=np.uint8)
    model = load_mesh(box.export(file_type="ply"), "mm", file_type="ply")
    assert model.has_color
    grey = model.without_colour()
    assert not grey.has_color and not has_color(grey.mesh)
    np.testing.assert_array_equal(grey.vertices, model.vertices)
    np.testing.assert_array_equal(grey.faces, model.faces)
    assert grey.content_hash == model.content_hash and grey.info == model.info
    assert any("colours removed" in w for w in grey.warnings)
    assert model.has_color and has_color(model.mesh)  # the original is left as it was
