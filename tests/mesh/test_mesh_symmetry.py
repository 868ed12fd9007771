"""Symmetry detection: continuous axes of bodies of revolution, discrete rotations of boxes."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from zeropose.mesh import detect_symmetries, load_mesh


def _maps_vertices_onto_themselves(mesh: trimesh.Trimesh, T: np.ndarray, tol: float) -> bool:
    moved = mesh.vertices @ T[:3, :3].T + T[:3, 3]
    d, _ = cKDTree(mesh.vertices).query(moved)
    return bool(d.max() <= tol)


def _is_rotation(T: np.ndarray) -> bool:
    R = T[:3, :3]
    return np.allclose(R @ R.T, np.eye(3), atol=1e-9) and np.isclose(np.linalg.det(R), 1.0)


@pytest.mark.parametrize(
    "size, expected",
    [((30.0, 20.0, 10.0), 3), ((20.0, 20.0, 50.0), 7), ((20.0, 20.0, 20.0), 23)],
    ids=["box D2", "square prism D4", "cube O"],
)
def test_box_like_discrete_groups(size, expected):
    box = trimesh.creation.box(size)
    box.apply_translation((4.0, -7.0, 2.5))  # axes through the centre, not the origin
    discrete, continuous = detect_symmetries(box)
    assert continuous == ()
    assert len(discrete) == expected  # group order minus the identity
    for T in discrete:
        assert T.shape == (4, 4) and _is_rotation(T)
        assert not np.allclose(T, np.eye(4))
        assert _maps_vertices_onto_themselves(box, T, 1e-6)


def test_hexagonal_prism_is_d6():
    prism = trimesh.creation.cylinder(radius=20.0, height=10.0, sections=6)
    discrete, continuous = detect_symmetries(prism)
    assert continuous == () and len(discrete) == 11
    for T in discrete:
        assert _maps_vertices_onto_themselves(prism, T, 1e-6)


def test_cylinder_has_continuous_axis_and_one_flip():
    cyl = trimesh.creation.cylinder(radius=20.0, height=50.0, sections=64)
    cyl.apply_translation((10.0, 5.0, -3.0))
    discrete, continuous = detect_symmetries(cyl)
    assert len(continuous) == 1
    np.testing.assert_allclose(continuous[0]["axis"], [0.0, 0.0, 1.0], atol=1e-9)
    # offset is a point on the axis
    off = continuous[0]["offset"]
    np.testing.assert_allclose(off[:2], [10.0, 5.0], atol=1e-6)
    assert len(discrete) == 1
    R = discrete[0][:3, :3]
    assert np.isclose(np.trace(R), -1.0)  # a 180-degree rotation
    assert abs(R[2, 2] + 1.0) < 1e-9  # flips the cylinder axis
    assert _maps_vertices_onto_themselves(cyl, discrete[0], 1e-6)


def test_cone_has_continuous_axis_but_no_flip():
    cone = trimesh.creation.cone(radius=20.0, height=50.0, sections=64)
    discrete, continuous = detect_symmetries(cone)
    assert len(continuous) == 1 and discrete == ()
    np.testing.assert_allclose(continuous[0]["axis"], [0.0, 0.0, 1.0], atol=1e-9)


def test_tilted_cylinder_axis_is_found():
    """Equivariance: rotating the part rotates the detected axis with it."""
    cyl = trimesh.creation.cylinder(radius=15.0, height=60.0, sections=64)
    R = Rotation.from_rotvec([0.4, -0.9, 0.2]).as_matrix()
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = (30.0, 0.0, -10.0)
    cyl.apply_transform(T)
    _, continuous = detect_symmetries(cyl)
    assert len(continuous) == 1
    axis = continuous[0]["axis"]
    assert abs(float(axis @ R[:, 2])) == pytest.approx(1.0, abs=1e-6)
    # the offset lies on the true axis through (30, 0, -10)
    d = continuous[0]["offset"] - np.array([30.0, 0.0, -10.0])
    assert np.linalg.norm(d - (d @ R[:, 2]) * R[:, 2]) < 1e-6


def test_sphere_reports_the_three_coordinate_axes():
    _, continuous = detect_symmetries(trimesh.creation.icosphere(subdivisions=3, radius=30.0))
    axes = np.array([c["axis"] for c in continuous])
    np.testing.assert_allclose(axes, np.eye(3), atol=1e-12)


def test_asymmetric_part_has_none():
    body = trimesh.creation.box((30.0, 20.0, 10.0))
    bump = trimesh.creation.box((5.0, 5.0, 5.0))
    bump.apply_translation((12.0, 7.0, 6.0))
    assert detect_symmetries(trimesh.util.concatenate([body, bump])) == ((), ())


def test_load_mesh_hook_fills_info(tmp_path):
    cyl = trimesh.creation.cylinder(radius=20.0, height=50.0, sections=64)
    cyl.export(tmp_path / "cyl.ply")
    plain = load_mesh(tmp_path / "cyl.ply", "mm")
    assert plain.info.symmetries_continuous == () and plain.info.symmetries_discrete == ()
    assert "symmetries_continuous" not in plain.info.to_bop()
    model = load_mesh(tmp_path / "cyl.ply", "mm", detect_symmetry=True)
    bop = model.info.to_bop()
    assert bop["symmetries_continuous"][0]["axis"] == pytest.approx([0.0, 0.0, 1.0], abs=1e-9)
    assert len(bop["symmetries_discrete"]) == 1 and len(bop["symmetries_discrete"][0]) == 16


def test_detection_is_deterministic():
    box = trimesh.creation.box((30.0, 20.0, 10.0))
    a, _ = detect_symmetries(box)
    b, _ = detect_symmetries(box.copy())
    assert all(np.array_equal(x, y) for x, y in zip(a, b)) and len(a) == len(b)
