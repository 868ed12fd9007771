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
