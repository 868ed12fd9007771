"""Unit tests of the building blocks: RANSAC, distance field, density filter, ICP, voxel grid."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from zeropose.geometry import random_rotation
from zeropose.registration.density import density_inliers
from zeropose.registration.distance_field import DistanceField
from zeropose.registration.icp import icp
from zeropose.registration.pointcloud import estimate_normals, voxel_downsample
from zeropose.registration.ransac import match_features, ransac_rigid


def test_ransac_recovers_transform_with_70_percent_outliers():
    rng = np.random.default_rng(0)
    R = random_rotation(rng)
    t = rng.normal(size=3)
    src = rng.uniform(-1, 1, size=(200, 3))
    dst = src @ R.T + t + rng.normal(scale=0.005, size=src.shape)
    bad = rng.choice(200, 140, replace=False)
    dst[bad] = rng.uniform(-2, 2, size=(140, 3))
    res = ransac_rigid(src, dst, threshold=0.05, max_iterations=2000, seed=1)
    assert res is not None
    np.testing.assert_allclose(res.dst_from_src[:3, :3], R, atol=0.02)
    np.testing.assert_allclose(res.dst_from_src[:3, 3], t, atol=0.02)
    good = np.ones(200, bool)
    good[bad] = False
    assert res.inliers[good].mean() > 0.95
    again = ransac_rigid(src, dst, threshold=0.05, max_iterations=2000, seed=1)
    np.testing.assert_array_equal(again.dst_from_src, res.dst_from_src)


def test_ransac_degenerate_inputs():
    assert ransac_rigid(np.zeros((2, 3)), np.zeros((2, 3)), 0.1) is None
    assert ransac_rigid(np.zeros((10, 3)), np.zeros((10, 3)), 0.1) is None  # nothing compatible


def test_match_features_finds_identity():
    f = np.random.default_rng(2).random((50, 33)).astype(np.float32)
    pairs = match_features(f, f)
    np.testing.assert_array_equal(pairs, np.stack([np.arange(50)] * 2, axis=1))


def test_distance_field_close_to_exact():
    rng = np.random.default_rng(3)
    pts = rng.uniform(0, 1, size=(400, 3))
    f = DistanceField(pts, cell=0.05, margin=0.2)
    q = rng.uniform(-0.1, 1.1, size=(2000, 3))
    exact, _ = cKDTree(pts).query(q)
    approx = f.query(q)
    assert np.all(np.abs(approx - exact) <= 2 * np.sqrt(3) * 0.05 + 1e-6)
    np.testing.assert_array_equal(f.query_coords(q[:, 0], q[:, 1], q[:, 2]), approx)
    assert np.isinf(f.query(np.array([[5.0, 5.0, 5.0], [-5.0, 0.5, 0.5]]))).all()


def test_density_filter_drops_isolated_points():
    rng = np.random.default_rng(4)
    plane = np.stack([rng.uniform(0, 1, 3000), rng.uniform(0, 1, 3000), np.zeros(3000)], 1)
    iso = rng.uniform(-3, 3, size=(100, 3)) + np.array([0, 0, 4.0])
    m = density_inliers(np.concatenate([plane, iso]), radius=0.05)
    assert m[:3000].mean() > 0.99 and not m[3000:].any()


@pytest.mark.parametrize("plane", [True, False])
def test_icp_recovers_small_motion(plane):
    rng = np.random.default_rng(5)
    # a curved non-symmetric surface patch
    u, v = rng.uniform(-1, 1, (2, 3000))
    tgt = np.stack([u, v, 0.3 * u**2 - 0.2 * v**3 + 0.1 * u * v], 1)
    normals = estimate_normals(tgt, 0.15, 30)
    a = np.radians(3.0)
    R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    src = (tgt[::3] - np.array([0.02, -0.01, 0.01])) @ R.T  # source = moved subset
    res = icp(src, tgt, np.eye(4), [0.2] * 40, target_normals=normals if plane else None)
    moved = src @ res.target_from_source[:3, :3].T + res.target_from_source[:3, 3]
    np.testing.assert_allclose(moved, tgt[::3], atol=2e-3)


def test_voxel_downsample_averages_per_voxel():
    pts = np.array([[0.1, 0.1, 0.1], [0.3, 0.3, 0.3], [1.5, 0.2, 0.2]])
    out = voxel_downsample(pts, 1.0)
    np.testing.assert_allclose(out, [[0.2, 0.2, 0.2], [1.5, 0.2, 0.2]])


def test_normals_are_plane_normals_and_isolated_points_get_the_cloud_plane():
    rng = np.random.default_rng(3)
    plane = np.c_[rng.uniform(-1, 1, (400, 2)), np.zeros(400)]
    R = random_rotation(rng)
    pts = plane @ R.T
    lone = np.array([[5.0, 5.0, 5.0]]) @ R.T  # no neighbour within the radius
    n = estimate_normals(np.vstack([pts, lone]), 0.2, 30)
    assert n.shape == (401, 3) and np.allclose(np.linalg.norm(n, axis=1), 1.0)
    expected = R[:, 2]
    assert np.all(np.abs(n[:400] @ expected) > 0.999)
    # the isolated point takes the normal of the whole cloud's best-fit plane, not a default
    c = np.vstack([pts, lone]) - np.vstack([pts, lone]).mean(axis=0)
    plane_normal = np.linalg.eigh(c.T @ c)[1][:, 0]
    assert abs(float(n[400] @ plane_normal)) > 0.999


def test_ransac_first_pick_draws_are_generator_choice_draws():
    # ransac_rigid draws its first matches from a cdf made once per call instead of calling
    # Generator.choice(C, p=...) per batch; the draws must be the same ones (seeded results of
    # earlier versions stay reproducible)
    p = np.random.default_rng(0).random(97)
    p /= p.sum()
    cdf = p.cumsum()
    cdf /= cdf[-1]
    a, b = np.random.default_rng(5), np.random.default_rng(5)
    for size in (1, 64, 512):
        np.testing.assert_array_equal(cdf.searchsorted(a.random(size), side="right"), b.choice(97, size=size, p=p))
