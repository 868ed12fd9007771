"""Random per-image lighting: a key light from a random direction above the scene, a camera
headlight, ambient light, extra point lights; each with its own colour temperature."""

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
    """Lights of one image (world frame, mm). Colours are (3,) float64 in [0, 1].

    ambient, ambient_color: uniform light level and colour.
    key_direction: (3,) unit vector from the scene towards the key (directional) light.
    key_intensity, key_color: its strength and colour.
    head_intensity: strength of a directional light along the camera's optical axis (key colour).
    point_positions: (L, 3) float64 extra point lights; point_intensities (L,), point_colors (L, 3);
      a point light's intensity is its irradiance at 1 m (falls off with distance squared).
    specular, shininess: Blinn-Phong highlight strength and exponent.
    """

    ambient: float
    ambient_color: np.ndarray
    key_direction: np.ndarray
    key_intensity: float
    key_color: np.ndarray
    head_intensity: float
    point_positions: np.ndarray
    point_intensities: np.ndarray
    point_colors: np.ndarray
    specular: float
    shininess: float

    def __post_init__(self) -> None:
        check_shape("key_direction", self.key_direction, (3,))
        n = len(self.point_positions)
        check_shape("point_positions", self.point_positions, (n, 3))
        check_shape("point_intensities", self.point_intensities, (n,))
        check_shape("point_colors", self.point_colors, (n, 3))

    def point_light_poses_in(self, cam_from_world: np.ndarray) -> list[np.ndarray]:
        """Point-light poses (4, 4) in the camera frame of ``cam_from_world`` (4, 4)."""
        T = check_shape("cam_from_world", cam_from_world, (4, 4))
        poses = []
        for p in self.point_positions:
            P = np.eye(4)
            P[:3, 3] = T[:3, :3] @ p + T[:3, 3]
            poses.append(P)
        return poses


def sample_lighting(cfg: LightingConfig, center: np.ndarray, rng: np.random.Generator) -> Lighting:
    """Draw a ``Lighting`` for a scene centred at ``center`` (3,) mm (point lights 0.5..1.5 m above it)."""
    center = check_shape("center", np.asarray(center, dtype=np.float64), (3,))

    def color() -> np.ndarray:
        return kelvin_to_rgb(float(rng.uniform(*cfg.color_temperature_k)))

    key_color = color()
    el = np.radians(float(rng.uniform(*cfg.key_elevation_deg)))
    az = float(rng.uniform(0.0, 2 * np.pi))
    key_dir = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    n = int(rng.integers(cfg.extra_lights[0], cfg.extra_lights[1] + 1))
    pos = center + np.stack([rng.uniform(-1000, 1000, n), rng.uniform(-1000, 1000, n), rng.uniform(500, 1500, n)], axis=1)
    return Lighting(
        ambient=float(rng.uniform(*cfg.ambient)),
        ambient_color=0.5 * (key_color + color()),
        key_direction=key_dir,
        key_intensity=float(rng.uniform(*cfg.key_intensity)),
        key_color=key_color,
        head_intensity=float(rng.uniform(*cfg.headlight)),
        point_positions=pos.reshape(n, 3),
        point_intensities=rng.uniform(*cfg.extra_intensity, size=n),
        point_colors=np.array([color() for _ in range(n)]).reshape(n, 3),
        specular=float(rng.uniform(*cfg.specular)),
        shininess=float(rng.uniform(*cfg.shininess)),
    )


__all__ = ["kelvin_to_rgb", "Lighting", "sample_lighting"]
