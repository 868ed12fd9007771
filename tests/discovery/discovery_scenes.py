"""Synthetic RGB-D frames by analytic ray casting: a ground plane plus boxes and cylinders.

World frame: the ground is z = 0, objects stand on it. The camera looks down at the ground
at an angle, so the plane is tilted in the image and fills it. Depth is the camera-frame z
(mm) of the first hit, with Gaussian noise and a few missing pixels; rgb is a Lambert-shaded
flat colour per object on a textured ground; ``labels`` (H, W) int is 0 on the ground and
k (1-based) on object k.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


W, H = 640, 480
K = np.array([[600.0, 0.0, 319.5], [0.0, 600.0, 239.5], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class Box:
    centre_xy: tuple[float, float]
    size: tuple[float, float, float]  # x, y, z extents (mm)
    yaw_deg: float
    colour: tuple[int, int, int]
    top_colour: tuple[int, int, int] | None = None  # the upper half, if two-tone
    base_z: float = 0.0  # height of the bottom face (standing on a table top, say)


@dataclass(frozen=True)
class Cylinder:
    centre_xy: tuple[float, float]
    radius: float
    height: float
    colour: tuple[int, int, int]
    top_colour: tuple[int, int, int] | None = None  # the upper half, if two-tone
    base_z: float = 0.0  # height of the bottom face (standing on a table top, say)


@dataclass(frozen=True)
class Frame:
    rgb: np.ndarray  # (H, W, 3) uint8
    depth: np.ndarray  # (H, W) float32 mm, 0 = missing
    labels: np.ndarray  # (H, W) int32, 0 = ground, k = object k
    K: np.ndarray
    world_from_cam: np.ndarray  # (4, 4); the ground is world z = 0

    @property
    def ground_normal_cam(self) -> np.ndarray:
        """Unit normal (3,) of the ground in the camera frame (world +z)."""
        return self.world_from_cam[:3, :3].T @ np.array([0.0, 0.0, 1.0])

    def object_mask(self, k: int) -> np.ndarray:
        return self.labels == k


def _world_from_cam(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """OpenCV camera at ``eye`` looking at ``target``, image y down ~ world -z."""
    z = (target - eye) / np.linalg.norm(target - eye)
    x = np.cross(z, np.array([0.0, 0.0, 1.0]))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


def _rays(world_from_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    d_cam = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)
    d_w = d_cam @ world_from_cam[:3, :3].T  # t along d_w equals camera z (d_cam z = 1)
    o_w = np.broadcast_to(world_from_cam[:3, 3], d_w.shape)
    return o_w, d_w


def _hit_box(o: np.ndarray, d: np.ndarray, box: Box) -> tuple[np.ndarray, np.ndarray]:
    c, s = np.cos(np.deg2rad(box.yaw_deg)), np.sin(np.deg2rad(box.yaw_deg))
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])  # world_from_box
    centre = np.array([box.centre_xy[0], box.centre_xy[1], box.base_z + box.size[2] / 2])
    ob = (o - centre) @ R
    db = d @ R
    half = np.array(box.size) / 2
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-half - ob) / db
        t2 = (half - ob) / db
    tmin = np.nanmax(np.minimum(t1, t2), axis=-1)
    tmax = np.nanmin(np.maximum(t1, t2), axis=-1)
    hit = (tmin <= tmax) & (tmin > 0)
    axis = np.argmax(np.minimum(t1, t2), axis=-1)
    n_box = np.zeros(o.shape)
    sign = -np.sign(np.take_along_axis(db, axis[..., None], axis=-1))[..., 0]
    np.put_along_axis(n_box, axis[..., None], sign[..., None], axis=-1)
    return np.where(hit, tmin, np.inf), n_box @ R.T


def _hit_cylinder(o: np.ndarray, d: np.ndarray, cyl: Cylinder) -> tuple[np.ndarray, np.ndarray]:
    cx, cy = cyl.centre_xy
    o = o - np.array([0.0, 0.0, cyl.base_z])
    ox, oy = o[..., 0] - cx, o[..., 1] - cy
    dx, dy = d[..., 0], d[..., 1]
    a = dx * dx + dy * dy
    b = 2 * (ox * dx + oy * dy)
    cc = ox * ox + oy * oy - cyl.radius**2
    disc = b * b - 4 * a * cc
    with np.errstate(invalid="ignore", divide="ignore"):
        t_side = (-b - np.sqrt(disc)) / (2 * a)
    z_side = o[..., 2] + t_side * d[..., 2]
    side = (disc >= 0) & (t_side > 0) & (z_side >= 0) & (z_side <= cyl.height)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_top = (cyl.height - o[..., 2]) / d[..., 2]
    px, py = ox + t_top * dx, oy + t_top * dy
    top = (t_top > 0) & (px * px + py * py <= cyl.radius**2)
    t = np.full(a.shape, np.inf)
    t[side] = t_side[side]
    use_top = top & (t_top < t)
    t[use_top] = t_top[use_top]
    n = np.zeros(o.shape)
    n[..., 0] = (ox + t_side * dx) / cyl.radius
    n[..., 1] = (oy + t_side * dy) / cyl.radius
    n[use_top] = (0.0, 0.0, 1.0)
    return t, n


def render(
    objects: list[Box | Cylinder],
    seed: int,
    *,
    elevation_deg: float = 45.0,
    azimuth_deg: float = 0.0,
    distance: float = 750.0,
    roll_deg: float = 0.0,
    noise_mm: float = 1.0,
    missing_fraction: float = 0.01,
    edge_artifacts: bool = False,
    target_z: float = 0.0,
) -> Frame:
    """Ray-cast a frame. ``noise_mm`` is the depth noise at 750 mm (it grows with z^2);
    ``edge_artifacts`` adds sensor-like damage at depth edges: missing pixels and "flying"
    pixels with a depth between the two sides. The camera looks at (0, 0, ``target_z``)."""
    rng = np.random.default_rng(seed)
    el, az = np.deg2rad(elevation_deg), np.deg2rad(azimuth_deg)
    target = np.array([0.0, 0.0, target_z])
    eye = target + distance * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    world_from_cam = _world_from_cam(eye, target)
    if roll_deg:  # rotate the camera about its optical axis
        r = np.deg2rad(roll_deg)
        roll = np.eye(4)
        roll[:2, :2] = [[np.cos(r), -np.sin(r)], [np.sin(r), np.cos(r)]]
        world_from_cam = world_from_cam @ roll
    o, d = _rays(world_from_cam)

    with np.errstate(divide="ignore"):
        t_best = np.where(d[..., 2] < 0, -o[..., 2] / d[..., 2], np.inf)
    labels = np.zeros((H, W), dtype=np.int32)
    normals = np.zeros((H, W, 3))
    normals[..., 2] = 1.0
    for k, obj in enumerate(objects, start=1):
        t, n = _hit_box(o, d, obj) if isinstance(obj, Box) else _hit_cylinder(o, d, obj)
        closer = t < t_best
        t_best[closer] = t[closer]
        labels[closer] = k
        normals[closer] = n[closer]

    # shading: a light from above-front; the ground has a smooth random texture
    light = np.array([0.3, 0.2, 1.0])
    light /= np.linalg.norm(light)
    shade = 0.45 + 0.55 * np.clip(normals @ light, 0.0, 1.0)
    base = np.empty((H, W, 3))
    tex = cv2.GaussianBlur(rng.normal(0, 1, (H, W)).astype(np.float32), (0, 0), 6)
    tex = tex / (tex.std() + 1e-9)
    base[:] = np.array([150.0, 100.0, 60.0])
    base += 12.0 * tex[..., None]
    hit_z = o[..., 2] + np.where(np.isfinite(t_best), t_best, 0.0) * d[..., 2]
    for k, obj in enumerate(objects, start=1):
        base[labels == k] = obj.colour
        if obj.top_colour is not None:
            height = obj.size[2] if isinstance(obj, Box) else obj.height
            base[(labels == k) & (hit_z > obj.base_z + 0.5 * height)] = obj.top_colour
    rgb = base * shade[..., None] + rng.normal(0, 2.0, (H, W, 3))
    rgb = np.clip(rgb, 0, 255).astype(np.uint8)

    z = np.where(np.isfinite(t_best), t_best, 0.0)
    depth = z + rng.normal(0, 1, z.shape) * noise_mm * (z / 750.0) ** 2
    if edge_artifacts:
        zp = np.pad(z, 1, mode="edge")
        nb = np.stack([zp[:-2, 1:-1], zp[2:, 1:-1], zp[1:-1, :-2], zp[1:-1, 2:]])
        jump = np.abs(nb - z[None]).max(axis=0) > 20.0
        jump = cv2.dilate(jump.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        r = rng.random(z.shape)
        flying = jump & (r < 0.15)
        depth[flying] = 0.5 * (z[flying] + nb.max(axis=0)[flying])
        depth[jump & (r > 0.6)] = 0
    depth[~np.isfinite(t_best)] = 0
    depth[rng.random((H, W)) < missing_fraction] = 0
    return Frame(rgb=rgb, depth=depth.astype(np.float32), labels=labels, K=K.copy(), world_from_cam=world_from_cam)


PALETTE = [(220, 40, 40), (40, 90, 220), (40, 180, 70), (230, 210, 40), (160, 60, 200), (240, 240, 240), (30, 30, 30)]


def random_scene(seed: int, n_objects: int = 4, *, hard: bool = False) -> Frame:
    """Random boxes and cylinders with non-overlapping footprints, random camera view.

    ``hard``: objects packed closer (they can touch in the image and occlude), half of them
    two-tone, more depth noise and sensor damage at depth edges.
    """
    rng = np.random.default_rng(seed)
    objects: list[Box | Cylinder] = []
    footprints: list[tuple[float, float, float]] = []
    colours = rng.permutation(len(PALETTE))
    tries = 0
    spread = 130.0 if hard else 170.0
    gap = 2.0 if hard else 15.0
    while len(objects) < n_objects and tries < 500:
        tries += 1
        xy = (float(rng.uniform(-spread, spread)), float(rng.uniform(-spread, spread)))
        colour = PALETTE[colours[len(objects) % len(PALETTE)]]
        top = PALETTE[colours[(len(objects) + 3) % len(PALETTE)]] if hard and rng.random() < 0.5 else None
        if rng.random() < 0.5:
            size = (float(rng.uniform(50, 130)), float(rng.uniform(50, 130)), float(rng.uniform(50, 160)))
            obj: Box | Cylinder = Box(xy, size, float(rng.uniform(0, 90)), colour, top)
            r = 0.5 * float(np.hypot(size[0], size[1]))
        else:
            obj = Cylinder(xy, float(rng.uniform(25, 55)), float(rng.uniform(60, 170)), colour, top)
            r = obj.radius
        if any(np.hypot(xy[0] - fx, xy[1] - fy) < r + fr + gap for fx, fy, fr in footprints):
            continue
        objects.append(obj)
        footprints.append((xy[0], xy[1], r))
    return render(
        objects,
        seed,
        elevation_deg=float(rng.uniform(35, 65)),
        azimuth_deg=float(rng.uniform(0, 360)),
        distance=float(rng.uniform(650, 900)),
        roll_deg=float(rng.uniform(-15, 15)),
        noise_mm=2.0 if hard else 1.0,
        edge_artifacts=hard,
    )
