"""Properties of the sensor depth model."""

from __future__ import annotations

import numpy as np
import pytest

from zeropose.synth import DepthNoiseConfig, degrade_depth, depth_edges, grazing_angles_deg, projector_shadow

K = np.array([[600.0, 0.0, 159.5], [0.0, 600.0, 119.5], [0.0, 0.0, 1.0]])
H, W = 240, 320
NO_DROPS = dict(edge_drop_prob=0.0, shadow_baseline_mm=0.0, dark_drop_prob=0.0, grazing_drop_prob=0.0, blobs=(0, 0))
QUIET = DepthNoiseConfig(**NO_DROPS)


def _plane(z: float) -> np.ndarray:
    return np.full((H, W), z, dtype=np.float32)


def test_axial_noise_std_follows_the_quadratic_model_and_grows_with_depth():
    stds = []
    for z in (500.0, 1000.0, 1500.0):
        out = degrade_depth(_plane(z), K, None, QUIET, np.random.default_rng(0))
        assert np.all(out > 0)
        std = float(np.std(out - z))
        expect = QUIET.sigma_const_mm + QUIET.sigma_quad * z**2
        assert std == pytest.approx(expect, rel=0.05)
        stds.append(std)
    assert stds[0] < stds[1] < stds[2]


def test_disabled_noise_returns_the_exact_depth():
    d = np.random.default_rng(1).uniform(400, 900, (H, W)).astype(np.float32)
    out = degrade_depth(d, K, None, DepthNoiseConfig(enabled=False), np.random.default_rng(0))
    np.testing.assert_array_equal(out, d)


def _step() -> np.ndarray:
    d = _plane(900.0)
    d[:, W // 2 :] = 600.0
    return d


def test_missing_pixels_appear_at_depth_edges():
    d = _step()
    edges = depth_edges(d, 15.0)
    assert edges[:, W // 2 - 1].all() and edges[:, W // 2].all()
    assert edges.sum() == 2 * H
    cfg = DepthNoiseConfig(**{**NO_DROPS, "edge_drop_prob": 1.0}, lateral_px=0.0)
    out = degrade_depth(d, K, None, cfg, np.random.default_rng(0))
    assert np.all(out[:, W // 2 - 1 : W // 2 + 1] == 0)
    far = np.ones((H, W), bool)
    far[:, W // 2 - 3 : W // 2 + 3] = False
    assert np.all(out[far] > 0)
    # default probability: holes concentrate at the edge
    out = degrade_depth(d, K, None, DepthNoiseConfig(blobs=(0, 0), shadow_baseline_mm=0.0), np.random.default_rng(0))
    near_edge = (out[:, W // 2 - 1 : W // 2 + 1] == 0).mean()
    assert near_edge > 0.3 and (out[far] == 0).mean() < 0.01


def test_projector_shadow_has_the_stereo_width():
    d = _plane(1000.0)
    d[80:160, 120:200] = 700.0  # a box in front
    b = 50.0
    shadow = projector_shadow(d, K, b)
    width = K[0, 0] * b * (1 / 700.0 - 1 / 1000.0)  # disparity difference in px
    row = shadow[120]
    cols = np.flatnonzero(row)
    assert cols.max() < 120  # left of the foreground object, on the background
    assert abs(len(cols) - width) <= 1.0
    assert not shadow[:70].any() and not shadow[170:].any()
    assert not projector_shadow(d, K, 0.0).any()


def test_grazing_angle_of_tilted_planes_and_their_dropout():
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    x = (u - K[0, 2]) / K[0, 0]
    for tilt in (20.0, 80.0):
        # plane through (0, 0, 800) with normal tilted about the camera y axis: z = 800 + tan(tilt) * X
        t = np.tan(np.radians(tilt))
        den = 1.0 - t * x
        z = np.where(den > 0.05, 800.0 / np.maximum(den, 0.05), 0.0)  # the plane seen in front of the camera
        ang = grazing_angles_deg(z.astype(np.float32), K)
        centre = ang[H // 2 - 5 : H // 2 + 5, W // 2 - 5 : W // 2 + 5]
        assert np.allclose(centre, tilt, atol=1.5)
        cfg = DepthNoiseConfig(**{**NO_DROPS, "grazing_drop_prob": 1.0}, lateral_px=0.0)
        out = degrade_depth(z.astype(np.float32), K, None, cfg, np.random.default_rng(0))
        inner = out[5:-5, W // 2 - 20 : W // 2 + 20]
        assert (inner == 0).all() if tilt > cfg.grazing_deg else (inner > 0).all()


def test_dark_surfaces_lose_depth():
    d = _plane(700.0)
    lum = np.full((H, W), 0.8, np.float32)
    lum[:, : W // 2] = 0.0
    cfg = DepthNoiseConfig(**{**NO_DROPS, "dark_drop_prob": 0.8}, lateral_px=0.0)
    out = degrade_depth(d, K, lum, cfg, np.random.default_rng(0))
    assert (out[:, : W // 2] == 0).mean() == pytest.approx(0.8, abs=0.03)
    assert (out[:, W // 2 :] == 0).mean() == 0.0


def test_same_generator_state_gives_same_depth_and_shapes_are_checked():
    d = _step()
    a = degrade_depth(d, K, None, DepthNoiseConfig(), np.random.default_rng(5))
    b = degrade_depth(d, K, None, DepthNoiseConfig(), np.random.default_rng(5))
    c = degrade_depth(d, K, None, DepthNoiseConfig(), np.random.default_rng(6))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    with pytest.raises(ValueError, match=r"got \(3, 4, 5\)"):
        degrade_depth(np.zeros((3, 4, 5), np.float32), K, None, DepthNoiseConfig(), np.random.default_rng(0))
