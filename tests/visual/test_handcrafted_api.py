"""HandcraftedBackend: contract (shapes, dtypes, norms, validity), determinism, validation,
and invariances on simple drawn crops."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from zeropose.visual import VisualBackend, VisualEmbeddings, create_visual_backend
from zeropose.visual.handcrafted import HandcraftedBackend, HandcraftedConfig

S = 224


@pytest.fixture(scope="module")
def backend() -> HandcraftedBackend:
    return create_visual_backend("handcrafted")


def drawn_crop(seed: int, shape: str = "poly") -> tuple[np.ndarray, np.ndarray]:
    """A coloured, textured object drawing on a constant background: (224, 224, 3) uint8, (224, 224) bool."""
    rng = np.random.default_rng(seed)
    mask = np.zeros((S, S), np.uint8)
    if shape == "poly":
        n = int(rng.integers(3, 7))
        ang = np.sort(rng.uniform(0, 2 * np.pi, n))
        rad = rng.uniform(50, 105, n)
        pts = np.stack([112 + rad * np.cos(ang), 112 + rad * np.sin(ang)], 1).astype(np.int32)
        cv2.fillPoly(mask, [pts], 1)
    else:
        cv2.ellipse(mask, (112, 112), (100, int(rng.integers(30, 90))), float(rng.uniform(0, 180)), 0, 360, 1, -1)
    img = np.empty((S, S, 3), np.uint8)
    img[:] = rng.integers(0, 256, 3)
    body = rng.integers(30, 226, 3)
    obj = np.zeros((S, S, 3), np.uint8)
    obj[:] = body
    for _ in range(4):  # a few stripes / blobs of other colours
        c = tuple(int(v) for v in rng.integers(0, 256, 3))
        p0 = tuple(int(v) for v in rng.integers(40, 184, 2))
        cv2.circle(obj, p0, int(rng.integers(8, 30)), c, -1)
    obj = np.clip(obj.astype(np.int16) + rng.normal(0, 3, obj.shape), 0, 255).astype(np.uint8)
    m = mask.astype(bool)
    img[m] = obj[m]
    return img, m


def batch(seeds, shape="poly"):
    pairs = [drawn_crop(s, shape) for s in seeds]
    return np.stack([p[0] for p in pairs]), np.stack([p[1] for p in pairs])


def test_registry_and_protocol(backend):
    assert isinstance(backend, HandcraftedBackend)
    assert isinstance(backend, VisualBackend)
    assert (backend.name, backend.version, backend.crop_size) == ("handcrafted", "1", 224)


def test_shapes_dtypes_norms(backend):
    crops, masks = batch(range(5))
    e = backend.embed(crops, masks)
    assert isinstance(e, VisualEmbeddings)
    C = backend.embed_dim
    assert e.image.shape == (5, C) and e.image.dtype == np.float32
    assert e.patches.shape == (5, 256, C) and e.patches.dtype == np.float32
    assert e.patch_valid.shape == (5, 256) and e.patch_valid.dtype == np.bool_
    assert np.all(np.isfinite(e.image)) and np.all(np.isfinite(e.patches))
    np.testing.assert_allclose(np.linalg.norm(e.image, axis=1), 1.0, atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(e.patches, axis=2), 1.0, atol=1e-5)


@settings(max_examples=15, deadline=None)
@given(
    x0=st.integers(0, 200),
    y0=st.integers(0, 200),
    w=st.integers(1, 224),
    h=st.integers(1, 224),
    coverage=st.sampled_from([0.1, 0.3, 0.5, 1.0]),
)
def test_patch_valid_follows_mask(x0, y0, w, h, coverage):
    """patch_valid == (mask fraction of each 14 px patch, row-major, >= patch_coverage)."""
    be = HandcraftedBackend(patch_coverage=coverage)
    mask = np.zeros((1, S, S), bool)
    mask[0, y0 : y0 + h, x0 : x0 + w] = True
    crops = np.full((1, S, S, 3), 128, np.uint8)
    e = be.embed(crops, mask)
    frac = np.array([[mask[0, r * 14 : (r + 1) * 14, c * 14 : (c + 1) * 14].mean() for c in range(16)] for r in range(16)])
    np.testing.assert_array_equal(e.patch_valid[0], (frac >= coverage).ravel())


def test_deterministic_and_batch_equals_items(backend):
    crops, masks = batch(range(7))
    a = backend.embed(crops, masks)
    b = backend.embed(crops.copy(), masks.copy())
    np.testing.assert_array_equal(a.image, b.image)
    np.testing.assert_array_equal(a.patches, b.patches)
    for i in (0, 3, 6):
        one = backend.embed(crops[i : i + 1], masks[i : i + 1])
        np.testing.assert_array_equal(one.image[0], a.image[i])
        np.testing.assert_array_equal(one.patches[0], a.patches[i])
        np.testing.assert_array_equal(one.patch_valid[0], a.patch_valid[i])


def test_chunking_does_not_change_results():
    crops, masks = batch(range(5))
    a = HandcraftedBackend(batch_chunk=2).embed(crops, masks)
    b = HandcraftedBackend(batch_chunk=32).embed(crops, masks)
    np.testing.assert_array_equal(a.image, b.image)
    np.testing.assert_array_equal(a.patches, b.patches)


def test_threaded_chunks_give_the_serial_bits():
    crops, masks = batch(range(7))
    serial = HandcraftedBackend(batch_chunk=2, threads=1).embed(crops, masks)
    threaded = HandcraftedBackend(batch_chunk=2, threads=3).embed(crops, masks)
    np.testing.assert_array_equal(serial.image, threaded.image)
    np.testing.assert_array_equal(serial.patches, threaded.patches)
    np.testing.assert_array_equal(serial.patch_valid, threaded.patch_valid)
    with pytest.raises(ValueError, match="threads"):
        HandcraftedBackend(threads=0)


def test_thread_safe(backend):
    crops, masks = batch(range(4))
    ref = backend.embed(crops, masks)
    with ThreadPoolExecutor(max_workers=4) as pool:
        outs = list(pool.map(lambda _: backend.embed(crops, masks), range(8)))
    for o in outs:
        np.testing.assert_array_equal(o.image, ref.image)
        np.testing.assert_array_equal(o.patches, ref.patches)


def test_empty_batch_and_degenerate_masks(backend):
    e = backend.embed(np.zeros((0, S, S, 3), np.uint8), np.zeros((0, S, S), bool))
    assert e.image.shape == (0, backend.embed_dim) and e.patches.shape == (0, 256, backend.embed_dim)
    crops = np.zeros((3, S, S, 3), np.uint8)
    masks = np.zeros((3, S, S), bool)
    masks[1] = True
    masks[2, 100, 100] = True  # a single pixel
    e = backend.embed(crops, masks)  # black crop, empty / full / 1 px masks
    assert np.all(np.isfinite(e.image)) and np.all(np.isfinite(e.patches))
    np.testing.assert_allclose(np.linalg.norm(e.image, axis=1), 1.0, atol=1e-5)
    assert not e.patch_valid[0].any() and e.patch_valid[1].all()


@pytest.mark.parametrize(
    "crops, masks, needle",
    [
        (np.zeros((2, 224, 224), np.uint8), np.zeros((2, 224, 224), bool), "(2, 224, 224)"),
        (np.zeros((2, 112, 112, 3), np.uint8), np.zeros((2, 112, 112), bool), "(2, 112, 112, 3)"),
        (np.zeros((2, 224, 224, 3), np.float32), np.zeros((2, 224, 224), bool), "float32"),
        (np.zeros((2, 224, 224, 3), np.uint8), np.zeros((3, 224, 224), bool), "(3, 224, 224)"),
        (np.zeros((2, 224, 224, 3), np.uint8), np.zeros((2, 224, 224), np.uint8), "uint8"),
    ],
)
def test_rejects_bad_inputs(backend, crops, masks, needle):
    with pytest.raises(ValueError) as err:
        backend.embed(crops, masks)
    assert needle in str(err.value)


def test_config_validation():
    with pytest.raises(ValueError):
        HandcraftedConfig(patch_coverage=0.0)
    with pytest.raises(ValueError):
        HandcraftedConfig(work_factor=3)
    with pytest.raises(ValueError):
        HandcraftedConfig(image_weights={"colour": -1.0})
    with pytest.raises(ValueError):
        HandcraftedBackend(patch_weights={"nonsense": 1.0})
    with pytest.raises(TypeError):
        HandcraftedBackend(no_such_option=1)
    cfg = HandcraftedConfig(patch_coverage=0.5)
    assert HandcraftedBackend(cfg).config.patch_coverage == 0.5
    assert HandcraftedBackend(cfg, batch_chunk=4).config == HandcraftedConfig(patch_coverage=0.5, batch_chunk=4)


def cos(a, b):
    return float(a @ b)


def test_brightness_invariance_and_identity(backend):
    """Scaling the object's brightness changes the image vector far less than changing the object."""
    crops, masks = batch(range(8))
    dark = crops.copy()
    dark[masks] = (dark[masks].astype(np.float32) * 0.6).astype(np.uint8)
    e, d = backend.embed(crops, masks), backend.embed(dark, masks)
    same = np.array([cos(e.image[i], d.image[i]) for i in range(8)])
    other = np.array([[cos(e.image[i], d.image[j]) for j in range(8) if j != i] for i in range(8)])
    assert np.all(same > other.max(axis=1))
    assert same.min() > 0.9


def rotate(crop: np.ndarray, mask: np.ndarray, deg: float, scale: float = 0.8):
    """Rotate a crop about its centre (background filled with the corner colour)."""
    A = cv2.getRotationMatrix2D((111.5, 111.5), deg, scale)
    bg = tuple(int(v) for v in crop[0, 0])
    img = cv2.warpAffine(crop, A, (S, S), flags=cv2.INTER_LINEAR, borderValue=bg)
    m = cv2.warpAffine(mask.astype(np.uint8) * 255, A, (S, S), flags=cv2.INTER_LINEAR) >= 128
    return img, m


def patch_score(a, av, b, bv) -> float:
    """S_p: mean over a's valid patches of the best cosine with b's valid patches."""
    return float((a[av] @ b[bv].T).max(axis=1).mean())


def test_quarter_turn_is_exactly_invariant(backend):
    """np.rot90 permutes pixels and patches exactly; with canonical_roll (default) the image
    vector stays the same and each patch vector moves with its patch."""
    crops, masks = batch(range(6))
    rc, rm = np.rot90(crops, 1, axes=(1, 2)).copy(), np.rot90(masks, 1, axes=(1, 2)).copy()
    e, r = backend.embed(crops, masks), backend.embed(rc, rm)
    np.testing.assert_allclose(np.einsum("bc,bc->b", e.image, r.image), 1.0, atol=1e-4)
    moved = np.rot90(np.arange(256).reshape(16, 16), 1).ravel()  # original patch now at each place
    np.testing.assert_array_equal(r.patch_valid, e.patch_valid[:, moved])
    own = np.einsum("bpc,bpc->bp", r.patches, e.patches[:, moved])[r.patch_valid]
    assert own.min() > 0.999


def test_in_plane_rotation_robust_but_views_distinct():
    """A 30 degree turn (and 0.8 scale) keeps image vectors and S_p high for the same crop,
    above S_p with any other crop; canonical_roll is what makes patch matching survive it."""
    crops, masks = batch(range(8))
    pairs = [rotate(c, m, 30.0) for c, m in zip(crops, masks)]
    rc, rm = np.stack([p[0] for p in pairs]), np.stack([p[1] for p in pairs])
    sp_self = {}
    for canonical in (True, False):
        be = HandcraftedBackend(canonical_roll=canonical)
        e, r = be.embed(crops, masks), be.embed(rc, rm)
        M = np.array([[patch_score(r.patches[i], r.patch_valid[i], e.patches[j], e.patch_valid[j]) for j in range(8)] for i in range(8)])
        sp_self[canonical] = M.diagonal()
        if canonical:
            assert np.einsum("bc,bc->b", e.image, r.image).min() > 0.98
            assert np.all(M.argmax(axis=1) == np.arange(8))
    assert np.all(sp_self[True] > sp_self[False])
    assert sp_self[True].min() > 0.9


def test_untextured_cad_warning_only_for_grey_cad_with_the_weight_free_backend():
    from zeropose.visual import untextured_cad_warning

    assert untextured_cad_warning(True, "handcrafted") is None
    assert untextured_cad_warning(False, "dinov2") is None
    text = untextured_cad_warning(False, "handcrafted")
    assert "no colours or texture" in text and "dinov2" in text


def _flat_crop(seed: int, colour) -> tuple[np.ndarray, np.ndarray]:
    """One polygon of a single flat colour on black: (224, 224, 3) uint8, (224, 224) bool."""
    rng = np.random.default_rng(seed)
    mask = np.zeros((S, S), np.uint8)
    ang = np.sort(rng.uniform(0, 2 * np.pi, 5))
    pts = np.stack([112 + 90 * np.cos(ang), 112 + 70 * np.sin(ang)], 1).astype(np.int32)
    cv2.fillPoly(mask, [pts], 1)
    img = np.zeros((S, S, 3), np.uint8)
    img[mask > 0] = colour
    return img, mask > 0


@pytest.mark.parametrize("seed", range(3))
def test_colour_free_ignores_the_hue_of_a_flat_part(backend, seed):
    """The same shape in red, blue and grey: colour-free vectors agree, full ones do not; the
    colour dims are zero and every vector has unit norm."""
    crops, masks = zip(*(_flat_crop(seed, c) for c in ((200, 40, 40), (40, 60, 200), (128, 128, 128))))
    full = backend.embed(np.stack(crops), np.stack(masks))
    free = backend.colour_free(full)
    keep_image, keep_patch = backend._non_colour_dims()
    assert 0 < keep_image.sum() < len(keep_image) and 0 < keep_patch.sum() < len(keep_patch)
    assert np.all(free.image[:, keep_image == 0] == 0) and np.all(free.patches[..., keep_patch == 0] == 0)
    np.testing.assert_allclose(np.linalg.norm(free.image, axis=1), 1.0, atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(free.patches, axis=2), 1.0, atol=1e-5)
    np.testing.assert_array_equal(free.patch_valid, full.patch_valid)
    for i, j in ((0, 1), (0, 2), (1, 2)):
        assert float(free.image[i] @ free.image[j]) > 0.98
        assert float(full.image[i] @ full.image[j]) < float(free.image[i] @ free.image[j]) - 0.05
    # embeddings whose colour blocks were already zero do not move
    again = backend.colour_free(free)
    np.testing.assert_allclose(again.image, free.image, atol=1e-6)
