import numpy as np
import pytest
from scipy.spatial.distance import pdist

from zeropose.discovery.gate import ProposalExtent, fits_in_diameter, robust_extent_mm, trim_outliers


def _visible_sphere(rng, diameter=100.0, n=3000, noise=1.0, centre=(20.0, -30.0, 800.0)):
    """Points on the camera-facing half of a sphere (what a depth camera sees), mm."""
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d[:, 2] = -np.abs(d[:, 2])  # the half towards the camera at the origin
    return np.asarray(centre) + 0.5 * diameter * d + rng.normal(0, noise, size=(n, 3))


def _visible_box(rng, size=(80.0, 50.0, 30.0), n=3000, centre=(0.0, 0.0, 700.0)):
    """Points on three faces of a box, diameter = |size|."""
    size = np.asarray(size)
    pts = rng.uniform(-0.5, 0.5, size=(n, 3)) * size
    face = rng.integers(0, 3, size=n)
    pts[np.arange(n), face] = -0.5 * size[face]
    return pts + np.asarray(centre)


@pytest.mark.parametrize("seed", range(4))
def test_object_points_pass_their_own_diameter_and_fail_a_small_one(seed):
    rng = np.random.default_rng(seed)
    pts = _visible_sphere(rng, diameter=100.0)
    assert fits_in_diameter(pts, 100.0)
    assert not fits_in_diameter(pts, 30.0)
    box = _visible_box(rng)
    diam = float(np.linalg.norm([80.0, 50.0, 30.0]))
    assert fits_in_diameter(box, diam, tolerance=0.0)
    assert not fits_in_diameter(box, 0.5 * diam)


@pytest.mark.parametrize("seed", range(4))
def test_far_outliers_do_not_fail_the_gate(seed):
    rng = np.random.default_rng(seed)
    pts = _visible_sphere(rng, diameter=100.0, n=2700)
    far = rng.uniform(-1, 1, size=(300, 3)) * 200 + np.array([600.0, 0.0, 1500.0])  # 10 %
    both = rng.permutation(np.concatenate([pts, far]))
    assert fits_in_diameter(both, 100.0)
    assert not fits_in_diameter(both, 30.0)


def test_two_merged_objects_fail():
    rng = np.random.default_rng(0)
    a = _visible_sphere(rng, diameter=100.0, centre=(0.0, 0.0, 800.0))
    b = _visible_sphere(rng, diameter=100.0, centre=(220.0, 0.0, 800.0))
    assert not fits_in_diameter(np.concatenate([a, b]), 100.0)
    assert not fits_in_diameter(np.concatenate([a, b[:1500]]), 100.0)


def test_small_occluded_part_passes():
    rng = np.random.default_rng(1)
    pts = _visible_sphere(rng, diameter=100.0)
    part = pts[pts[:, 0] > 35.0]  # a sliver of the object
    assert len(part) > 50
    assert fits_in_diameter(part, 100.0)


@pytest.mark.parametrize("seed", range(3))
def test_robust_extent_never_exceeds_the_true_extent_and_ignores_order_and_translation(seed):
    rng = np.random.default_rng(seed)
    pts = _visible_box(rng, n=800)
    ext = robust_extent_mm(pts)
    assert 0.0 < ext <= pdist(pts).max() + 1e-9
    assert robust_extent_mm(rng.permutation(pts)) == pytest.approx(ext)
    assert robust_extent_mm(pts + np.array([100.0, -50.0, 300.0])) == pytest.approx(ext, rel=1e-9)
    core = trim_outliers(pts)
    assert 0.9 * len(pts) <= len(core) <= len(pts)


def test_degenerate_inputs():
    assert fits_in_diameter(np.zeros((0, 3)), 50.0)
    assert fits_in_diameter(np.array([[0.0, 0.0, 500.0], [1000.0, 0.0, 500.0]]), 50.0)  # too few to judge
    flat = np.stack(np.meshgrid(np.linspace(0, 60, 20), np.linspace(0, 80, 20), [500.0]), -1).reshape(-1, 3)
    assert fits_in_diameter(flat, 100.0) and not fits_in_diameter(flat, 50.0)  # coplanar points
    with pytest.raises(ValueError, match=r"\(5, 2\)"):
        fits_in_diameter(np.zeros((5, 2)), 50.0)
    with pytest.raises(ValueError, match="diameter_mm"):
        fits_in_diameter(np.zeros((5, 3)), 0.0)
    with pytest.raises(ValueError, match="quantile"):
        fits_in_diameter(np.zeros((5, 3)), 10.0, quantile=0.0)


@pytest.mark.parametrize("seed", range(6))
def test_proposal_extent_answers_as_the_exact_extent(seed):
    """The bounding-box shortcut never changes an answer: for limits all around the extent
    (below the box's longest side, between side and diagonal, above the diagonal) ``at_most``
    equals ``robust_extent_mm(points) <= limit``; one ProposalExtent judges many diameters."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 3000))
    pts = rng.normal(size=(n, 3)) * rng.uniform(5, 80, 3) + np.array([0.0, 0.0, 800.0])
    if seed % 2:
        pts[: n // 20] += rng.uniform(-900, 900, (n // 20, 3))  # strays for the trim to drop
    exact = robust_extent_mm(pts)
    pe = ProposalExtent(pts)
    core = trim_outliers(pts)
    span = core.max(axis=0) - core.min(axis=0)
    side, diag = float(span.max()), float(np.linalg.norm(span))
    assert side - 1e-9 <= exact <= diag + 1e-9
    limits = np.concatenate([np.linspace(0.5 * side, 1.5 * diag, 41), [exact, np.nextafter(exact, 0.0), side, diag]])
    for limit in limits:  # a fresh one each (the shortcut is only taken before the hull is made)
        assert ProposalExtent(pts).at_most(limit) == (exact <= limit), (limit, exact, side, diag)
    for limit in rng.permutation(limits):  # and one judging them all
        assert pe.at_most(limit) == (exact <= limit), (limit, exact, side, diag)
    assert pe.extent_mm == exact
    for d in np.linspace(0.3 * exact, 2.0 * exact, 12):
        assert ProposalExtent(pts).fits(d, 0.25) == fits_in_diameter(pts, d, 0.25)


def test_proposal_extent_without_enough_points_fits_everything():
    pe = ProposalExtent(np.array([[0.0, 0.0, 500.0], [np.nan, 0.0, 1.0], [1000.0, 0.0, 500.0]]))
    assert pe.fits(1.0) and pe.at_most(0.0) and pe.extent_mm == 0.0
    with pytest.raises(ValueError, match="diameter_mm"):
        pe.fits(-1.0)
    with pytest.raises(ValueError, match="points_cam_mm"):
        ProposalExtent(np.zeros((4, 2)))
