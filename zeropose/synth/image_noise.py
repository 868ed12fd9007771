"""Camera-like degradation of a rendered colour image: white balance, gamma, blur, noise."""

from __future__ import annotations

import numpy as np

from zeropose.geometry.checks import check_shape
from zeropose.synth.config import ImageNoiseConfig


def luminance(rgb: np.ndarray) -> np.ndarray:
    """(H, W) float32 Rec.601 luma in [0, 1] of ``rgb`` (H, W, 3) uint8."""
    img = check_shape("rgb", rgb, (None, None, 3)).astype(np.float32)
    return (img @ np.array([0.299, 0.587, 0.114], dtype=np.float32)) / 255.0


def degrade_rgb(rgb: np.ndarray, cfg: ImageNoiseConfig, rng: np.random.Generator) -> np.ndarray:
    """Sensor-like copy of ``rgb`` (H, W, 3) uint8 -> (H, W, 3) uint8.

    Per image: channel gains (white balance), gamma, Gaussian blur, then signal-dependent
    (shot) plus constant Gaussian noise, rounded and clipped.
    """
    import cv2

    img = check_shape("rgb", rgb, (None, None, 3))
    if img.dtype != np.uint8:
        raise ValueError(f"rgb must be uint8, got {img.dtype}")
    if not cfg.enabled:
        return img.copy()
    x = img.astype(np.float32) / 255.0
    gains = 1.0 + rng.uniform(-cfg.white_balance, cfg.white_balance, 3)
    x = np.clip(x * gains.astype(np.float32), 0.0, 1.0) ** np.float32(1.0 / rng.uniform(*cfg.gamma))
    sigma_blur = float(rng.uniform(*cfg.blur_sigma_px))
    if sigma_blur >= 0.2:
        x = cv2.GaussianBlur(x, (0, 0), sigma_blur)
    sigma = float(rng.uniform(*cfg.noise_sigma)) / 255.0
    std = np.sqrt(sigma**2 + (cfg.shot_noise * sigma) * x)  # shot noise grows with the signal
    x = x + std * rng.standard_normal(x.shape, dtype=np.float32)
    return np.clip(np.round(x * 255.0), 0, 255).astype(np.uint8)


__all__ = ["luminance", "degrade_rgb"]
