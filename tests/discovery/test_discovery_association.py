import numpy as np
import pytest

from zeropose.discovery.association import Association, associate, frame_baseline


def _unit(x: np.ndarray) -> np.ndarray:
    return (x / np.linalg.norm(x, axis=-1, keepdims=True)).astype(np.float32)


def _templates(rng, n_objects=4, n_templates=6, c=32):
    return [_unit(rng.normal(size=(n_templates + k, c))) for k in range(n_objects)]


@pytest.mark.parametrize("seed", range(5))
def test_picks_the_object_and_template_the_proposal_was_made_from(seed):
    rng = np.random.default_rng(seed)
    templates = _templates(rng)
    truth = [(int(rng.integers(4)), None) for _ in range(20)]
    truth = [(n, int(rng.integers(len(templates[n])))) for n, _ in truth]
    queries = np.stack([templates[n][t] for n, t in truth]) + 0.05 * rng.normal(size=(20, 32))
    res = associate(_unit(queries), templates)
    assert isinstance(res, Association)
    assert res.object_index.tolist() == [n for n, _ in truth]
    assert res.template_index.tolist() == [t for _, t in truth]
    assert res.score.dtype == np.float32 and res.score.shape == (20,)
    assert np.all(res.score > 0.9)


@pytest.mark.parametrize("seed", range(3))
def test_scores_are_the_max_cosine_per_object(seed):
    rng = np.random.default_rng(seed)
    templates = [rng.normal(size=(5, 8)).astype(np.float32) for _ in range(3)]
    queries = rng.normal(size=(7, 8)).astype(np.float32)
    res = associate(queries, templates)
    for i in range(7):
        for n, t in enumerate(templates):
            cos = [q @ tt / (np.linalg.norm(q) * np.linalg.norm(tt)) for q, tt in zip([queries[i]] * len(t), t)]
            assert res.object_scores[i, n] == pytest.approx(max(cos), abs=1e-5)
            assert res.object_template_index[i, n] == int(np.argmax(cos))
        assert res.object_index[i] == int(np.argmax(res.object_scores[i]))
        assert res.score[i] == pytest.approx(res.object_scores[i].max())
    assert res.object_scores.shape == (7, 3)


@pytest.mark.parametrize("seed", range(3))
def test_invariant_to_scaling_of_embeddings(seed):
    rng = np.random.default_rng(seed)
    templates = _templates(rng, n_objects=3)
    queries = rng.normal(size=(10, 32)).astype(np.float32)
    base = associate(queries, templates)
    q_scaled = queries * rng.uniform(0.01, 100.0, size=(10, 1)).astype(np.float32)
    t_scaled = [t * rng.uniform(0.01, 100.0, size=(len(t), 1)).astype(np.float32) for t in templates]
    scaled = associate(q_scaled, t_scaled)
    np.testing.assert_array_equal(scaled.object_index, base.object_index)
    np.testing.assert_array_equal(scaled.template_index, base.template_index)
    np.testing.assert_allclose(scaled.score, base.score, atol=1e-5)
    np.testing.assert_allclose(scaled.object_scores, base.object_scores, atol=1e-5)


def test_ranked_objects_gives_the_fallback_order():
    templates = [np.array([[1.0, 0.0, 0.0]], np.float32), np.array([[0.0, 1.0, 0.0]], np.float32),
                 np.array([[0.0, 0.0, 1.0]], np.float32)]
    res = associate(np.array([[0.2, 0.9, 0.5]], np.float32), templates)
    assert res.object_index[0] == 1
    assert res.ranked_objects(0).tolist() == [1, 2, 0]


def test_zero_proposals_and_zero_vectors():
    templates = [np.eye(4, dtype=np.float32)]
    res = associate(np.zeros((0, 4), np.float32), templates)
    assert res.object_index.shape == (0,) and res.object_scores.shape == (0, 1)
    res = associate(np.zeros((1, 4), np.float32), templates)  # a zero embedding: cosine 0
    assert res.score[0] == 0.0


def test_rejects_bad_inputs():
    t = [np.eye(4, dtype=np.float32)]
    with pytest.raises(ValueError, match=r"\(4,\)"):
        associate(np.zeros(4, np.float32), t)
    with pytest.raises(ValueError, match=r"\(2, 3\)"):
        associate(np.zeros((1, 4), np.float32), [np.zeros((2, 3), np.float32)])
    with pytest.raises(ValueError, match=r"\(0, 4\)"):
        associate(np.zeros((1, 4), np.float32), [np.zeros((0, 4), np.float32)])
    with pytest.raises(ValueError, match="at least one"):
        associate(np.zeros((1, 4), np.float32), [])
    with pytest.raises(ValueError, match="NaN"):
        associate(np.full((1, 4), np.nan, np.float32), t)


# -- frame baseline (id ranking beyond the paper) -------------------------------------------------
def _assoc_from_scores(scores: np.ndarray) -> Association:
    m = len(scores)
    return Association(np.argmax(scores, 1), np.zeros(m, np.int64), scores.max(1), scores.astype(np.float32),
                       np.zeros(scores.shape, np.int64))


def test_frame_ranking_is_invariant_to_an_objects_score_offset():
    rng = np.random.default_rng(3)
    scores = rng.uniform(0.5, 0.9, (20, 4)).astype(np.float32)
    shifted = scores.copy()
    shifted[:, 2] += 0.07  # object 2 resembles everything a bit more (plain, grey templates)
    a, b = _assoc_from_scores(scores), _assoc_from_scores(shifted)
    ba, bb = frame_baseline(a.object_scores), frame_baseline(b.object_scores)
    np.testing.assert_allclose(bb - ba, [0, 0, 0.07, 0], atol=1e-6)
    for i in range(20):
        assert list(a.ranked_objects(i, ba)) == list(b.ranked_objects(i, bb))


def test_an_object_that_resembles_everything_does_not_claim_the_others_instance():
    # object 1 scores 0.80 against all clutter; proposal 0 is object 0 (0.85, object 1 scores 0.86 there)
    scores = np.full((10, 2), [0.60, 0.80], np.float32)
    scores[0] = [0.85, 0.86]
    a = _assoc_from_scores(scores)
    assert a.ranked_objects(0)[0] == 1  # raw cosine: the attractor wins
    assert a.ranked_objects(0, frame_baseline(a.object_scores))[0] == 0


def test_frame_baseline_needs_enough_proposals_and_a_matrix():
    assert frame_baseline(np.ones((7, 3))) is None
    assert frame_baseline(np.ones((8, 3))).shape == (3,)
    with pytest.raises(ValueError, match=r"\(M, N\)"):
        frame_baseline(np.ones(5))


@pytest.mark.parametrize("seed", range(3))
def test_per_object_proposal_embeddings(seed):
    """One proposal array per object: each object's column is scored against its own array
    (the same array for all gives the single-array result, bit for bit)."""
    rng = np.random.default_rng(seed)
    templates = _templates(rng, n_objects=3, c=16)
    q = rng.normal(size=(9, 16)).astype(np.float32)
    other = rng.normal(size=(9, 16)).astype(np.float32)
    single = associate(q, templates)
    same = associate([q, q, q], templates)
    for f in ("object_index", "template_index", "score", "object_scores", "object_template_index"):
        np.testing.assert_array_equal(getattr(single, f), getattr(same, f))
    mixed = associate([q, other, q], templates)
    np.testing.assert_array_equal(mixed.object_scores[:, [0, 2]], single.object_scores[:, [0, 2]])
    np.testing.assert_array_equal(mixed.object_scores[:, 1], associate(other, templates).object_scores[:, 1])
    with pytest.raises(ValueError, match="one .* per object"):
        associate([q, q], templates)
    with pytest.raises(ValueError, match=r"proposal_emb\[1\].*\(8, 16\)"):
        associate([q, q[:8], q], templates)
