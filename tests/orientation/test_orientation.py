import numpy as np
import pytest

from zeropose.orientation import ScoreWeights, patch_scores, revise_score, top_k, visibility_estimate


def _unit(x):
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def test_patch_score_is_one_for_identical_patches(rng):
    t = _unit(rng.normal(size=(5, 16, 8))).astype(np.float32)
    valid = np.ones((5, 16), bool)
    s = patch_scores(t[2], valid[2], t, valid)
    assert s[2] == pytest.approx(1.0, abs=1e-6)
    assert top_k(s, 1)[0] == 2


def test_patch_score_ignores_invalid_patches(rng):
    t = _unit(rng.normal(size=(3, 16, 8))).astype(np.float32)
    q = t[0].copy()
    qv = np.ones(16, bool)
    qv[8:] = False
    q[8:] = -q[8:]  # garbage in invalid query patches must not matter
    tv = np.ones((3, 16), bool)
    assert patch_scores(q, qv, t, tv)[0] == pytest.approx(1.0, abs=1e-6)
    tv[1] = False
    assert patch_scores(q, qv, t, tv)[1] == -1.0


def test_patch_score_matches_definition(rng):
    t = _unit(rng.normal(size=(4, 10, 6))).astype(np.float32)
    q = _unit(rng.normal(size=(10, 6))).astype(np.float32)
    qv, tv = rng.random(10) > 0.3, rng.random((4, 10)) > 0.3
    tv[:, 0] = True
    qv[0] = True
    s = patch_scores(q, qv, t, tv)
    for r in range(4):
        ref = np.mean([max(q[j] @ t[r, i] for i in range(10) if tv[r, i]) for j in range(10) if qv[j]])
        assert s[r] == pytest.approx(ref, abs=1e-5)


def test_patch_score_invariant_to_patch_order(rng):
    t = _unit(rng.normal(size=(4, 12, 6))).astype(np.float32)
    q = _unit(rng.normal(size=(12, 6))).astype(np.float32)
    v = np.ones(12, bool)
    tv = np.ones((4, 12), bool)
    perm = rng.permutation(12)
    assert np.allclose(patch_scores(q, v, t, tv), patch_scores(q[perm], v, t[:, perm], tv), atol=1e-6)


def test_top_k_order_and_bounds():
    assert list(top_k(np.array([0.1, 0.9, 0.5, 0.9]), 3)) == [1, 3, 2]
    assert len(top_k(np.array([0.2, 0.1]), 5)) == 2
    with pytest.raises(ValueError):
        top_k(np.array([0.1]), 0)


def test_visibility_full_when_area_matches_scaled_template():
    # template: 1000 px at 250 mm with f=500; scene at centre depth 500 mm with f=500 -> 250 px expected
    v = visibility_estimate(250.0, 500.0 - 0.5 * 50, 500.0, 1000.0, 250.0, 500.0, 50.0)
    assert v == pytest.approx(1.0)
    assert visibility_estimate(125.0, 475.0, 500.0, 1000.0, 250.0, 500.0, 50.0) == pytest.approx(0.5)


def test_revised_score_is_bounded_and_monotone():
    w = ScoreWeights()
    a = revise_score(0.5, 0.5, 0.5, w)
    assert 0 <= a <= 1
    assert revise_score(0.6, 0.5, 0.5, w) > a and revise_score(0.5, 0.5, 0.9, w) > a
    assert revise_score(-1, -1, 0, w) == 0.0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_indexed_patch_scores_equal_patch_scores(seed):
    from zeropose.orientation import PatchIndex, indexed_patch_scores

    rng = np.random.default_rng(seed)
    t = _unit(rng.normal(size=(7, 32, 12))).astype(np.float32)
    tv = rng.random((7, 32)) < 0.4
    tv[3] = False  # a template with no valid patch keeps -1
    q = _unit(rng.normal(size=(32, 12))).astype(np.float32)
    qv = rng.random(32) < 0.5
    index = PatchIndex.build(t, tv)
    np.testing.assert_allclose(indexed_patch_scores(q, qv, index), patch_scores(q, qv, t, tv), atol=1e-6)
    assert indexed_patch_scores(q, qv, index)[3] == -1.0
    assert np.all(indexed_patch_scores(q, np.zeros(32, bool), index) == -1.0)
    with pytest.raises(ValueError, match=r"\(32, 5\)"):
        indexed_patch_scores(q[:, :5], qv, index)
