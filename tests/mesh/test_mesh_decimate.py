"""Decimation: face budget met, shape and colours kept, frame unchanged."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from PIL import Image

from zeropose.mesh import TooManyFacesError, load_mesh


def _colored_sphere(tmp_path):
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=40.0)  # 5120 faces
    sphere.apply_translation((100.0, 0.0, -20.0))
    # colour by height: red on top, blue below
    top = sphere.vertices[:, 2] > -20.0
    colors = np.where(top[:, None], [255, 0, 0, 255], [0, 0, 255, 255]).astype(np.uint8)
    sphere.visual.vertex_colors = colors
    path = tmp_path / "sphere.ply"
    sphere.export(path)
    return sphere, path


def test_too_many_faces_without_decimate(tmp_path):
    _, path = _colored_sphere(tmp_path)
    with pytest.raises(TooManyFacesError):
        load_mesh(path, "mm", max_faces=1000)


@pytest.mark.parametrize("kwargs, budget", [({"max_faces": 1000}, 1000), ({"target_faces": 300}, 300)])
def test_decimate_meets_budget_and_keeps_shape_and_colour(tmp_path, kwargs, budget):
    sphere, path = _colored_sphere(tmp_path)
    model = load_mesh(path, "mm", decimate=True, **kwargs)
    assert model.num_faces <= budget
    assert model.num_faces >= budget * 0.9
    assert model.num_faces_original == 5120
    assert any("decimated" in w for w in model.warnings)
    # frame and size kept: the sphere stays where it was
    np.testing.assert_allclose(model.info.center, (100.0, 0.0, -20.0), atol=1.0)
    assert model.info.diameter == pytest.approx(80.0, rel=0.02)
    assert model.has_color
    colors = np.asarray(model.mesh.visual.vertex_colors)
    v = model.vertices
    far_top, far_bottom = v[:, 2] > -10.0, v[:, 2] < -30.0
    assert np.all(colors[far_top, 0] > 200) and np.all(colors[far_top, 2] < 55)
    assert np.all(colors[far_bottom, 2] > 200) and np.all(colors[far_bottom, 0] < 55)


def test_decimate_is_noop_under_budget(tmp_path):
    _, path = _colored_sphere(tmp_path)
    a = load_mesh(path, "mm", decimate=True)
    b = load_mesh(path, "mm")
    assert a.num_faces == 5120 and a.content_hash == b.content_hash


def test_decimate_bakes_texture_into_vertex_colours(tmp_path):
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=40.0)
    rng = np.random.default_rng(0)
    image = Image.fromarray(np.full((4, 4, 3), (10, 200, 30), dtype=np.uint8))
    image.putpixel((0, 0), (0, 0, 0))
    sphere.visual = trimesh.visual.TextureVisuals(uv=rng.uniform(0.3, 0.7, (len(sphere.vertices), 2)), image=image)
    sphere.export(tmp_path / "tex.obj")
    model = load_mesh(tmp_path / "tex.obj", "mm", decimate=True, max_faces=500)
    assert model.num_faces <= 500
    assert model.mesh.visual.kind == "vertex"
    # uv in the image's middle pixels sample the green colour
    np.testing.assert_array_equal(np.median(model.mesh.visual.vertex_colors[:, :3], axis=0), [10, 200, 30])
