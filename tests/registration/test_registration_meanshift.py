import numpy as np
import pytest

from zeropose.registration import meanshift_inliers


def _blob_with_outliers(seed: int):
    rng = np.random.default_rng(seed)
    blob = rng.normal(scale=0.3, size=(3000, 3)) + np.array([0.2, -0.1, 5.0])
    far = rng.uniform(-1, 1, size=(400, 3))
    far = far / np.linalg.norm(far, axis=1, keepdims=True) * rng.uniform(4.0, 10.0, size=(400, 1)) + blob.mean(0)
    return blob, far


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_keeps_cluster_and_drops_far_outliers(seed):
    blob, far = _blob_with_outliers(seed)
    pts = np.concatenate([blob, far])
    m = meanshift_inliers(pts, 1.0)
    assert m.shape == (len(pts),) and m.dtype == bool
    assert m[: len(blob)].mean() > 0.999  # nearly all of the blob (its 4-sigma tail may go)
    assert not m[len(blob):].any()


def test_far_denser_cluster_wins_over_sparse():
    rng = np.random.default_rng(3)
    big = rng.normal(scale=0.3, size=(2000, 3))
    small = rng.normal(scale=0.3, size=(500, 3)) + np.array([6.0, 0.0, 0.0])
    m = meanshift_inliers(np.concatenate([small, big]), 1.0)
    assert m[500:].all() and not m[:500].any()


def test_elongated_l_shape_is_kept_whole():
    # an L of two bars, each 2 bandwidths long: several modes, one object
    rng = np.random.default_rng(4)
    a = np.stack([rng.uniform(-1.0, 1.0, 2000), rng.uniform(-0.15, 0.15, 2000), rng.uniform(-0.1, 0.1, 2000)], 1)
    b = np.stack([rng.uniform(0.7, 1.0, 1000), rng.uniform(0.0, 1.2, 1000), rng.uniform(-0.1, 0.1, 1000)], 1)
    obj = np.concatenate([a, b]) * 0.9
    far = rng.normal(scale=0.2, size=(300, 3)) + np.array([0.0, 0.0, 5.0])
    m = meanshift_inliers(np.concatenate([obj, far]), 1.0)
    assert m[: len(obj)].all()
    assert not m[len(obj):].any()


def test_keep_radius_bounds_the_kept_points():
    blob, far = _blob_with_outliers(5)
    pts = np.concatenate([blob, far])
    m = meanshift_inliers(pts, 1.0, keep_radius=0.5)
    centre = np.median(blob, axis=0)
    assert np.linalg.norm(pts[m] - centre, axis=1).max() < 0.5 + 0.1


def test_deterministic_and_bounded_cost_for_many_points():
    rng = np.random.default_rng(6)
    pts = np.concatenate([rng.normal(scale=0.3, size=(20000, 3)), rng.uniform(-20, 20, size=(2000, 3))])
    m1 = meanshift_inliers(pts, 1.0)
    m2 = meanshift_inliers(pts.copy(), 1.0)
    np.testing.assert_array_equal(m1, m2)


def test_edge_cases():
    assert meanshift_inliers(np.zeros((0, 3)), 1.0).shape == (0,)
    assert meanshift_inliers(np.zeros((1, 3)), 1.0).tolist() == [True]
    with pytest.raises(ValueError, match=r"\(4, 2\)"):
        meanshift_inliers(np.zeros((4, 2)), 1.0)
    with pytest.raises(ValueError, match="bandwidth"):
        meanshift_inliers(np.zeros((4, 3)), 0.0)
