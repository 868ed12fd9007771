import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from zeropose.geometry import (
    Intrinsics,
    apply_transform,
    backproject,
    invert_transform,
    look_at,
    make_transform,
    project,
    random_rotation,
    rotation_angle_deg,
)


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_invert_round_trip(seed):
    rng = np.random.default_rng(seed)
    T = make_transform(random_rotation(rng), rng.normal(size=3) * 100)
    assert np.allclose(invert_transform(T) @ T, np.eye(4), atol=1e-9)
    pts = rng.normal(size=(20, 3)) * 50
    back = apply_transform(invert_transform(T), apply_transform(T, pts))
    assert np.allclose(back, pts, atol=1e-9)


def test_random_rotation_is_proper(rng):
    for _ in range(20):
        R = random_rotation(rng)
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.isclose(np.linalg.det(R), 1.0)


def test_rotation_angle_known():
    c, s = np.cos(np.radians(30)), np.sin(np.radians(30))
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    assert rotation_angle_deg(np.eye(3), Rz) == pytest.approx(30.0)


def test_project_backproject_round_trip(rng):
    K = Intrinsics(600, 610, 320, 240, 640, 480).K
    depth = np.zeros((480, 640), np.float32)
    v, u = rng.integers(0, 480, 50), rng.integers(0, 640, 50)
    depth[v, u] = rng.uniform(300, 1500, 50)
    pts = backproject(depth, K)
    uv = project(pts.astype(np.float64), K)
    vv, uu = np.nonzero(depth)
    assert np.allclose(uv, np.stack([uu, vv], 1), atol=1e-3)
    assert np.allclose(pts[:, 2], depth[vv, uu])


def test_look_at_points_optical_axis_at_target():
    eye, target = np.array([300.0, -200.0, 400.0]), np.array([10.0, 20.0, -5.0])
    T = look_at(eye, target)
    p = apply_transform(T, target[None])[0]
    assert np.allclose(p[:2], 0, atol=1e-9) and p[2] == pytest.approx(np.linalg.norm(eye - target))
    assert np.isclose(np.linalg.det(T[:3, :3]), 1.0)
    # image "down" (+y) is against world up (+z)
    assert (T[:3, :3].T @ np.array([0, 1.0, 0]))[2] < 0


@pytest.mark.parametrize(
    "kw",
    [dict(fx=0, fy=1, cx=0, cy=0, width=1, height=1), dict(fx=1, fy=-2, cx=0, cy=0, width=1, height=1),
     dict(fx=np.nan, fy=1, cx=0, cy=0, width=1, height=1), dict(fx=1, fy=1, cx=0, cy=0, width=0, height=1)],
)
def test_bad_intrinsics(kw):
    with pytest.raises(ValueError):
        Intrinsics(**kw)


def test_shape_errors_name_the_shape():
    with pytest.raises(ValueError, match=r"\(3, 4\)"):
        make_transform(np.zeros((3, 4)), np.zeros(3))
    with pytest.raises(ValueError, match="points_a"):
        apply_transform(np.eye(4), np.zeros((5, 2)))


@pytest.mark.parametrize("seed", range(5))
def test_backproject_mask_reads_only_the_box_same_points(seed):
    # the masked path reads the mask's bounding box only; it must give exactly the points
    # (same values, same row-major order) of masking the whole frame
    rng = np.random.default_rng(seed)
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    depth = rng.uniform(300, 900, (48, 64)).astype(np.float32)
    depth[rng.random(depth.shape) < 0.2] = 0.0
    depth[0, 0] = np.nan
    mask = np.zeros(depth.shape, bool)
    y0, x0 = rng.integers(0, 40), rng.integers(0, 50)
    mask[y0 : y0 + rng.integers(1, 9), x0 : x0 + rng.integers(1, 14)] = True
    mask[rng.integers(0, 48), rng.integers(0, 64)] = True  # a stray pixel widens the box
    v, u = np.nonzero(mask & np.isfinite(depth) & (depth > 0))
    z = depth[v, u].astype(np.float64)
    want = np.stack([(u - 320) * z / 500.0, (v - 240) * z / 500.0, z], axis=1).astype(np.float32)
    np.testing.assert_array_equal(backproject(depth, K, mask), want)
    assert backproject(depth, K, np.zeros(depth.shape, bool)).shape == (0, 3)
