"""Procedural meshes of a scene: the table, the bin, and random distractor primitives.

All meshes are ``trimesh.Trimesh`` in mm with per-face colours (a random uniform colour or a
pattern: stripes, checks, speckle), built from a seeded generator. The table top and the bin
floor's inner surface lie at z = 0 (world frame, z up).
"""

from __future__ import annotations

import numpy as np

PATTERNS = ("uniform", "stripes", "checks", "speckle")


def _random_rgb(rng: np.random.Generator, dark: bool = False) -> np.ndarray:
    """(3,) float64 in 0..255: a random hue with random saturation / value."""
    import colorsys

    h, s = rng.random(), rng.uniform(0.0, 0.9)
    v = rng.uniform(0.08, 0.35) if dark else rng.uniform(0.25, 1.0)
    return np.array(colorsys.hsv_to_rgb(h, s, v)) * 255.0


def _paint(mesh, rng: np.random.Generator, pattern: str | None = None, scale_mm: float = 20.0, base=None):
    """Colour ``mesh`` faces in place with a random pattern; returns the mesh."""
    pattern = pattern if pattern is not None else PATTERNS[int(rng.integers(len(PATTERNS)))]
    if pattern not in PATTERNS:
        raise ValueError(f"pattern must be one of {PATTERNS}, got {pattern!r}")
    c1 = np.asarray(base, dtype=np.float64) if base is not None else _random_rgb(rng, dark=rng.random() < 0.15)
    c2 = _random_rgb(rng)
    centers = np.asarray(mesh.triangles_center)
    n = len(centers)
    if pattern == "uniform":
        w = np.zeros(n)
    elif pattern == "stripes":
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        w = (np.floor(centers @ axis / scale_mm) % 2).astype(np.float64)
    elif pattern == "checks":
        w = (np.floor(centers / scale_mm).sum(axis=1) % 2).astype(np.float64)
    else:
        w = rng.random(n) * 0.35
    rgb = c1[None] * (1.0 - w[:, None]) + c2[None] * w[:, None]
    rgb *= rng.uniform(0.93, 1.07, size=(n, 1))  # slight per-face variation
    rgba = np.concatenate([np.clip(np.round(rgb), 0, 255), np.full((n, 1), 255.0)], axis=1).astype(np.uint8)
    mesh.visual.face_colors = rgba
    return mesh


def _subdivided(mesh, max_edge_mm: float):
    import trimesh

    v, f = trimesh.remesh.subdivide_to_size(np.asarray(mesh.vertices), np.asarray(mesh.faces), max_edge=max_edge_mm, max_iter=8)
    return trimesh.Trimesh(vertices=v, faces=f, process=False)


def make_table(half_size_mm: float, rng: np.random.Generator, cells: int = 32):
    """A flat square table top, ``2 * half_size_mm`` wide, top surface at z = 0, 20 mm thick.

    The top is a ``cells`` x ``cells`` grid so it can carry a pattern.
    """
    import trimesh

    if half_size_mm <= 0:
        raise ValueError(f"half_size_mm must be > 0, got {half_size_mm}")
    xs = np.linspace(-half_size_mm, half_size_mm, cells + 1)
    gx, gy = np.meshgrid(xs, xs, indexing="xy")
    v = np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], axis=1)
    idx = np.arange(gx.size).reshape(cells + 1, cells + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    f = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])  # counter-clockwise seen from +z
    top = trimesh.Trimesh(vertices=v, faces=f, process=False)
    cell = 2.0 * half_size_mm / cells
    _paint(top, rng, PATTERNS[int(rng.integers(len(PATTERNS)))], scale_mm=cell * rng.integers(1, 4))
    return top


def make_bin(inner_x_mm: float, inner_y_mm: float, wall_height_mm: float, rng: np.random.Generator, wall_mm: float = 12.0):
    """An open box: floor (inner top surface at z = 0, below it ``wall_mm`` thick) and 4 walls
    of ``wall_height_mm`` around an ``inner_x_mm`` x ``inner_y_mm`` interior centred at the origin."""
    import trimesh

    if min(inner_x_mm, inner_y_mm, wall_height_mm) <= 0:
        raise ValueError(f"bin sizes must be > 0, got {inner_x_mm}, {inner_y_mm}, {wall_height_mm}")
    ox, oy = inner_x_mm + 2 * wall_mm, inner_y_mm + 2 * wall_mm
    parts = [trimesh.creation.box((ox, oy, wall_mm), trimesh.transformations.translation_matrix((0, 0, -wall_mm / 2)))]
    zc = wall_height_mm / 2
    at = trimesh.transformations.translation_matrix
    for sx in (-1, 1):
        parts.append(trimesh.creation.box((wall_mm, oy, wall_height_mm), at((sx * (inner_x_mm + wall_mm) / 2, 0, zc))))
    for sy in (-1, 1):
        parts.append(trimesh.creation.box((inner_x_mm, wall_mm, wall_height_mm), at((0, sy * (inner_y_mm + wall_mm) / 2, zc))))
    mesh = trimesh.util.concatenate(parts)
    mesh = _subdivided(mesh, max(60.0, max(ox, oy) / 6.0))
    return _paint(mesh, rng, pattern=("uniform", "speckle")[int(rng.integers(2))], scale_mm=30.0)


def make_distractor(rng: np.random.Generator, size_range_mm: tuple[float, float] = (30.0, 120.0)):
    """A random primitive (box, cylinder, sphere or cone) whose largest extent is drawn from
    ``size_range_mm``, centred at its bounding-box centre, with a random colour pattern."""
    import trimesh

    size = float(rng.uniform(*size_range_mm))
    kind = ("box", "cylinder", "sphere", "cone")[int(rng.integers(4))]
    if kind == "box":
        ext = size * np.array([1.0, rng.uniform(0.3, 1.0), rng.uniform(0.15, 1.0)])
        mesh = trimesh.creation.box(ext)
    elif kind == "cylinder":
        r = size * rng.uniform(0.15, 0.5)
        mesh = trimesh.creation.cylinder(radius=r, height=size, sections=24)
    elif kind == "sphere":
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=size / 2)
    else:
        mesh = trimesh.creation.cone(radius=size * rng.uniform(0.2, 0.5), height=size, sections=24)
    mesh.apply_translation(-mesh.bounds.mean(axis=0))
    mesh = _subdivided(mesh, max(size / 6.0, 5.0))
    return _paint(mesh, rng, scale_mm=size * rng.uniform(0.1, 0.3))


__all__ = ["PATTERNS", "make_table", "make_bin", "make_distractor"]
