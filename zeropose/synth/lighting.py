"""Random per-image lighting: colour temperature, intensity, ambient level, extra point lights."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from zeropose.geometry.checks import check_shape
from zeropose.synth.config import LightingConfig


def kelvin_to_rgb(kelvin: float) -> np.ndarray:
    """(3,) float64 RGB in [0, 1] (max channel 1) of a black body at ``kelvin`` (1000..40000 K),
    after Tanner Helland's fit."""
    if not 1000.0 <= kelvin <= 40000.0:
        raise ValueError(f"kelvin must be in [1000, 40000], got {kelvin}")
    t = kelvin / 100.0
    if t <= 66:
        r = 255.0
        g = 99.4708025861 * np.log(t) - 161.1195681661
        b = 0.0 if t <= 19 else 138.5177312231 * np.log(t - 10) - 305.0447927307
    else:
        r = 329.698727446 * (t - 60) ** -0.1332047592
        g = 288.1221695283 * (t - 60) ** -0.0755148492
        b = 255.0
    rgb = np.clip(np.array([r, g, b], dtype=np.float64), 0.0, 255.0) / 255.0
    return rgb / rgb.max()


@dataclass(frozen=True)
class Lighting:
    """Lights of one image: colour (3,) float64 in [0, 1], intensity, ambient level, and
    extra point-light positions ``extra_positions_world`` (L, 3) float64 mm (world frame)."""

    color: np.ndarray
    intensity: float
    ambient: float
    extra_positions_world: np.ndarray

    def light_poses_in(self, cam_from_world: np.ndarray) -> list[np.ndarray]:
        """Extra light poses (4, 4) in the camera frame of ``cam_from_world`` (4, 4)."""
        T = check_shape("cam_from_world", cam_from_world, (4, 4))
        poses = []
        for p in self.extra_positions_world:
            P = np.eye(4)
            P[:3, 3] = T[:3, :3] @ p + T[:3, 3]
            poses.append(P)
        return poses


def sample_lighting(cfg: LightingConfig, center: np.ndarray, rng: np.random.Generator) -> Lighting:
    """Draw a ``Lighting`` around the scene ``center`` (3,) mm (extra lights 0.5..1.5 m above it)."""
    center = check_shape("center", np.asarray(center, dtype=np.float64), (3,))
    color = kelvin_to_rgb(float(rng.uniform(*cfg.color_temperature_k)))
    n = int(rng.integers(cfg.extra_lights[0], cfg.extra_lights[1] + 1))
    pos = center + np.stack([rng.uniform(-1000, 1000, n), rng.uniform(-1000, 1000, n), rng.uniform(500, 1500, n)], axis=1)
    return Lighting(color, float(rng.uniform(*cfg.intensity)), float(rng.uniform(*cfg.ambient)), pos.reshape(n, 3))


__all__ = ["kelvin_to_rgb", "Lighting", "sample_lighting"]
