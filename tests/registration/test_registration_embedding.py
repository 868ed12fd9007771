import numpy as np
import pytest

from registration_synth import OCTANTS, camera_on_direction, partial_view_model
from zeropose.geometry import invert_transform
from zeropose.registration import GeometricEmbedding, RegistrationConfig, compute_geometric_embedding
from zeropose.registration.embedding import ARRAY_KEYS


@pytest.fixture(scope="module")
def view(obj):
    T = camera_on_direction(obj, OCTANTS[0], distance=600.0)
    return partial_view_model(obj, T, 2000, seed=1), invert_transform(T)[:3, 3]


def _bytes(e: GeometricEmbedding) -> dict[str, bytes]:
    return {k: v.tobytes() for k, v in e.to_arrays().items()}


def test_deterministic_byte_identical(obj, view, config):
    pts, vp = view
    a = compute_geometric_embedding(pts, obj.radius, config, viewpoint_model_mm=vp)
    b = compute_geometric_embedding(pts.copy(), obj.radius, config, viewpoint_model_mm=vp)
    assert _bytes(a) == _bytes(b)


def test_arrays_round_trip(obj, view, config):
    pts, vp = view
    e = compute_geometric_embedding(pts, obj.radius, config, viewpoint_model_mm=vp)
    d = e.to_arrays()
    assert tuple(d) == ARRAY_KEYS
    assert all(v.dtype == np.float32 for v in d.values())
    back = GeometricEmbedding.from_arrays({k: np.array(v) for k, v in d.items()})
    assert _bytes(back) == _bytes(e)
    assert (back.scale, back.coarse_voxel, back.fine_voxel) == (e.scale, e.coarse_voxel, e.fine_voxel)
    with pytest.raises(ValueError, match="miss keys"):
        GeometricEmbedding.from_arrays({k: v for k, v in d.items() if k != "fine_fpfh"})


def test_contents(obj, view, config):
    pts, vp = view
    e = compute_geometric_embedding(pts, obj.radius, config, viewpoint_model_mm=vp)
    assert e.scale == pytest.approx(1.0 / obj.radius, rel=1e-6)
    assert 3 <= e.num_coarse < e.num_fine <= config.max_fine_points
    assert e.coarse_fpfh.shape == (e.num_coarse, 33) and e.fine_fpfh.shape == (e.num_fine, 33)
    # normalised, not recentred: same frame as the model points divided by r_O
    scaled = pts / obj.radius
    lo, hi = scaled.min(0), scaled.max(0)
    for p in (e.coarse_points, e.fine_points):
        assert np.all(p >= lo - 1e-5) and np.all(p <= hi + 1e-5)
    # voxel grid: at most one point per fine voxel
    keys = np.floor(e.fine_points.astype(np.float64) / config.fine_voxel).astype(np.int64)
    assert len(np.unique(keys, axis=0)) == e.num_fine
    for nrm, p in ((e.coarse_normals, e.coarse_points), (e.fine_normals, e.fine_points)):
        np.testing.assert_allclose(np.linalg.norm(nrm, axis=1), 1.0, atol=1e-5)
        assert np.all(np.einsum("ij,ij->i", nrm, vp / obj.radius - p) >= 0)  # face the template camera
    assert np.all(np.isfinite(e.fine_fpfh)) and np.all(e.fine_fpfh >= 0)


def test_scale_invariance(obj, view, config):
    # doubling the object and its radius gives the same normalised embedding (exact: powers of 2)
    pts, vp = view
    a = compute_geometric_embedding(pts, obj.radius, config, viewpoint_model_mm=vp)
    b = compute_geometric_embedding(pts * 2, obj.radius * 2, config, viewpoint_model_mm=vp * 2)
    for k in ARRAY_KEYS[:-1]:
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))


def test_immutable_and_validated(obj, view, config):
    pts, vp = view
    e = compute_geometric_embedding(pts, obj.radius, config, viewpoint_model_mm=vp)
    with pytest.raises(ValueError):
        e.fine_points[0, 0] = 1.0
    with pytest.raises(ValueError, match=r"\(5, 2\)"):
        compute_geometric_embedding(np.zeros((5, 2), np.float32), 1.0, config)
    with pytest.raises(ValueError, match="radius"):
        compute_geometric_embedding(pts, 0.0, config)
    with pytest.raises(ValueError, match="coarse_fpfh"):
        d = e.to_arrays()
        d["coarse_fpfh"] = d["coarse_fpfh"][:, :10]
        GeometricEmbedding.from_arrays(d)


def test_not_normalised_keeps_mm(view):
    pts, _ = view
    cfg = RegistrationConfig(normalize=False, coarse_voxel=10.0, fine_voxel=4.0)
    e = compute_geometric_embedding(pts, 88.0, cfg)
    assert e.scale == 1.0
    assert np.abs(e.fine_points).max() > 20.0  # still millimetres
