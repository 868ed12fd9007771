"""Colour-image degradation, lighting, cameras and primitives."""

from __future__ import annotations

import numpy as np
import pytest

from zeropose.synth import CameraConfig, ImageNoiseConfig, degrade_rgb, kelvin_to_rgb
from zeropose.synth.camera import fit_distance, sample_camera, sample_intrinsics
from zeropose.synth.primitives import make_bin, make_distractor, make_table


def test_colour_temperature_runs_from_warm_to_cold():
    warm, day, cold = kelvin_to_rgb(2700.0), kelvin_to_rgb(6600.0), kelvin_to_rgb(12000.0)
    assert warm[0] == 1.0 and warm[2] < 0.6
    np.testing.assert_allclose(day, 1.0, atol=0.03)
    assert cold[2] == 1.0 and cold[0] < 0.9
    with pytest.raises(ValueError):
        kelvin_to_rgb(500.0)


def test_rgb_degradation_is_seeded_noisy_and_keeps_the_mean():
    img = np.full((60, 80, 3), 128, np.uint8)
    img[:, 40:] = 30
    cfg = ImageNoiseConfig(gamma=(1.0, 1.0), white_balance=0.0)
    a = degrade_rgb(img, cfg, np.random.default_rng(0))
    b = degrade_rgb(img, cfg, np.random.default_rng(0))
    np.testing.assert_array_equal(a, b)
    assert a.dtype == np.uint8 and a.shape == img.shape
    assert np.abs(a.astype(float).mean() - img.astype(float).mean()) < 1.5
    assert a[:, :30].std() > 0.5  # noise present
    np.testing.assert_array_equal(degrade_rgb(img, ImageNoiseConfig(enabled=False), np.random.default_rng(0)), img)
    with pytest.raises(ValueError, match=r"got \(60, 80\)"):
        degrade_rgb(img[..., 0], cfg, np.random.default_rng(0))


@pytest.mark.parametrize("seed", range(5))
def test_cameras_look_at_the_scene_from_above_within_the_configured_ranges(seed):
    cfg = CameraConfig()
    rng = np.random.default_rng(seed)
    K = sample_intrinsics(cfg, rng)
    assert cfg.focal_px[0] <= K[0, 0] <= cfg.focal_px[1] and abs(K[1, 1] / K[0, 0] - 1) < 0.02
    center = np.array([10.0, -20.0, 30.0])
    T = sample_camera(center, 200.0, K, cfg, rng)
    R, t = T[:3, :3], T[:3, 3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    eye = -R.T @ t
    d = np.linalg.norm(eye - center)
    assert cfg.distance_mm[0] - 60 <= d <= cfg.distance_mm[1] + 60
    elevation = np.degrees(np.arcsin((eye - center)[2] / d))
    assert cfg.elevation_deg[0] - 5 <= elevation <= 90.0
    c = R @ center + t  # the centre projects near the principal point
    assert c[2] > 0 and np.hypot(K[0, 0] * c[0] / c[2] + K[0, 2] - 320, K[1, 1] * c[1] / c[2] + K[1, 2] - 240) < 80


def test_fit_distance_scales_with_radius():
    K = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])
    cfg = CameraConfig()
    assert fit_distance(200.0, K, cfg) == pytest.approx(2 * fit_distance(100.0, K, cfg))
    assert fit_distance(100.0, K, cfg) == pytest.approx(cfg.fit_margin * 100.0 * 600.0 / 240.0)


def test_primitives_have_colours_and_expected_sizes():
    rng = np.random.default_rng(0)
    for _ in range(8):
        m = make_distractor(rng, (30.0, 120.0))
        assert 29.0 <= float(np.ptp(m.vertices, axis=0).max()) <= 121.0
        assert m.visual.face_colors.shape == (len(m.faces), 4)
    table = make_table(500.0, rng)
    assert np.allclose(table.vertices[:, 2], 0.0) and np.isclose(np.ptp(table.vertices[:, 0]), 1000.0)
    assert np.all(table.face_normals[:, 2] > 0.99)  # faces up, towards the cameras
    b = make_bin(200.0, 150.0, 80.0, rng)
    assert np.isclose(b.vertices[:, 2].max(), 80.0) and np.isclose(b.vertices[:, 2].min(), -12.0)


def _lighting(**kw):
    from zeropose.synth.lighting import Lighting

    base = dict(ambient=0.2, ambient_color=np.ones(3), key_direction=np.array([0.0, 0.0, 1.0]), key_intensity=0.6,
                key_color=np.ones(3), head_intensity=0.0, point_positions=np.zeros((0, 3)), point_intensities=np.zeros(0),
                point_colors=np.zeros((0, 3)), specular=0.0, shininess=16.0)
    base.update(kw)
    return Lighting(**base)


def test_normals_from_depth_of_a_tilted_plane_and_across_a_step():
    from zeropose.synth.shading import normals_from_depth

    K = np.array([[300.0, 0, 79.5], [0, 300.0, 59.5], [0, 0, 1]])
    v, u = np.mgrid[0:120, 0:160].astype(np.float64)
    x = (u - K[0, 2]) / K[0, 0]
    t = np.tan(np.radians(30.0))
    z = (600.0 / (1.0 - t * x)).astype(np.float32)  # plane Z = 600 + tan(30) X
    z[:, 100:] = (500.0 / (1.0 - t * x))[:, 100:]  # a step: the right part is the parallel plane Z = 500 + tan(30) X
    n = normals_from_depth(z, K)
    expect = np.array([t, 0.0, -1.0]) / np.hypot(t, 1.0)  # facing the camera
    np.testing.assert_allclose(n[5:-5, 5:-5][:, [0, 50, 94, 95, 96, 140]].reshape(-1, 3) @ expect, 1.0, atol=2e-3)


def test_shading_is_lambertian_with_ambient_and_black_background():
    from zeropose.synth.shading import shade

    K = np.array([[300.0, 0, 79.5], [0, 300.0, 59.5], [0, 0, 1]])
    depth = np.full((120, 160), 800.0, np.float32)
    depth[:, :20] = 0.0
    albedo = np.full((120, 160, 3), 200, np.uint8)
    cam_from_world = np.diag([1.0, -1.0, -1.0, 1.0])  # looking down the world -z axis
    cam_from_world[2, 3] = 800.0
    out = shade(albedo, depth, K, _lighting(), cam_from_world)
    assert np.all(out[:, :20] == 0)
    np.testing.assert_allclose(out[60, 80], round(200 * (0.2 + 0.6)), atol=1)  # light straight on
    tilted = _lighting(key_direction=np.array([np.sin(np.radians(60)), 0.0, np.cos(np.radians(60))]))
    np.testing.assert_allclose(shade(albedo, depth, K, tilted, cam_from_world)[60, 80], round(200 * (0.2 + 0.6 * 0.5)), atol=1)
    warm = _lighting(key_color=np.array([1.0, 0.5, 0.25]))
    r, g, b = shade(albedo, depth, K, warm, cam_from_world)[60, 80].astype(int)
    assert r > g > b
