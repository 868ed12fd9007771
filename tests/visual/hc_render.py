"""Test helpers: coloured procedural objects, pyrender offscreen views, square object crops.

Templates: 42 icosphere viewpoints, light from the camera. Scene views: random viewpoints,
light from elsewhere, then brightness / colour-temperature change, sensor noise and a
constant background, cropped like the templates (square around the mask, long side
filling the crop with a small margin, resized to 224 px).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import trimesh  # noqa: E402

from zeropose.geometry import look_at  # noqa: E402

CROP = 224
RENDER = 192  # render size (px); crops are resized from it
GL_FROM_CV = np.diag([1.0, -1.0, -1.0, 1.0])


def _coloured(mesh: trimesh.Trimesh, rgb) -> trimesh.Trimesh:
    mesh.visual.face_colors = np.array([*rgb, 255], np.uint8)
    return mesh


def _box(extents, centre, colours) -> trimesh.Trimesh:
    """Box (mm) with a colour per axis-aligned face direction (6 colours, trimesh face order)."""
    m = trimesh.creation.box(extents=extents)
    m.apply_translation(centre)
    normals = m.face_normals
    cols = np.zeros((len(m.faces), 4), np.uint8)
    cols[:, 3] = 255
    for k, n in enumerate(([1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1])):
        cols[(normals @ np.array(n)) > 0.9, :3] = colours[k]
    m.visual.face_colors = cols
    return m


def make_objects() -> dict[str, trimesh.Trimesh]:
    """Three coloured, differently shaped test objects (mm, centred near the origin)."""
    # an L-shaped block, each face direction its own colour: no symmetry at all
    block = trimesh.util.concatenate(
        [
            _box([90, 40, 40], [0, 0, 0], [(200, 40, 40), (40, 160, 40), (230, 200, 40), (40, 60, 200), (220, 120, 30), (150, 50, 170)]),
            _box([30, 40, 60], [-30, 0, 50], [(200, 40, 40), (40, 160, 40), (230, 200, 40), (40, 60, 200), (220, 120, 30), (150, 50, 170)]),
        ]
    )
    body = _coloured(trimesh.creation.cylinder(radius=32, height=100, sections=48), (40, 90, 200))
    lid = _coloured(trimesh.creation.cylinder(radius=33, height=12, sections=48), (200, 200, 205))
    lid.apply_translation([0, 0, 56])
    can = trimesh.util.concatenate([body, lid])
    cone = _coloured(trimesh.creation.cone(radius=35, height=60, sections=48), (230, 170, 40))
    cone.apply_translation([0, 0, 20])
    base = _coloured(trimesh.creation.cylinder(radius=35, height=40, sections=48), (60, 160, 70))
    base.apply_translation([0, 0, 0])
    bottle = trimesh.util.concatenate([base, cone])
    return {"block": block, "can": can, "bottle": bottle}


def icosphere_dirs(subdivisions: int = 1) -> np.ndarray:
    """(42, 3) unit camera directions (model centre -> camera) for subdivision 1."""
    v = trimesh.creation.icosphere(subdivisions=subdivisions).vertices
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def view_pose(direction: np.ndarray, distance: float, centre: np.ndarray, roll_deg: float = 0.0) -> np.ndarray:
    """cam_from_model (4, 4) of a camera at centre + distance * direction looking at centre."""
    cam_from_model = look_at(centre + distance * np.asarray(direction), centre)
    if roll_deg:
        a = np.radians(roll_deg)
        roll = np.eye(4)
        roll[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
        cam_from_model = roll @ cam_from_model
    return cam_from_model


@dataclass(frozen=True)
class Light:
    """Directional light: direction in the camera frame (OpenCV), intensity; plus ambient."""

    direction_cam: tuple[float, float, float] = (0.0, 0.0, 1.0)
    intensity: float = 3.0
    ambient: float = 0.35


class Views:
    """Renders views of trimesh objects with one pyrender offscreen renderer."""

    def __init__(self, size: int = RENDER) -> None:
        import pyrender

        self._pr = pyrender
        self.size = size
        self._renderer = pyrender.OffscreenRenderer(size, size)
        self._meshes: dict[int, object] = {}

    def close(self) -> None:
        self._renderer.delete()

    def render(self, mesh: trimesh.Trimesh, cam_from_model: np.ndarray, light: Light, flat: bool = False):
        """-> rgb (size, size, 3) uint8, mask (size, size) bool."""
        pr = self._pr
        key = id(mesh)
        if key not in self._meshes:
            self._meshes[key] = pr.Mesh.from_trimesh(mesh, smooth=False)
        radius = float(np.linalg.norm(mesh.bounding_box.extents)) / 2
        dist = float(np.linalg.norm(cam_from_model[:3, 3]))
        scene = pr.Scene(bg_color=[0, 0, 0, 0], ambient_light=[light.ambient] * 3)
        scene.add(self._meshes[key])
        f = 0.5 * self.size * dist / (1.15 * radius)
        cam = pr.IntrinsicsCamera(f, f, self.size / 2, self.size / 2, znear=max(dist - 3 * radius, 1.0), zfar=dist + 3 * radius)
        world_from_cam = np.linalg.inv(cam_from_model)
        scene.add(cam, pose=world_from_cam @ GL_FROM_CV)
        # light pose: pyrender lights shine along their -z; build it from the camera-frame direction
        d = np.asarray(light.direction_cam, float)
        d = d / np.linalg.norm(d)
        light_from_cam = look_at(np.zeros(3), d, up=np.array([0.0, 1.0, 0.0]) if abs(d[1]) < 0.9 else np.array([1.0, 0.0, 0.0]))
        light_pose = world_from_cam @ np.linalg.inv(light_from_cam) @ GL_FROM_CV
        scene.add(pr.DirectionalLight(color=np.ones(3), intensity=light.intensity), pose=light_pose)
        flags = pr.RenderFlags.FLAT if flat else pr.RenderFlags.NONE
        rgb, depth = self._renderer.render(scene, flags=flags)
        return np.ascontiguousarray(rgb[..., :3]), depth > 0


def crop_square(rgb: np.ndarray, mask: np.ndarray, size: int = CROP, margin: float = 0.08, bg: int = 0):
    """Square crop around the mask, long side filling it with a margin; background -> bg.

    rgb (H, W, 3) uint8, mask (H, W) bool -> (size, size, 3) uint8, (size, size) bool.
    """
    ys, xs = np.nonzero(mask)
    if ys.size == 0:
        raise ValueError("empty mask")
    cy, cx = (ys.min() + ys.max()) / 2, (xs.min() + xs.max()) / 2
    side = max(ys.max() - ys.min() + 1, xs.max() - xs.min() + 1) * (1 + 2 * margin)
    s = size / side
    A = np.array([[s, 0, size / 2 - s * cx], [0, s, size / 2 - s * cy]], np.float64)
    img = np.where(mask[..., None], rgb, np.uint8(bg))
    out = cv2.warpAffine(img, A, (size, size), flags=cv2.INTER_LINEAR, borderValue=(bg, bg, bg))
    m = cv2.warpAffine(mask.astype(np.uint8) * 255, A, (size, size), flags=cv2.INTER_LINEAR) >= 128
    out[~m] = bg
    return out, m


def perturb(rgb: np.ndarray, mask: np.ndarray, rng: np.random.Generator, *, strength: float = 1.0, bg: int = 0):
    """Brightness x [0.6, 1.4], colour temperature (R/B gains up to +-15%), noise sigma 4,
    background constant. rgb (H, W, 3) uint8, mask (H, W) bool -> (H, W, 3) uint8."""
    bright = np.exp(rng.uniform(-0.35, 0.35) * strength)
    t = rng.uniform(-0.15, 0.15) * strength
    gains = bright * np.array([1 + t, 1.0, 1 - t])
    x = rgb.astype(np.float32) * gains + rng.normal(0, 4.0 * strength, rgb.shape)
    x = np.clip(np.rint(x), 0, 255).astype(np.uint8)
    x[~mask] = bg
    return x


def random_dirs(n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, 3) uniformly random unit vectors."""
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def template_crops(views: Views, mesh: trimesh.Trimesh, dirs: np.ndarray, light: Light, flat: bool = False):
    """Crops of mesh seen from dirs (R, 3) -> crops (R, 224, 224, 3) uint8, masks (R, 224, 224) bool, poses."""
    centre = mesh.bounding_box.centroid
    dist = 4.0 * float(np.linalg.norm(mesh.bounding_box.extents)) / 2
    crops, masks, poses = [], [], []
    for d in dirs:
        pose = view_pose(d, dist, centre)
        rgb, m = views.render(mesh, pose, light, flat=flat)
        c, cm = crop_square(rgb, m)
        crops.append(c)
        masks.append(cm)
        poses.append(pose)
    return np.stack(crops), np.stack(masks), np.stack(poses)


def scene_crops(
    views: Views,
    mesh: trimesh.Trimesh,
    dirs: np.ndarray,
    rng: np.random.Generator,
    *,
    max_roll: float = 10.0,
    strength: float = 1.0,
    light_scale: float = 1.0,
    occlusion: float = 0.0,
):
    """Scene-like crops of mesh from dirs (N, 3): other light, perturbed, random roll,
    up to ``occlusion`` of the mask cut away by a random straight occluder edge.

    -> crops (N, 224, 224, 3) uint8, masks (N, 224, 224) bool, poses (N, 4, 4).
    """
    centre = mesh.bounding_box.centroid
    radius = float(np.linalg.norm(mesh.bounding_box.extents)) / 2
    crops, masks, poses = [], [], []
    for d in dirs:
        pose = view_pose(d, rng.uniform(3.0, 6.0) * radius, centre, rng.uniform(-max_roll, max_roll))
        ld = rng.normal(size=3) * 0.6 + np.array([0.0, 0.0, 1.0])
        light = Light(tuple(ld), rng.uniform(2.0, 5.0) * light_scale, rng.uniform(0.2, 0.5) * light_scale)
        rgb, m = views.render(mesh, pose, light)
        bg = int(rng.integers(0, 256))
        if occlusion > 0:
            m = occlude(m, rng, occlusion)
        rgb = perturb(rgb, m, rng, strength=strength, bg=bg)
        c, cm = crop_square(rgb, m, bg=bg)
        crops.append(c)
        masks.append(cm)
        poses.append(pose)
    return np.stack(crops), np.stack(masks), np.stack(poses)


def occlude(mask: np.ndarray, rng: np.random.Generator, max_frac: float) -> np.ndarray:
    """Remove a random fraction (0 .. max_frac) of mask (H, W) bool behind a straight edge."""
    ys, xs = np.nonzero(mask)
    frac = rng.uniform(0.0, max_frac)
    if frac <= 0 or ys.size < 50:
        return mask
    a = rng.uniform(0, 2 * np.pi)
    proj = xs * np.cos(a) + ys * np.sin(a)
    cut = np.quantile(proj, 1.0 - frac)
    out = mask.copy()
    out[ys[proj > cut], xs[proj > cut]] = False
    return out


def clutter_crops(n: int, rng: np.random.Generator):
    """Background-like crops: smooth random colour texture in a random blob mask.

    -> crops (n, 224, 224, 3) uint8, masks (n, 224, 224) bool.
    """
    crops, masks = [], []
    for _ in range(n):
        tex = rng.normal(size=(CROP // 8, CROP // 8, 3)).astype(np.float32)
        tex = cv2.resize(tex, (CROP, CROP), interpolation=cv2.INTER_CUBIC)
        base = rng.uniform(40, 200, 3)
        img = np.clip(base + tex * rng.uniform(5, 40), 0, 255).astype(np.uint8)
        blob = cv2.GaussianBlur(rng.normal(size=(CROP, CROP)).astype(np.float32), (0, 0), 20)
        yy, xx = np.mgrid[0:CROP, 0:CROP]
        r = np.hypot(yy - CROP / 2, xx - CROP / 2) / (CROP / 2)
        blob = blob / blob.std() - 2.0 * r**2
        m = blob > np.quantile(blob, rng.uniform(0.5, 0.8))
        bg = int(rng.integers(0, 256))
        c, cm = crop_square(img, m, bg=bg)
        crops.append(c)
        masks.append(cm)
    return np.stack(crops), np.stack(masks)


def patch_scores(sp, sv, tp, tv) -> np.ndarray:
    """S_p of one crop (P, C) / (P,) against R templates (R, P, C) / (R, P) -> (R,)."""
    R, P, _ = tp.shape
    sims = (sp[sv] @ tp.reshape(R * P, -1).T).reshape(-1, R, P)
    sims[:, ~tv] = -np.inf
    return sims.max(axis=2).mean(axis=0)


def optical_axes(poses: np.ndarray) -> np.ndarray:
    """Viewing directions in the model frame (N, 3) of cam_from_model poses (N, 4, 4)."""
    return poses[:, 2, :3]  # third row of R = camera z axis expressed in the model frame
