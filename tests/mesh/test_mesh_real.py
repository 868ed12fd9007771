"""Real CAD meshes from /work/shared/data/real (skipped where missing)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from zeropose.mesh import load_mesh


@pytest.mark.parametrize(
    "parts",
    [
        ("meshes", "ycbv", "obj_000001.ply"),
        ("meshes", "ycbv", "obj_000002.ply"),
        ("meshes", "hope", "hope_000002.ply"),
        ("tyol-scene19-frame10", "models", "obj_000019.ply"),
    ],
)
def test_real_meshes_load_in_mm(real, parts):
    path = real(*parts)
    model = load_mesh(path)
    assert model.units == "mm" and model.units_inferred
    assert 50.0 < model.info.diameter < 400.0
    assert model.num_faces > 1000
    assert np.all(np.isfinite(model.vertices))


def test_tyol_diameter_matches_models_info(real):
    path = real("tyol-scene19-frame10", "models", "obj_000019.ply")
    bop = json.loads((path.parent / "models_info.json").read_text())["19"]
    model = load_mesh(path, "mm")
    assert model.info.diameter == pytest.approx(bop["diameter"], rel=0.01)
    for i, axis in enumerate("xyz"):
        assert model.info.min[i] == pytest.approx(bop[f"min_{axis}"], abs=1e-3)
        assert model.info.size[i] == pytest.approx(bop[f"size_{axis}"], abs=1e-3)
    assert model.has_color and model.mesh.visual.kind == "vertex"


def test_hope_texture_is_kept(real):
    model = load_mesh(real("meshes", "hope", "hope_000002.ply"))
    assert model.mesh.visual.kind == "texture" and model.has_color
    assert model.mesh.visual.material.image.size == (2048, 2048)


def test_ycbv_ply_with_missing_texture_loads_without_colour(real):
    model = load_mesh(real("meshes", "ycbv", "obj_000001.ply"))
    assert not model.has_color
    assert any("obj_000001.png" in w for w in model.warnings)


def test_sugar_box_in_metres(real):
    path = real("ycbv-frames-no-gt", "sugar_box", "mesh.obj")
    declared = load_mesh(path, "m")
    inferred = load_mesh(path, "auto")
    assert declared.info.diameter == pytest.approx(197.0, abs=2.0)
    assert inferred.units == "m" and inferred.units_inferred
    assert inferred.info.diameter == declared.info.diameter
    assert inferred.content_hash == declared.content_hash
    assert any("texture" in w for w in declared.warnings)  # its image is not shipped
