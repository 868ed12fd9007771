"""Fit measures: one shared z-buffer (PosedModel) gives the same figures as computing each alone."""

import numpy as np
import pytest

from zeropose.geometry import random_rotation
from zeropose.pipeline.fit import depth_fit, depth_residual, model_silhouette, pose_model, silhouette_support
from zeropose.pipeline.verify import colour_agreement

K = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])


def _sphere_scene(seed: int):
    """A sampled sphere (r 50 mm) posed at ~500 mm and the exact depth image it would give."""
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(3000, 3))
    pts = (50.0 * v / np.linalg.norm(v, axis=1, keepdims=True)).astype(np.float32)
    T = np.eye(4)
    T[:3, :3] = random_rotation(rng)
    T[:3, 3] = [rng.uniform(-40, 40), rng.uniform(-40, 40), 500.0]
    H, W = 480, 640
    vv, uu = np.mgrid[0:H, 0:W]
    x, y = (uu - K[0, 2]) / K[0, 0], (vv - K[1, 2]) / K[1, 1]
    c = T[:3, 3]
    # ray-sphere intersection: |s d - c| = 50, d = (x, y, 1)
    a, b, cc = x**2 + y**2 + 1, -2 * (x * c[0] + y * c[1] + c[2]), c @ c - 50.0**2
    disc = b**2 - 4 * a * cc
    depth = np.where(disc > 0, (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a), 0.0).astype(np.float32)
    return pts, T, depth


@pytest.mark.parametrize("seed", [0, 1])
def test_shared_projection_gives_identical_measures(seed):
    pts, T, depth = _sphere_scene(seed)
    posed = pose_model(T, pts, (640, 480), K, 5.0)
    assert depth_fit(T, pts, depth, K, 5.0) == depth_fit(T, pts, depth, K, 5.0, posed=posed) > 0.9
    assert depth_residual(T, pts, depth, K, 5.0) == depth_residual(T, pts, depth, K, 5.0, posed=posed) < 0.1
    mask = depth > 0
    assert silhouette_support(T, pts, depth, K, 5.0, mask=mask) == silhouette_support(T, pts, depth, K, 5.0, mask=mask, posed=posed)
    rgb = np.zeros((480, 640, 3), np.uint8)
    rgb[..., 0] = np.clip(depth - 440, 0, 255).astype(np.uint8)  # colour follows depth
    colours = np.zeros((len(pts), 3), np.uint8)
    colours[:, 0] = np.clip(pts @ T[2, :3] + T[2, 3] - 440, 0, 255).astype(np.uint8)
    a = colour_agreement(T, pts, colours, rgb, depth, K, 5.0)
    assert a == colour_agreement(T, pts, colours, rgb, depth, K, 5.0, posed=posed) > 0.9


def test_posed_model_of_another_pose_is_refused():
    pts, T, depth = _sphere_scene(2)
    posed = pose_model(T, pts, (640, 480), K, 5.0)
    T2 = T.copy()
    T2[0, 3] += 1.0
    with pytest.raises(ValueError, match="another cam_from_model"):
        depth_fit(T2, pts, depth, K, 5.0, posed=posed)
    with pytest.raises(ValueError, match="points"):
        depth_fit(T, pts[:10], depth, K, 5.0, posed=posed)


def _two_tone_sphere(seed: int, shading: bool):
    """The sphere scene with a model coloured red on its x > 0 half and green elsewhere, and
    the image it would give (each pixel the colour of the model point it sees, optionally
    shaded by a light from the camera: brightness ~ cos of the surface normal's angle)."""
    pts, T, depth = _sphere_scene(seed)
    red, green = np.array([200, 40, 30], np.float64), np.array([40, 180, 50], np.float64)
    colours = np.where(pts[:, :1] > 0, red, green).astype(np.uint8)
    H, W = depth.shape
    vv, uu = np.mgrid[0:H, 0:W]
    cam = np.stack([(uu - K[0, 2]) / K[0, 0] * depth, (vv - K[1, 2]) / K[1, 1] * depth, depth], axis=-1)
    model = (cam - T[:3, 3]) @ T[:3, :3]  # camera -> model frame (R^T (p - t))
    rgb = np.where(model[..., :1] > 0, red, green)
    if shading:
        normal_z = np.abs(model @ T[:3, :3].T / 50.0)[..., 2]  # |n . view axis|: the camera's light
        rgb = rgb * (0.25 + 0.75 * normal_z[..., None])
    rgb[depth <= 0] = 0
    return pts, T, depth, colours, rgb.astype(np.uint8)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_colour_agreement_ignores_shading_and_sees_the_wrong_side(seed):
    """Chromaticity: the true pose agrees as well shaded as unshaded (brightness does not count),
    and the pose turned to put the other colour in view disagrees."""
    from zeropose.pipeline.verify import flips_about_center

    pts, T, depth, colours, flat = _two_tone_sphere(seed, shading=False)
    *_, shaded = _two_tone_sphere(seed, shading=True)
    a_flat = colour_agreement(T, pts, colours, flat, depth, K, 5.0)
    a_shaded = colour_agreement(T, pts, colours, shaded, depth, K, 5.0)
    assert a_flat > 0.95 and a_shaded > 0.95
    assert abs(a_flat - a_shaded) < 0.05
    # a sphere turned 180 degrees about z fits the depth as well, with red and green swapped
    turned = T @ flips_about_center(np.zeros(3))[2]
    assert colour_agreement(turned, pts, colours, shaded, depth, K, 5.0) < -0.9


def test_colour_agreement_of_flat_colours_is_zero():
    pts, T, depth, colours, rgb = _two_tone_sphere(3, shading=True)
    grey = np.full_like(colours, 128)
    assert colour_agreement(T, pts, grey, rgb, depth, K, 5.0) == 0.0


def test_chromaticity_ignores_brightness_and_checks_shape():
    from zeropose.pipeline.verify import chromaticity

    c = np.array([[200, 100, 50], [100, 50, 25]], np.uint8)
    ch = chromaticity(c)
    # the same hue at half the brightness: the same ratios up to the dark damping (+30)
    assert np.allclose(ch[0] * (350 + 30) / 350, ch[1] * (175 + 30) / 175)
    assert np.all(chromaticity(np.zeros((1, 3), np.uint8)) == 0.0)
    with pytest.raises(ValueError, match=r"colours must have shape \(N, 3\), got \(3,\)"):
        chromaticity(np.array([1, 2, 3]))


@pytest.mark.parametrize("seed", [0, 1])
def test_model_silhouette_is_the_posed_outline_silhouette_support_judges(seed):
    pts, T, depth = _sphere_scene(seed)
    posed = pose_model(T, pts, (640, 480), K, 5.0)
    sil = model_silhouette(posed, (640, 480))
    truth = depth > 0
    assert sil.shape == (480, 640) and sil.dtype == bool
    assert (sil & truth).sum() / (sil | truth).sum() > 0.95  # the sphere's disc
    half = truth & (np.arange(640)[None, :] < np.flatnonzero(truth.any(axis=0)).mean())  # its left half
    m = half | np.roll(truth, 200, axis=1)  # and a disc beside it
    _, coverage = silhouette_support(T, pts, depth, K, 5.0, mask=m, posed=posed)
    assert coverage == pytest.approx((m & sil).sum() / m.sum())
    with pytest.raises(ValueError, match="larger image than size"):
        model_silhouette(posed, (320, 240))


@pytest.mark.parametrize("seed", [0, 1])
def test_depth_residual_grows_with_the_depth_error_inside_the_tolerance(seed):
    """Moved away along the optical axis by d < tol, every judged point is about d too far: the
    residual rises by about d / tol while the depth fit stays 1 (it cannot see the move)."""
    pts, T, depth = _sphere_scene(seed)
    tol = 10.0
    base = depth_residual(T, pts, depth, K, tol)
    last = base
    for d in (2.0, 4.0, 6.0, 8.0):
        moved = T.copy()
        moved[:3, 3] *= 1.0 + d / T[2, 3]  # along the ray to the centre: every depth about d larger
        r = depth_residual(moved, pts, depth, K, tol)
        assert depth_fit(moved, pts, depth, K, tol) > 0.95
        assert r > last
        assert r - base == pytest.approx(d / tol, abs=0.06)
        last = r


def test_depth_residual_without_anything_to_judge_is_one_and_checks_tol():
    pts, T, depth = _sphere_scene(4)
    assert depth_residual(T, pts, np.zeros_like(depth), K, 5.0) == 1.0
    behind = T.copy()
    behind[2, 3] = -1000.0  # behind the camera: nothing visible
    assert depth_residual(behind, pts, depth, K, 5.0) == 1.0
    with pytest.raises(ValueError, match="tol_mm must be > 0, got 0.0"):
        depth_residual(T, pts, depth, K, 0.0)
