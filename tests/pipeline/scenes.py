"""Small rendered test scenes: two coloured, non-symmetric objects, several instances, a distractor."""

from __future__ import annotations

import numpy as np
import trimesh

from zeropose.geometry import look_at, make_transform


def _box(extents, colour, offset=(0, 0, 0)):
    b = trimesh.creation.box(extents)
    b.apply_translation(offset)
    b.visual.vertex_colors = list(colour) + [255]
    return b


def object_a() -> trimesh.Trimesh:
    """An L of two boxes of different heights, red and blue (mm), 80 x 64 x 40."""
    return trimesh.util.concatenate([_box((80, 24, 24), (200, 40, 40), (0, -18, 0)), _box((24, 40, 40), (40, 60, 210), (-28, 14, 8))])


def object_b() -> trimesh.Trimesh:
    """A slab with an off-centre tower, green and yellow (mm), 90 x 50 x 56."""
    return trimesh.util.concatenate([_box((90, 50, 20), (40, 170, 60), (0, 0, -18)), _box((26, 26, 36), (230, 200, 30), (25, 8, 10))])


def distractor() -> trimesh.Trimesh:
    s = trimesh.creation.icosphere(subdivisions=3, radius=30.0)
    s.visual.vertex_colors = [150, 150, 150, 255]
    return s


def resting_pose(mesh: trimesh.Trimesh, xy, yaw_deg: float, flip: int = 0) -> np.ndarray:
    """``world_from_model`` of a model lying on the plane z = 0 at ``xy`` with a yaw about z."""
    flips = [np.eye(3), np.array([[1, 0, 0], [0, -1, 0], [0, 0, -1.0]]), np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0.0]])]
    a = np.radians(yaw_deg)
    Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])
    R = Rz @ flips[flip]
    zmin = (np.asarray(mesh.vertices) @ R.T)[:, 2].min()
    return make_transform(R, [xy[0], xy[1], -zmin])


def build_scene():
    """(models, cam_from_models, object ids or None for clutter, K): a tabletop seen obliquely."""
    a, b, d = object_a(), object_b(), distractor()
    plane = _box((900, 900, 10), (110, 105, 100), (0, 0, -5))
    placements = [
        (a, "A", (-150, -60), 20, 0), (a, "A", (40, 110), 150, 1), (b, "B", (120, -90), -40, 0),
        (b, "B", (-110, 110), 80, 0), (a, "A", (150, 60), 260, 2), (d, None, (0, -5), 0, 0),
    ]
    cam_from_world = look_at(np.array([0.0, -520.0, 560.0]), np.array([0.0, 0.0, 0.0]))
    models, poses, ids = [plane], [cam_from_world], [None]
    for mesh, oid, xy, yaw, flip in placements:
        models.append(mesh)
        poses.append(cam_from_world @ resting_pose(mesh, xy, yaw, flip))
        ids.append(oid)
    K = np.array([[580.0, 0, 319.5], [0, 580.0, 239.5], [0, 0, 1]])
    return models, poses, ids, K


def add_depth_noise(depth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Kinect-like: sigma = 1.5e-6 z^2 mm, quantised to 1 mm, edge pixels dropped."""
    z = depth.astype(np.float64)
    noisy = z + rng.normal(size=z.shape) * 1.5e-6 * z**2
    noisy = np.round(noisy)
    gy, gx = np.gradient(z)
    edge = np.hypot(gx, gy) > 10
    noisy[edge & (rng.random(z.shape) < 0.7)] = 0
    noisy[z <= 0] = 0
    return noisy.astype(np.float32)
