"""Deferred shading: light a rendered albedo image using normals recovered from exact depth.

Fast and deterministic whatever the number of lights (the lit GL path is neither), and lights
can come from any direction. No shadows, like the renderer's own lit mode. Works on (H, W)
float32 planes per vector component for speed.
"""

from __future__ import annotations

import numpy as np

from zeropose.geometry.checks import check_shape
from zeropose.synth.lighting import Lighting


def _planes(depth: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    H, W = depth.shape
    u = ((np.arange(W) - K[0, 2]) / K[0, 0]).astype(np.float32)
    v = ((np.arange(H) - K[1, 2]) / K[1, 1]).astype(np.float32)
    return u[None, :] * depth, v[:, None] * depth, depth


def _fwd_bwd(a: np.ndarray, axis: int) -> tuple[np.ndarray, np.ndarray]:
    """Forward and backward neighbour differences of ``a`` along ``axis`` (zero at the border)."""
    D = np.diff(a, axis=axis)
    f, b = np.zeros_like(a), np.zeros_like(a)
    if axis == 1:
        f[:, :-1], b[:, 1:] = D, D
    else:
        f[:-1], b[1:] = D, D
    return f, b


def _one_sided(comps, valid: np.ndarray, axis: int):
    """Derivative of the point planes along ``axis``: the forward or backward difference whose
    depth step is smaller, so differences do not straddle a depth discontinuity if avoidable."""
    pair = (valid[:, 1:] & valid[:, :-1]) if axis == 1 else (valid[1:] & valid[:-1])
    vf, vb = np.zeros_like(valid), np.zeros_like(valid)
    if axis == 1:
        vf[:, :-1], vb[:, 1:] = pair, pair
    else:
        vf[:-1], vb[1:] = pair, pair
    dzf, dzb = _fwd_bwd(comps[2], axis)
    use_f = vf & (~vb | (np.abs(dzf) <= np.abs(dzb)))
    use_b = vb & ~use_f
    out = []
    for i, c in enumerate(comps):
        f, b = (dzf, dzb) if i == 2 else _fwd_bwd(c, axis)
        out.append(f * use_f + b * use_b)
    return out


def _normals(X, Y, Z, valid):
    ax, ay, az = _one_sided((X, Y, Z), valid, 1)
    bx, by, bz = _one_sided((X, Y, Z), valid, 0)
    nx, ny, nz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
    rn = np.sqrt(X * X + Y * Y + Z * Z)
    rn = np.where(rn > 0, rn, np.float32(1.0))
    vx, vy, vz = -X / rn, -Y / rn, -Z / rn  # towards the camera
    nn = np.sqrt(nx * nx + ny * ny + nz * nz)
    ok = nn > 0
    nn = np.where(ok, nn, np.float32(1.0))
    nx, ny, nz = np.where(ok, nx / nn, vx), np.where(ok, ny / nn, vy), np.where(ok, nz / nn, vz)
    s = np.where(nx * vx + ny * vy + nz * vz < 0, np.float32(-1.0), np.float32(1.0)) * valid
    return (nx * s, ny * s, nz * s), (vx, vy, vz)


def normals_from_depth(depth_mm: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(H, W, 3) float32 unit normals (camera frame, facing the camera) of ``depth_mm`` (H, W)
    float mm (0 = missing) with intrinsics ``K`` (3, 3); where undefined, the normal faces the
    camera along the viewing ray; zero on missing pixels."""
    d = check_shape("depth_mm", depth_mm, (None, None)).astype(np.float32)
    K = check_shape("K", np.asarray(K, dtype=np.float64), (3, 3))
    X, Y, Z = _planes(d, K)
    n, _ = _normals(X, Y, Z, d > 0)
    return np.stack(n, axis=2)


def shade(albedo: np.ndarray, depth_mm: np.ndarray, K: np.ndarray, lighting: Lighting, cam_from_world: np.ndarray) -> np.ndarray:
    """Lit colour image (H, W, 3) uint8 from ``albedo`` (H, W, 3) uint8 and the exact
    ``depth_mm`` (H, W) float mm of the same render; ``K`` (3, 3); ``cam_from_world`` (4, 4)
    places the world-frame lights. Pixels without depth stay black."""
    a = check_shape("albedo", albedo, (None, None, 3))
    d = check_shape("depth_mm", depth_mm, a.shape[:2]).astype(np.float32)
    K = check_shape("K", np.asarray(K, dtype=np.float64), (3, 3))
    T = check_shape("cam_from_world", cam_from_world, (4, 4)).astype(np.float64)
    L = lighting
    valid = d > 0
    X, Y, Z = _planes(d, K)
    (nx, ny, nz), (vx, vy, vz) = _normals(X, Y, Z, valid)
    diffuse = [np.zeros_like(d) for _ in range(3)]
    spec = [np.zeros_like(d) for _ in range(3)]
    any_spec = False

    def add(lx, ly, lz, weight, color) -> None:
        nonlocal any_spec
        ndl = np.maximum(nx * lx + ny * ly + nz * lz, np.float32(0.0))
        w = ndl * weight
        for c in range(3):
            diffuse[c] += w * np.float32(color[c])
        if L.specular > 0:
            any_spec = True
            hx, hy, hz = lx + vx, ly + vy, lz + vz
            hn = np.sqrt(hx * hx + hy * hy + hz * hz)
            ndh = np.clip((nx * hx + ny * hy + nz * hz) / np.maximum(hn, np.float32(1e-6)), 0.0, 1.0)
            s = np.where(ndl > 0, ndh ** np.float32(L.shininess), np.float32(0.0)) * (weight * np.float32(L.specular))
            for c in range(3):
                spec[c] += s * np.float32(color[c])

    key = (T[:3, :3] @ L.key_direction).astype(np.float32)
    add(key[0], key[1], key[2], np.float32(L.key_intensity), L.key_color)
    if L.head_intensity > 0:
        add(vx, vy, vz, np.float32(L.head_intensity), L.key_color)
    for pos, inten, col in zip(L.point_positions, L.point_intensities, L.point_colors):
        lp = (T[:3, :3] @ pos + T[:3, 3]).astype(np.float32)
        tx, ty, tz = lp[0] - X, lp[1] - Y, lp[2] - Z
        dist = np.maximum(np.sqrt(tx * tx + ty * ty + tz * tz), np.float32(1.0))
        add(tx / dist, ty / dist, tz / dist, np.float32(inten) * (np.float32(1000.0) / dist) ** 2, col)
    out = np.empty(a.shape, dtype=np.float32)
    amb = np.float32(L.ambient) * L.ambient_color.astype(np.float32)
    for c in range(3):
        ch = a[..., c].astype(np.float32) * np.float32(1.0 / 255.0) * (diffuse[c] + amb[c])
        if any_spec:
            ch += spec[c]
        out[..., c] = ch
    out[~valid] = 0.0
    return np.clip(np.round(out * np.float32(255.0)), 0, 255).astype(np.uint8)


__all__ = ["normals_from_depth", "shade"]
