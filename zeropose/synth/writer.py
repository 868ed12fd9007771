"""Deterministic writing of BOP files: JSON laid out like ``bop_toolkit``'s ``save_json``, PNGs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from zeropose.geometry.checks import check_shape


def _dumps(value) -> str:
    return json.dumps(value, sort_keys=True)


def write_json(path: str | Path, content) -> Path:
    """Write a dict (one ``"key": value`` per line, integer keys in numeric order) or a list (one
    element per line) as JSON."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(content, dict):
        keys = sorted(content, key=lambda k: (0, int(k), "") if str(k).lstrip("-").isdigit() else (1, 0, str(k)))
        body = ",\n".join(f"  {json.dumps(str(k))}: {_dumps(content[k])}" for k in keys)
        text = "{\n" + body + "\n}\n"
    elif isinstance(content, list):
        text = "[\n" + ",\n".join(f"  {_dumps(v)}" for v in content) + "\n]\n"
    else:
        raise ValueError(f"content must be a dict or list, got {type(content).__name__}")
    path.write_text(text, encoding="utf-8")
    return path


def _imwrite(path: Path, img: np.ndarray) -> Path:
    import cv2

    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), img, [cv2.IMWRITE_PNG_COMPRESSION, 1]):
        raise OSError(f"could not write {path}")
    return path


def write_rgb(path: str | Path, rgb: np.ndarray) -> Path:
    """Write ``rgb`` (H, W, 3) uint8 RGB as PNG."""
    img = check_shape("rgb", rgb, (None, None, 3))
    if img.dtype != np.uint8:
        raise ValueError(f"rgb must be uint8, got {img.dtype}")
    return _imwrite(Path(path), np.ascontiguousarray(img[:, :, ::-1]))


def quantize_depth(depth_mm: np.ndarray, depth_scale: float) -> np.ndarray:
    """(H, W) float mm -> (H, W) uint16 in units of ``depth_scale`` mm (rounded; values that do
    not fit 16 bits become 0 = missing)."""
    d = check_shape("depth_mm", depth_mm, (None, None)).astype(np.float64)
    q = np.round(d / float(depth_scale))
    q[(q > 65535) | ~np.isfinite(q) | (q < 0)] = 0
    return q.astype(np.uint16)


def write_depth(path: str | Path, depth_units: np.ndarray) -> Path:
    """Write ``depth_units`` (H, W) uint16 as a 16-bit PNG."""
    d = check_shape("depth_units", depth_units, (None, None))
    if d.dtype != np.uint16:
        raise ValueError(f"depth must be uint16, got {d.dtype}")
    return _imwrite(Path(path), d)


def write_mask(path: str | Path, mask: np.ndarray) -> Path:
    """Write ``mask`` (H, W) bool as an 8-bit PNG (255 = on)."""
    m = check_shape("mask", mask, (None, None))
    return _imwrite(Path(path), m.astype(np.uint8) * 255)


__all__ = ["write_json", "write_rgb", "quantize_depth", "write_depth", "write_mask"]
