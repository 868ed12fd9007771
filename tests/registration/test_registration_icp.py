"""The compiled ICP against a plain numpy / KD-tree statement of the same iterations."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from zeropose.registration.icp import icp
from zeropose.registration.neighbours import NeighbourGrid
from zeropose.registration.pointcloud import estimate_normals


def _kabsch(src, dst, w):
    w = w / w.sum()
    cs, cd = w @ src, w @ dst
    U, _, Vt = np.linalg.svd((src - cs).T @ ((dst - cd) * w[:, None]))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
    T = np.eye(4)
    T[:3, :3] = Vt.T @ D @ U.T
    T[:3, 3] = cd - T[:3, :3] @ cs
    return T


def _reference_icp(src, tgt, T, cuts, normals=None, fs=None, ft=None, sigma=0.5, k=8, tol=1e-6):
    """The loop icp() compiles, written with numpy and scipy's KD-tree (the version it replaced)."""
    T = T.copy()
    tree = cKDTree(tgt)
    use_feat = fs is not None
    kk = min(k if use_feat else 1, len(tgt))
    last, prev, it = None, None, 0
    for it, cut in enumerate(cuts, start=1):
        cur = src @ T[:3, :3].T + T[:3, 3]
        dist, idx = tree.query(cur, k=kk, distance_upper_bound=cut)
        dist, idx = dist.reshape(len(src), kk), idx.reshape(len(src), kk)
        if use_feat:
            safe = np.where(np.isfinite(dist), idx, 0)
            fd = ((fs[:, None, :].astype(np.float64) - ft[safe].astype(np.float64)) ** 2).sum(axis=2)
            pick = np.argmin(np.where(np.isfinite(dist), dist**2 / cut**2 + fd / sigma**2, np.inf), axis=1)
        else:
            pick = np.zeros(len(src), dtype=int)
        d, j = dist[np.arange(len(src)), pick], idx[np.arange(len(src)), pick]
        ok = np.isfinite(d)
        if ok.sum() < 6:
            break
        d, j, c = d[ok], j[ok], cur[ok]
        w = (1 - (d / cut) ** 2) ** 2 + 1e-9
        last = (ok.mean(), np.sqrt(np.mean(d**2)))
        if normals is not None:
            n, q = normals[j], tgt[j]
            a = np.c_[np.cross(c, n), n]
            b = -np.einsum("ij,ij->i", c - q, n)
            A = (a * w[:, None]).T @ a
            A += 1e-9 * np.trace(A) * np.eye(6) + 1e-12 * np.eye(6)
            x = np.linalg.solve(A, (a * w[:, None]).T @ b)
            th = np.linalg.norm(x[:3])
            K = np.array([[0, -x[2], x[1]], [x[2], 0, -x[0]], [-x[1], x[0], 0]])
            dT = np.eye(4)
            dT[:3, :3] = np.eye(3) + np.sin(th) / th * K + (1 - np.cos(th)) / th**2 * K @ K
            dT[:3, 3] = x[3:]
        else:
            dT = _kabsch(c, tgt[j], w)
        T = dT @ T
        step = np.linalg.norm(dT[:3, 3]) + np.arccos(np.clip((np.trace(dT[:3, :3]) - 1) / 2, -1, 1))
        if prev is not None and cut >= prev and step < tol:
            break
        prev = cut
    return T, (last or (0.0, np.inf)), it


def _scene(seed):
    rng = np.random.default_rng(seed)
    u, v = rng.uniform(-1, 1, (2, 2500))
    tgt = np.stack([u, v, 0.3 * u**2 - 0.2 * v**3 + 0.1 * u * v], 1)
    a = np.radians(rng.uniform(2, 6))
    R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    src = (tgt[rng.choice(len(tgt), 400, replace=False)] + rng.normal(scale=0.005, size=(400, 3))
           - rng.normal(scale=0.02, size=3)) @ R.T
    return src, tgt


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("mode", ["point", "plane", "features"])
def test_icp_equals_the_reference_loop(seed, mode):
    src, tgt = _scene(seed)
    cuts = [0.3, 0.2, 0.1, 0.08, 0.08, 0.08] if mode == "features" else [0.15] * 25
    kw, ref_kw = {}, {}
    if mode == "plane":
        n = estimate_normals(tgt, 0.15, 30)
        kw, ref_kw = {"target_normals": n}, {"normals": n}
    if mode == "features":  # a feature that is the target's height: guides the picks
        fs, ft = (src[:, 2:] * 3).astype(np.float32), (tgt[:, 2:] * 3).astype(np.float32)
        kw = {"source_features": fs, "target_features": ft, "k": 6}
        ref_kw = {"fs": fs, "ft": ft, "k": 6}
    res = icp(src, tgt, np.eye(4), cuts, tolerance=1e-6, **kw)
    T_ref, (fit_ref, rmse_ref), it_ref = _reference_icp(src, tgt, np.eye(4), cuts, tol=1e-6, **ref_kw)
    assert res.iterations == it_ref
    np.testing.assert_allclose(res.target_from_source, T_ref, atol=1e-9)
    assert res.fitness == pytest.approx(fit_ref, abs=1e-12) and res.rmse == pytest.approx(rmse_ref, rel=1e-9)


def test_icp_reuses_a_grid_and_checks_it():
    src, tgt = _scene(0)
    g = NeighbourGrid(tgt, 0.1)
    a = icp(src, tgt, np.eye(4), [0.15] * 10, target_grid=g)
    b = icp(src, tgt, np.eye(4), [0.15] * 10)
    np.testing.assert_allclose(a.target_from_source, b.target_from_source, atol=1e-12)
    with pytest.raises(ValueError, match="target_grid holds"):
        icp(src, tgt, np.eye(4), [0.1], target_grid=NeighbourGrid(tgt[:10], 0.1))
    with pytest.raises(ValueError, match="cuts"):
        icp(src, tgt, np.eye(4), [0.1, -1.0])
    none = icp(src, tgt, np.eye(4), [])
    assert none.iterations == 0 and np.array_equal(none.target_from_source, np.eye(4))


def test_icp_without_overlap_leaves_the_guess():
    src, tgt = _scene(1)
    far = np.eye(4)
    far[:3, 3] = [50.0, 0, 0]
    res = icp(src, tgt, far, [0.1] * 5)
    assert res.fitness == 0.0 and res.iterations == 1 and np.array_equal(res.target_from_source, far)
