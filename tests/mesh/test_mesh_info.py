"""ModelInfo: exact diameter, r_O about the bbox centre, BOP export."""

from __future__ import annotations

import json
from dataclasses import FrozenInstanceError

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.distance import pdist
from scipy.spatial.transform import Rotation

from zeropose.mesh import ModelInfo, compute_model_info, load_mesh, write_models_info
from zeropose.mesh.diameter import max_pairwise_distance

BOP_KEYS = {"diameter", "min_x", "min_y", "min_z", "size_x", "size_y", "size_z"}


@pytest.mark.parametrize("side", [1.0, 7.5, 120.0])
def test_cube_diameter_is_sqrt3_side(side):
    model = load_mesh(trimesh.creation.box((side,) * 3).export(file_type="obj").encode(), "mm", file_type="obj")
    assert model.info.diameter == pytest.approx(np.sqrt(3.0) * side, rel=1e-12)
    assert model.info.radius == pytest.approx(np.sqrt(3.0) * side / 2, rel=1e-12)


def test_sphere_radius_and_offset_centre():
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=25.0)
    sphere.apply_translation((100.0, -40.0, 7.0))
    info = compute_model_info(sphere.vertices)
    np.testing.assert_allclose(info.center, (100.0, -40.0, 7.0), atol=1e-9)
    assert info.radius == pytest.approx(25.0, rel=1e-12)  # icosphere vertices lie on the sphere
    assert info.diameter == pytest.approx(50.0, rel=1e-9)


@pytest.mark.parametrize("n, kind", [(50, "gauss"), (1500, "gauss"), (3000, "shell"), (6000, "box"), (6000, "shell")])
def test_diameter_matches_brute_force(n, kind):
    rng = np.random.default_rng(n)
    p = rng.normal(size=(n, 3)) * [30.0, 20.0, 10.0]
    if kind == "shell":
        p /= np.linalg.norm(p, axis=1, keepdims=True)
        p *= 1.0 + 0.01 * rng.normal(size=(n, 1))
    if kind == "box":
        p = rng.uniform(-1, 1, (n, 3))
        p[np.arange(n), rng.integers(0, 3, n)] = rng.choice([-1.0, 1.0], n)
    assert max_pairwise_distance(p) == pytest.approx(float(pdist(p).max()), rel=1e-12)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 300))
def test_diameter_property_random(seed, n):
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(n, 3)) * rng.uniform(0.1, 100.0, 3)
    expected = float(pdist(p).max()) if n > 1 else 0.0
    assert max_pairwise_distance(p) == pytest.approx(expected, rel=1e-12, abs=1e-12)


def test_diameter_is_rigid_invariant():
    rng = np.random.default_rng(7)
    p = rng.normal(size=(500, 3)) * [40.0, 5.0, 12.0]
    R = Rotation.random(random_state=3).as_matrix()
    q = p @ R.T + [300.0, -20.0, 5.0]
    assert max_pairwise_distance(q) == pytest.approx(max_pairwise_distance(p), rel=1e-12)


def test_info_bounds_properties():
    rng = np.random.default_rng(0)
    v = rng.normal(size=(400, 3)) * [30.0, 10.0, 3.0] + [5.0, 6.0, 7.0]
    info = compute_model_info(v)
    np.testing.assert_array_equal(info.min, v.min(0))
    np.testing.assert_allclose(info.max, v.max(0), rtol=1e-15)
    np.testing.assert_allclose(info.center, (v.min(0) + v.max(0)) / 2)
    # r_O encloses everything and is between half the diameter and half the bbox diagonal
    assert np.all(np.linalg.norm(v - info.center, axis=1) <= info.radius + 1e-12)
    assert info.diameter / 2 - 1e-9 <= info.radius <= np.linalg.norm(info.size) / 2 + 1e-9
    assert info.diameter <= np.linalg.norm(info.size) + 1e-9


def test_info_is_frozen_and_read_only():
    info = compute_model_info(np.eye(3))
    with pytest.raises(FrozenInstanceError):
        info.diameter = 3.0
    with pytest.raises(ValueError):
        info.center[0] = 1.0


def test_shape_errors_name_the_shape():
    with pytest.raises(ValueError, match=r"\(4, 2\)"):
        compute_model_info(np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        max_pairwise_distance(np.zeros(3))


def test_to_bop_keys_and_values():
    info = compute_model_info(trimesh.creation.box((30.0, 20.0, 10.0)).vertices)
    d = info.to_bop()
    assert set(d) == BOP_KEYS
    assert (d["min_x"], d["size_y"]) == (-15.0, 20.0)
    assert all(isinstance(x, float) for x in d.values())


def test_to_bop_symmetries_format():
    flip = np.diag([-1.0, -1.0, 1.0, 1.0])
    flip[0, 3] = 10.0
    info = compute_model_info(np.eye(3)).with_symmetries(
        discrete=(flip,), continuous=({"axis": [0.0, 0.0, 2.0], "offset": [1.0, 2.0, 0.0]},)
    )
    d = info.to_bop()
    assert set(d) == BOP_KEYS | {"symmetries_discrete", "symmetries_continuous"}
    assert d["symmetries_discrete"] == [list(flip.reshape(-1))]
    assert len(d["symmetries_discrete"][0]) == 16 and d["symmetries_discrete"][0][3] == 10.0  # row-major
    assert d["symmetries_continuous"] == [{"axis": [0.0, 0.0, 1.0], "offset": [1.0, 2.0, 0.0]}]
    json.dumps(d)


def test_write_models_info(tmp_path):
    infos = {
        2: compute_model_info(trimesh.creation.box((3.0, 2.0, 1.0)).vertices),
        10: compute_model_info(trimesh.creation.box((30.0, 20.0, 10.0)).vertices),
    }
    path = write_models_info(infos, tmp_path / "models" / "models_info.json")
    data = json.loads(path.read_text())
    assert list(data) == ["2", "10"]
    assert data["10"] == infos[10].to_bop()
    assert list(tmp_path.joinpath("models").iterdir()) == [path]  # no temp file left


def test_equality_is_by_value():
    v = np.random.default_rng(1).normal(size=(30, 3))
    assert compute_model_info(v) == compute_model_info(v.copy())
    assert compute_model_info(v) != compute_model_info(v * 2)
    assert isinstance(compute_model_info(v), ModelInfo)
