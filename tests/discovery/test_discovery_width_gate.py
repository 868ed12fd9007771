"""The silhouette-width gate: widths of 2D point sets, of proposals, of objects over views."""

import numpy as np
import pytest
import trimesh

from zeropose.discovery.gate import ProposalExtent, max_silhouette_width, min_width_2d, silhouette_width_mm
from zeropose.geometry.rotations import random_rotation


def _corners(a, b):
    return np.array([[0, 0], [a, 0], [a, b], [0, b]], dtype=np.float64)


@pytest.mark.parametrize("seed", range(5))
def test_width_of_a_rectangle_is_its_short_side_whatever_the_pose(seed):
    rng = np.random.default_rng(seed)
    a, b = rng.uniform(10, 200, size=2)
    th = rng.uniform(0, 2 * np.pi)
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    inside = rng.uniform(0, 1, size=(300, 2)) * [a, b]
    pts = np.concatenate([_corners(a, b), inside]) @ R.T + rng.uniform(-1e3, 1e3, size=2)
    assert min_width_2d(pts) == pytest.approx(min(a, b), rel=1e-9)
    assert min_width_2d(3.0 * pts) == pytest.approx(3.0 * min(a, b), rel=1e-9)  # scales with the set


def test_width_of_degenerate_sets_is_zero_and_shapes_are_checked():
    assert min_width_2d(np.zeros((2, 2))) == 0.0
    assert min_width_2d(np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [3.0, 3.0]])) == 0.0  # collinear
    with pytest.raises(ValueError, match=r"\(4, 3\)"):
        min_width_2d(np.zeros((4, 3)))
    with pytest.raises(ValueError, match="num_views"):
        max_silhouette_width(np.ones((10, 3)), num_views=0)


def test_a_fronto_parallel_patch_is_as_wide_as_its_short_side():
    rng = np.random.default_rng(0)
    patch = np.concatenate([rng.uniform(-0.5, 0.5, size=(2000, 2)) * [120.0, 40.0], np.full((2000, 1), 900.0)], axis=1)
    patch = np.concatenate([patch, [[-60, -20, 900], [60, -20, 900], [60, 20, 900], [-60, 20, 900]]])
    assert silhouette_width_mm(patch) == pytest.approx(40.0, rel=1e-6)


def test_widest_view_of_a_box_and_a_cylinder():
    box = trimesh.sample.sample_surface(trimesh.creation.box((60.0, 160.0, 210.0)), 4000, seed=0)[0]
    w = max_silhouette_width(box)
    # at least the middle side (looking along the short one), at most the middle-short diagonal
    assert 160.0 <= w <= np.hypot(160.0, 60.0) + 1e-6
    can = trimesh.sample.sample_surface(trimesh.creation.cylinder(radius=51.0, height=140.0), 4000, seed=0)[0]
    assert max_silhouette_width(can) == pytest.approx(102.0, rel=0.02)


@pytest.mark.parametrize("seed", range(6))
def test_any_part_of_an_object_seen_from_anywhere_fits_its_widest_view(seed):
    """Soundness of the gate: a subset of the surface, posed anywhere in front of the camera,
    is never wider than the object's widest view (up to the view sampling, < 2 %)."""
    rng = np.random.default_rng(seed)
    mesh = trimesh.creation.box(rng.uniform(20, 200, size=3))
    pts = trimesh.sample.sample_surface(mesh, 3000, seed=seed)[0]
    w = max_silhouette_width(pts)
    for _ in range(10):
        R = random_rotation(rng)
        cam = pts @ R.T + [rng.uniform(-200, 200), rng.uniform(-200, 200), rng.uniform(500, 1500)]
        part = cam[cam[:, 2] <= np.quantile(cam[:, 2], rng.uniform(0.3, 1.0))]  # the nearer part
        assert silhouette_width_mm(part) <= 1.02 * w


def test_proposal_extent_rejects_a_wide_patch_for_a_slim_object_only():
    rng = np.random.default_rng(1)
    face = np.concatenate([rng.uniform(-100, 100, size=(3000, 2)), rng.normal(800, 1.0, size=(3000, 1))], axis=1)
    ext = ProposalExtent(face)
    bottle = trimesh.sample.sample_surface(trimesh.creation.cylinder(radius=30.0, height=200.0), 3000, seed=0)[0]
    crate = trimesh.sample.sample_surface(trimesh.creation.box((220.0, 220.0, 150.0)), 3000, seed=0)[0]
    # the bottle's diameter (~209 mm) would hold the 200 mm face with the tolerance; its width does not
    assert ext.fits(float(np.hypot(60.0, 200.0)), 0.25)
    assert not ext.fits_width(max_silhouette_width(bottle), 0.25)
    assert ext.fits_width(max_silhouette_width(crate), 0.25)
    assert ProposalExtent(np.zeros((2, 3))).fits_width(1.0)  # nothing to judge
    with pytest.raises(ValueError, match="width_mm"):
        ext.fits_width(float("nan"))


@pytest.mark.parametrize("seed", range(6))
def test_fits_width_answers_as_the_exact_width(seed):
    """The bounding-box shortcut never changes an answer: for limits all around the width,
    ``fits_width`` equals ``silhouette_width_mm(core) <= limit``, fresh or judging many."""
    from zeropose.discovery.gate import trim_outliers

    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 3000))
    pts = rng.normal(size=(n, 3)) * rng.uniform(5, 80, 3) + np.array([0.0, 0.0, 800.0])
    pts = pts @ random_rotation(rng).T * [1.0, 1.0, 0.2] + [0.0, 0.0, 700.0]
    exact = silhouette_width_mm(trim_outliers(pts))
    pe = ProposalExtent(pts)
    limits = np.concatenate([np.linspace(0.2 * exact, 3.0 * exact, 29), [exact, np.nextafter(exact, 0.0)]])
    for limit in limits:
        assert ProposalExtent(pts).fits_width(limit, 0.0) == (exact <= limit), (limit, exact)
    for limit in rng.permutation(limits):
        assert pe.fits_width(limit, 0.0) == (exact <= limit), (limit, exact)
    assert pe.width_mm == exact


def test_a_slim_part_a_pixel_too_wide_each_side_passes_with_the_pixel_margin():
    """A 4 mm rod at 1 m (f = 1000 px: 1 mm per px) whose mask took one extra pixel column on
    each side: 6 mm wide, over the relative tolerance (4 x 1.25), within 2 px of margin."""
    rod = trimesh.sample.sample_surface(trimesh.creation.cylinder(radius=2.0, height=150.0), 3000, seed=0)[0]
    w = max_silhouette_width(rod)
    assert w == pytest.approx(4.0, rel=0.02)
    u, v = np.meshgrid(np.arange(-3, 4), np.arange(-75, 76))  # pixel offsets from the principal point
    pts = np.stack([u.ravel(), v.ravel(), np.full(u.size, 1000.0)], axis=1).astype(np.float64)  # x = u z / f
    ext = ProposalExtent(pts)
    assert ext.depth_mm == pytest.approx(1000.0)
    assert not ext.fits_width(w, 0.25)
    assert ext.fits_width(w, 0.25, margin_mm=2.0 * ext.depth_mm / 1000.0)
    with pytest.raises(ValueError, match="margin_mm"):
        ext.fits_width(w, 0.25, margin_mm=-1.0)
