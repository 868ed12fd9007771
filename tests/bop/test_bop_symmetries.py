import numpy as np
import pytest

from zeropose.bop.symmetries import axis_angle_matrix, symmetry_transforms

from bop_test_helpers import rot_z


def _is_rigid(T):
    R = T[:3, :3]
    return np.allclose(R @ R.T, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(R), 1.0) and np.allclose(T[3], [0, 0, 0, 1])


def test_no_symmetry_is_identity_only():
    syms = symmetry_transforms({"diameter": 10.0})
    assert len(syms) == 1
    assert np.array_equal(syms[0], np.eye(4))


def test_discrete_symmetries_listed_after_identity():
    flip = np.eye(4)
    flip[:3, :3] = rot_z(180)
    flip[:3, 3] = [0.0, 0.0, 4.0]
    syms = symmetry_transforms({"symmetries_discrete": [flip.reshape(-1).tolist()]})
    assert len(syms) == 2
    assert np.array_equal(syms[0], np.eye(4))
    assert np.allclose(syms[1], flip)


def test_continuous_symmetry_steps_about_axis_through_offset():
    axis = np.array([0.0, 1.0, 1.0]) / np.sqrt(2)
    offset = np.array([5.0, -2.0, 3.0])
    syms = symmetry_transforms({"symmetries_continuous": [{"axis": axis.tolist(), "offset": offset.tolist()}]}, 0.01)
    n = int(np.ceil(np.pi / 0.01))
    assert len(syms) == n == 315
    assert np.allclose(syms[0], np.eye(4))
    for T in syms:
        assert _is_rigid(T)
        assert np.allclose(T[:3, :3] @ axis, axis)  # the axis is fixed
        assert np.allclose(T[:3, :3] @ offset + T[:3, 3], offset)  # so is the offset point
    # consecutive steps differ by 2*pi/n about the axis
    ang = np.arccos(np.clip((np.trace(syms[1][:3, :3]) - 1) / 2, -1, 1))
    assert np.isclose(ang, 2 * np.pi / n)


def test_continuous_step_bound_in_diameter_units():
    # The farthest point from the axis (radius = diameter / 2) moves at most step * diameter.
    step = 0.05
    syms = symmetry_transforms({"symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]}, step)
    diameter = 2.0
    p = np.array([1.0, 0.0, 0.0])
    moves = [np.linalg.norm(syms[k + 1][:3, :3] @ p - syms[k][:3, :3] @ p) for k in range(len(syms) - 1)]
    assert max(moves) <= step * diameter + 1e-12


def test_discrete_and_continuous_combine():
    flip = np.eye(4)
    flip[:3, :3] = np.diag([1.0, -1.0, -1.0])  # 180 deg about x
    info = {
        "symmetries_discrete": [flip.reshape(-1).tolist()],
        "symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}],
    }
    syms = symmetry_transforms(info, 0.1)
    n = int(np.ceil(np.pi / 0.1))
    assert len(syms) == 2 * n
    assert any(np.allclose(T, np.eye(4)) for T in syms)
    assert any(np.allclose(T, flip) for T in syms)
    assert all(_is_rigid(T) for T in syms)


def test_axis_angle_matches_rot_z():
    assert np.allclose(axis_angle_matrix(np.array([0, 0, 2.0]), np.radians(33)), rot_z(33))


def test_bad_inputs():
    with pytest.raises(ValueError):
        symmetry_transforms({}, 0.0)
    with pytest.raises(ValueError, match="16 values"):
        symmetry_transforms({"symmetries_discrete": [[1, 0, 0]]})
    with pytest.raises(ValueError):
        symmetry_transforms({"symmetries_continuous": [{"axis": [0, 0, 0], "offset": [0, 0, 0]}]})
