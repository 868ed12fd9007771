"""The compiled registration kernels: NeighbourGrid against scipy's KD-tree, and the
RANSAC kernels against their numpy definitions."""

import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

from zeropose.registration._kernels import compat_graph
from zeropose.registration.distance_field import DistanceField
from zeropose.registration.hypotheses import overlap_scorer
from zeropose.registration.neighbours import NeighbourGrid
from zeropose.registration.rigid import rigid_from_triplets


def _cloud(seed: int, n: int = 2000) -> np.ndarray:
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(n, 3))
    return p / np.linalg.norm(p, axis=1, keepdims=True) * rng.uniform(0.9, 1.1, (n, 1))


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("k,radius,cell", [(1, 0.08, 0.08), (6, 0.24, 0.08), (3, 0.05, 0.2), (8, 0.3, 0.1)])
def test_query_equals_kdtree(seed, k, radius, cell):
    pts = _cloud(seed)
    rng = np.random.default_rng(100 + seed)
    q = np.concatenate([pts[rng.choice(len(pts), 300)] + rng.normal(scale=0.05, size=(300, 3)),
                        rng.uniform(-3, 3, (50, 3))])  # some far outside the grid
    d, i = NeighbourGrid(pts, cell).query(q, k, radius)
    d_ref, i_ref = cKDTree(pts).query(q, k=k, distance_upper_bound=radius)
    np.testing.assert_array_equal(d, d_ref.reshape(len(q), k))
    np.testing.assert_array_equal(i, i_ref.reshape(len(q), k))


@pytest.mark.parametrize("seed", range(3))
def test_count_equals_kdtree(seed):
    pts = _cloud(seed, 1500)
    q = _cloud(seed + 10, 400)
    for radius in (0.03, 0.1, 0.25):
        ref = cKDTree(pts).query_ball_point(q, r=radius, return_length=True)
        np.testing.assert_array_equal(NeighbourGrid(pts, 0.1).count(q, radius), ref)


def test_query_invariant_to_a_shift_of_everything():
    pts = _cloud(0)
    q = _cloud(1, 200)
    shift = np.array([123.0, -45.0, 7.5])
    a = NeighbourGrid(pts, 0.1).query(q, 4, 0.2)[1]
    b = NeighbourGrid(pts + shift, 0.1).query(q + shift, 4, 0.2)[1]
    assert (a == b).mean() > 0.99  # the same neighbours, up to a tie broken by rounding


def test_non_finite_queries_find_nothing_and_huge_extents_coarsen():
    pts = _cloud(0, 500)
    g = NeighbourGrid(pts, 0.1)
    d, i = g.query(np.array([[np.nan, 0, 0], [np.inf, 0, 0], [1e300, 0, 0]]), 2, 0.5)
    assert np.isinf(d).all() and (i == len(pts)).all()
    wide = np.concatenate([pts, [[1e6, 1e6, 1e6]]])
    gw = NeighbourGrid(wide, 1e-3)  # would need ~1e27 cells: the cell grows, answers stay exact
    assert np.prod(gw.dims) <= 4_000_000
    d, i = gw.query(pts[:50], 1, 1e-9)
    np.testing.assert_array_equal(i[:, 0], np.arange(50))


def test_bad_inputs():
    with pytest.raises(ValueError, match=r"\(0, 3\)"):
        NeighbourGrid(np.zeros((0, 3)), 0.1)
    with pytest.raises(ValueError, match="shape"):
        NeighbourGrid(np.zeros((5, 2)), 0.1)
    with pytest.raises(ValueError, match="cell"):
        NeighbourGrid(np.zeros((5, 3)), 0.0)
    with pytest.raises(ValueError, match="finite"):
        NeighbourGrid(np.array([[0, 0, np.nan], [1, 1, 1]]), 0.1)
    g = NeighbourGrid(_cloud(0, 50), 0.1)
    with pytest.raises(ValueError, match="k must"):
        g.query(np.zeros((1, 3)), 0, 0.1)
    with pytest.raises(ValueError, match="radius"):
        g.query(np.zeros((1, 3)), 1, 0.0)


def test_compat_graph_equals_its_numpy_definition():
    rng = np.random.default_rng(3)
    src = rng.normal(size=(120, 3))
    dst = src + rng.normal(scale=0.2, size=src.shape)
    compat, deg, ptr, idx = compat_graph(src, dst, 0.9, 0.1)
    ls, ld = cdist(src, src), cdist(dst, dst)
    lo, hi = np.minimum(ls, ld), np.maximum(ls, ld)
    ref = (lo >= 0.9 * hi) & (lo > 0.1)
    np.testing.assert_array_equal(compat, ref)
    np.testing.assert_array_equal(deg, ref.sum(axis=1))
    np.testing.assert_array_equal(idx, np.nonzero(ref)[1])
    np.testing.assert_array_equal(ptr, np.concatenate([[0], np.cumsum(ref.sum(axis=1))]))


def test_overlap_scorer_equals_the_distance_field_lookup():
    rng = np.random.default_rng(4)
    scene = _cloud(5, 800)
    field = DistanceField(scene, cell=0.05, margin=0.2)
    probe = _cloud(6, 150)
    angles = rng.uniform(-0.3, 0.3, (20, 3))
    from scipy.spatial.transform import Rotation

    R = Rotation.from_rotvec(angles).as_matrix()
    t = rng.normal(scale=0.5, size=(20, 3))  # some poses move the probe off the grid
    got = overlap_scorer(field, probe, 0.15)(R, t)
    moved = np.einsum("bij,pj->bpi", R, probe) + t[:, None]
    d = field.query(moved).astype(np.float64)
    ref = np.maximum(1.0 - (d / 0.15) ** 2, 0.0).sum(axis=1)
    np.testing.assert_allclose(got, ref, rtol=1e-5, atol=1e-6)


def test_triplet_solver_matches_its_frames_definition():
    rng = np.random.default_rng(7)
    src = rng.normal(size=(64, 3, 3))
    dst = rng.normal(size=(64, 3, 3))
    R, t = rigid_from_triplets(src, dst)

    def frames(p):
        e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
        x = e1 / np.linalg.norm(e1, axis=1, keepdims=True)
        z = np.cross(e1, e2)
        z /= np.linalg.norm(z, axis=1, keepdims=True)
        return np.stack([x, np.cross(z, x), z], axis=2)

    R_ref = frames(dst) @ np.transpose(frames(src), (0, 2, 1))
    t_ref = dst.mean(axis=1) - np.einsum("bij,bj->bi", R_ref, src.mean(axis=1))
    np.testing.assert_allclose(R, R_ref, atol=1e-12)
    np.testing.assert_allclose(t, t_ref, atol=1e-12)
    with pytest.raises(ValueError, match=r"\(B, 3, 3\)"):
        rigid_from_triplets(src[:, :2], dst[:, :2])


def test_distinct_alternatives_equal_their_loop_definition():
    from scipy.spatial.transform import Rotation

    from zeropose.registration.ransac import _distinct

    rng = np.random.default_rng(9)
    R = Rotation.from_rotvec(rng.normal(scale=0.3, size=(60, 3))).as_matrix()
    t = rng.normal(scale=0.1, size=(60, 3))
    score = rng.random(60)
    best = np.eye(4)
    got = _distinct(score, R, t, best, 8, 10.0, 0.1)
    keep = [best]
    for i in np.argsort(-score, kind="stable"):
        near = any((np.trace(R[i].T @ K[:3, :3]) - 1) / 2 > np.cos(np.radians(10.0)) and np.linalg.norm(K[:3, 3] - t[i]) < 0.1
                   for K in keep)
        if not near:
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = R[i], t[i]
            keep.append(T)
        if len(keep) > 8:
            break
    np.testing.assert_allclose(got, np.stack(keep[1:]), atol=1e-12)


@pytest.mark.parametrize("compiled", [True, False])
def test_ransac_with_the_overlap_scorer_recovers_the_pose_both_ways(compiled):
    from scipy.spatial.transform import Rotation

    from zeropose.registration.ransac import ransac_rigid

    rng = np.random.default_rng(11)
    model = _cloud(12, 300)
    R = Rotation.from_rotvec([0.3, -0.5, 0.8]).as_matrix()
    t = np.array([0.2, -0.1, 0.4])
    scene = model @ R.T + t
    src = model[:120].copy()
    dst = scene[:120] + rng.normal(scale=0.005, size=(120, 3))
    dst[:40] = rng.uniform(-1.5, 1.5, (40, 3))  # a third of the matches are wrong
    scorer = overlap_scorer(DistanceField(scene, cell=0.02, margin=0.1), model[::3], 0.05)
    use = scorer if compiled else (lambda R_, t_: scorer(R_, t_))  # a plain callable: the numpy loop
    res = ransac_rigid(src, dst, 0.05, max_iterations=512, seed=3, num_alternatives=4, scorer=use)
    np.testing.assert_allclose(res.dst_from_src[:3, :3], R, atol=2e-2)
    np.testing.assert_allclose(res.dst_from_src[:3, 3], t, atol=2e-2)
    assert len(res.alternatives) <= 4
    for A in res.alternatives:  # each runner-up is another pose than the winner
        cos = (np.trace(A[:3, :3].T @ res.dst_from_src[:3, :3]) - 1) / 2
        assert cos < np.cos(np.radians(10.0)) or np.linalg.norm(A[:3, 3] - res.dst_from_src[:3, 3]) >= 0.1
    again = ransac_rigid(src, dst, 0.05, max_iterations=512, seed=3, num_alternatives=4, scorer=use)
    np.testing.assert_array_equal(res.dst_from_src, again.dst_from_src)  # seeded: the same result
