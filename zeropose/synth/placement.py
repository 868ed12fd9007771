"""Scene layouts: objects and distractors dropped into a bin or set on a table (world frame,
z up, the support surface at z = 0)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from zeropose.geometry.checks import check_shape
from zeropose.geometry.rotations import random_rotation
from zeropose.synth.config import SceneConfig
from zeropose.synth.heightmap import HeightMap
from zeropose.synth.stable import RestingPoses, rotation_to_rest

_GAP_MM = 0.5  # clearance between a dropped body and what it rests on
_TABLETOP_TOL_MM = 0.5  # a tabletop body resting higher than this would overlap another one
_TABLETOP_LIFT_MM = 0.1  # no exact depth ties between a resting face and the table (z-fighting)


@dataclass(frozen=True)
class Body:
    """Something to place. points: (N, 3) float64 surface samples in the body frame (mm);
    diameter in mm; resting: stable poses (tabletop mode) or None; ``key`` is returned as is."""

    key: object
    points: np.ndarray
    diameter: float
    resting: RestingPoses | None = None

    def __post_init__(self) -> None:
        check_shape("points", self.points, (None, 3))


@dataclass(frozen=True)
class Placement:
    """A placed body: its ``key`` and ``world_from_body`` (4, 4) float64 (mm)."""

    key: object
    world_from_body: np.ndarray


@dataclass(frozen=True)
class Layout:
    """Placed bodies plus the support: mode, floor half extents (mm, x and y), wall height (mm,
    0 for tabletop), and ``extent_points`` (M, 3) float64 world points spanning the scene."""

    placements: tuple[Placement, ...]
    mode: str
    half_x: float
    half_y: float
    wall_height: float
    extent_points: np.ndarray


def floor_half_extents(diameters: list[float], density: float, rng: np.random.Generator) -> tuple[float, float]:
    """Half extents (mm) of a floor whose area makes the bodies' footprints cover ``density`` of it."""
    d = np.asarray(diameters, dtype=np.float64)
    area = float(np.sum(0.35 * d**2)) / density
    aspect = float(rng.uniform(1.0, 1.5))
    side = np.sqrt(area)
    lx, ly = side * np.sqrt(aspect), side / np.sqrt(aspect)
    smallest = 1.1 * float(d.max()) if d.size else 100.0
    return max(lx, smallest) / 2.0, max(ly, smallest) / 2.0


def _xy_range(pts: np.ndarray, half_x: float, half_y: float) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = pts[:, :2].min(0), pts[:, :2].max(0)
    half = np.array([half_x, half_y])
    a, b = -half - lo, half - hi
    mid = -(lo + hi) / 2.0
    bad = a > b  # the body is wider than the floor in that orientation: centre it
    return np.where(bad, mid, a), np.where(bad, mid, b)


def _drop_bin(body: Body, hm: HeightMap, half_x: float, half_y: float, rng: np.random.Generator, tries: int = 6) -> np.ndarray:
    R = random_rotation(rng)
    pts = body.points @ R.T
    a, b = _xy_range(pts, half_x, half_y)
    best = None
    for _ in range(tries):  # falls into the lowest of a few spots: a denser, more natural pile
        xy = rng.uniform(a, b)
        z = hm.rest_height(pts + np.array([xy[0], xy[1], 0.0])) + _GAP_MM
        if best is None or z < best[1]:
            best = (xy, z)
    xy, z = best
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = (xy[0], xy[1], z)
    hm.add(pts + T[:3, 3])
    return T


def _tabletop_rotation(body: Body, random_pose_prob: float, rng: np.random.Generator) -> np.ndarray:
    yaw = float(rng.uniform(0, 2 * np.pi))
    if body.resting is None or rng.random() < random_pose_prob:
        return random_rotation(rng)
    k = int(rng.choice(len(body.resting.probs), p=body.resting.probs))
    return rotation_to_rest(body.resting.normals[k], yaw)


def _place_tabletop(
    body: Body, hm: HeightMap, half_x: float, half_y: float, cfg: SceneConfig, rng: np.random.Generator, tries: int = 40
) -> np.ndarray | None:
    R = _tabletop_rotation(body, cfg.random_pose_prob, rng)
    pts = body.points @ R.T
    lift = _TABLETOP_LIFT_MM - float(pts[:, 2].min())  # lowest point on the table
    pts = pts + np.array([0.0, 0.0, lift])
    a, b = _xy_range(pts, half_x, half_y)
    for _ in range(tries):
        xy = rng.uniform(a, b)
        moved = pts + np.array([xy[0], xy[1], 0.0])
        if hm.rest_height(moved) <= _TABLETOP_TOL_MM:
            T = np.eye(4)
            T[:3, :3] = R
            T[:3, 3] = (xy[0], xy[1], lift)
            hm.add(moved)
            return T
    return None


def layout_scene(bodies: list[Body], cfg: SceneConfig, rng: np.random.Generator) -> Layout:
    """Place ``bodies`` (objects and distractors, in the given order unless the mode shuffles)
    on a floor sized by ``cfg.density``. Tabletop bodies that find no free spot are left out."""
    if not bodies:
        raise ValueError("layout_scene needs at least one body, got 0")
    half_x, half_y = floor_half_extents([b.diameter for b in bodies], cfg.density, rng)
    hm = HeightMap(half_x, half_y, cell_mm=float(np.clip(min(b.diameter for b in bodies) / 12.0, 2.0, 6.0)))
    placed: list[Placement] = []
    extent = []
    if cfg.mode == "bin":
        order = rng.permutation(len(bodies))
        for i in order:
            T = _drop_bin(bodies[i], hm, half_x, half_y, rng)
            placed.append(Placement(bodies[i].key, T))
            extent.append(bodies[i].points @ T[:3, :3].T + T[:3, 3])
        max_d = max(b.diameter for b in bodies)
        wall = cfg.bin_wall_height_mm if cfg.bin_wall_height_mm is not None else float(np.clip(0.6 * max_d, 60.0, 250.0))
    else:
        order = sorted(range(len(bodies)), key=lambda i: -bodies[i].diameter)  # big ones first
        for i in order:
            T = _place_tabletop(bodies[i], hm, half_x, half_y, cfg, rng)
            if T is not None:
                placed.append(Placement(bodies[i].key, T))
                extent.append(bodies[i].points @ T[:3, :3].T + T[:3, 3])
        wall = 0.0
    corners = np.array([[sx * half_x, sy * half_y, z] for sx in (-1, 1) for sy in (-1, 1) for z in (0.0, wall)])
    pts = np.concatenate(extent + [corners]) if extent else corners
    return Layout(tuple(placed), cfg.mode, float(half_x), float(half_y), float(wall), pts)


__all__ = ["Body", "Placement", "Layout", "floor_half_extents", "layout_scene"]
