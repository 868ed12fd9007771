"""Reading BOP dataset folders: scene JSON files, targets, models info, image paths.

Layout (BOP19): ``<split_dir>/<scene_id:06d>/{rgb,depth,mask,mask_visib}/...`` plus
``scene_camera.json``, ``scene_gt.json``, ``scene_gt_info.json`` per scene;
``<dataset_dir>/test_targets_bop19.json``; ``<dataset_dir>/models/models_info.json``.
All dictionary keys that are ids come back as ``int``; matrices as float64 arrays.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from zeropose.bop.gt import ImageGt, image_gts_from_scene

PathLike = str | Path

RGB_EXTENSIONS = (".png", ".jpg", ".jpeg", ".tif")


def load_json(path: PathLike, keys_to_int: bool = True):
    """Load a JSON file; with ``keys_to_int`` top-level and nested dict keys that are
    integer strings become ints."""

    def convert(obj):
        if isinstance(obj, dict):
            return {(int(k) if keys_to_int and isinstance(k, str) and k.lstrip("-").isdigit() else k): convert(v) for k, v in obj.items()}
        if isinstance(obj, list):
            return [convert(v) for v in obj]
        return obj

    with open(path, encoding="utf-8") as f:
        return convert(json.load(f))


def _mat(values, shape: tuple[int, ...], what: str) -> np.ndarray:
    arr = np.asarray(values, dtype=np.float64)
    if arr.size != int(np.prod(shape)):
        raise ValueError(f"{what} must have {int(np.prod(shape))} values, got {arr.size}")
    return arr.reshape(shape)


def load_scene_camera(path: PathLike) -> dict[int, dict]:
    """``scene_camera.json`` -> {im_id: {"cam_K": (3, 3), "depth_scale": float, and when
    present "cam_R_w2c": (3, 3), "cam_t_w2c": (3,) mm, other keys as stored}}."""
    out = {}
    for im_id, cam in load_json(path).items():
        c = dict(cam)
        c["cam_K"] = _mat(cam["cam_K"], (3, 3), f"image {im_id} cam_K")
        c["depth_scale"] = float(cam.get("depth_scale", 1.0))
        if "cam_R_w2c" in cam:
            c["cam_R_w2c"] = _mat(cam["cam_R_w2c"], (3, 3), f"image {im_id} cam_R_w2c")
        if "cam_t_w2c" in cam:
            c["cam_t_w2c"] = _mat(cam["cam_t_w2c"], (3,), f"image {im_id} cam_t_w2c")
        out[int(im_id)] = c
    return out


def load_scene_gt(path: PathLike) -> dict[int, list[dict]]:
    """``scene_gt.json`` -> {im_id: [{"obj_id": int, "cam_R_m2c": (3, 3), "cam_t_m2c": (3,) mm}]}."""
    out = {}
    for im_id, gts in load_json(path).items():
        out[int(im_id)] = [
            {
                **g,
                "obj_id": int(g["obj_id"]),
                "cam_R_m2c": _mat(g["cam_R_m2c"], (3, 3), f"image {im_id} cam_R_m2c"),
                "cam_t_m2c": _mat(g["cam_t_m2c"], (3,), f"image {im_id} cam_t_m2c"),
            }
            for g in gts
        ]
    return out


def load_scene_gt_info(path: PathLike) -> dict[int, list[dict]]:
    """``scene_gt_info.json`` -> {im_id: [{"bbox_obj", "bbox_visib", "px_count_*", "visib_fract": float}]}."""
    out = {}
    for im_id, infos in load_json(path).items():
        out[int(im_id)] = [{**g, "visib_fract": float(g.get("visib_fract", 1.0))} for g in infos]
    return out


def load_models_info(path: PathLike) -> dict[int, dict]:
    """``models_info.json`` -> {obj_id: {"diameter": float, "min_x", ..., optional symmetries}}."""
    return {int(k): v for k, v in load_json(path).items()}


@dataclass(frozen=True)
class Target:
    """One BOP test target: an object (with its instance count) to find in an image.

    BOP24-style targets name only the image; then ``obj_id`` and ``inst_count`` are None.
    """

    scene_id: int
    im_id: int
    obj_id: int | None = None
    inst_count: int | None = None


def load_targets(path: PathLike) -> list[Target]:
    """``test_targets_bop19.json`` (list of {scene_id, im_id, obj_id, inst_count}) -> [Target]."""
    data = load_json(path)
    if not isinstance(data, list):
        raise ValueError(f"{path}: targets must be a JSON list, got {type(data).__name__}")
    out = []
    for t in data:
        out.append(
            Target(
                scene_id=int(t["scene_id"]),
                im_id=int(t["im_id"]),
                obj_id=int(t["obj_id"]) if t.get("obj_id") is not None else None,
                inst_count=int(t["inst_count"]) if t.get("inst_count") is not None else None,
            )
        )
    return out


# --- paths ------------------------------------------------------------------------------


def scene_dir(split_dir: PathLike, scene_id: int) -> Path:
    return Path(split_dir) / f"{int(scene_id):06d}"


def scene_camera_path(split_dir: PathLike, scene_id: int) -> Path:
    return scene_dir(split_dir, scene_id) / "scene_camera.json"


def scene_gt_path(split_dir: PathLike, scene_id: int) -> Path:
    return scene_dir(split_dir, scene_id) / "scene_gt.json"


def scene_gt_info_path(split_dir: PathLike, scene_id: int) -> Path:
    return scene_dir(split_dir, scene_id) / "scene_gt_info.json"


def rgb_path(split_dir: PathLike, scene_id: int, im_id: int, folder: str = "rgb") -> Path:
    """Path of the colour image; BOP datasets use .png or .jpg, whichever exists (``folder``
    "gray" for ITODD). Raises ``FileNotFoundError`` naming the tried paths."""
    base = scene_dir(split_dir, scene_id) / folder / f"{int(im_id):06d}"
    tried = [base.with_suffix(ext) for ext in RGB_EXTENSIONS]
    for p in tried:
        if p.is_file():
            return p
    raise FileNotFoundError(f"no image for scene {scene_id} im {im_id}; tried {[str(p) for p in tried]}")


def depth_path(split_dir: PathLike, scene_id: int, im_id: int) -> Path:
    return scene_dir(split_dir, scene_id) / "depth" / f"{int(im_id):06d}.png"


def mask_path(split_dir: PathLike, scene_id: int, im_id: int, gt_id: int) -> Path:
    return scene_dir(split_dir, scene_id) / "mask" / f"{int(im_id):06d}_{int(gt_id):06d}.png"


def mask_visib_path(split_dir: PathLike, scene_id: int, im_id: int, gt_id: int) -> Path:
    return scene_dir(split_dir, scene_id) / "mask_visib" / f"{int(im_id):06d}_{int(gt_id):06d}.png"


def model_path(models_dir: PathLike, obj_id: int) -> Path:
    return Path(models_dir) / f"obj_{int(obj_id):06d}.ply"


# --- images -----------------------------------------------------------------------------


def _imread(path: PathLike) -> np.ndarray:
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise FileNotFoundError(f"cannot read image {path}")
    return img


def load_depth(path: PathLike, depth_scale: float = 1.0) -> np.ndarray:
    """Depth PNG -> (H, W) float32 mm (stored value x ``depth_scale``; 0 = missing)."""
    d = _imread(path)
    if d.ndim != 2:
        raise ValueError(f"depth image {path} must be single-channel, got shape {d.shape}")
    return (d.astype(np.float64) * float(depth_scale)).astype(np.float32)


def load_mask(path: PathLike) -> np.ndarray:
    """Mask PNG -> (H, W) bool (nonzero = on)."""
    m = _imread(path)
    if m.ndim == 3:
        m = m[..., 0]
    return m > 0


def load_rgb(path: PathLike) -> np.ndarray:
    """Colour image -> (H, W, 3) uint8 RGB (grey images are repeated to 3 channels)."""
    import cv2

    img = _imread(path)
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    elif img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2RGB)
    else:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    if img.dtype != np.uint8:
        img = (img / max(1, np.iinfo(img.dtype).max) * 255).astype(np.uint8)
    return img


def image_size(path: PathLike) -> tuple[int, int]:
    """(W, H) of an image file, read from its header."""
    from PIL import Image

    with Image.open(path) as im:
        return int(im.size[0]), int(im.size[1])


def load_split_gts(split_dir: PathLike, targets: list[Target]) -> dict[tuple[int, int], ImageGt]:
    """GT of every target image of a split -> {(scene_id, im_id): ImageGt}.

    Visible fractions come from ``scene_gt_info.json`` when the scene has one (otherwise 1.0);
    the image size from the depth image (or the colour image when there is no depth).
    """
    images: dict[int, set[int]] = {}
    for t in targets:
        images.setdefault(t.scene_id, set()).add(t.im_id)
    out: dict[tuple[int, int], ImageGt] = {}
    for scene_id, im_ids in sorted(images.items()):
        cams = load_scene_camera(scene_camera_path(split_dir, scene_id))
        gts = load_scene_gt(scene_gt_path(split_dir, scene_id))
        info_p = scene_gt_info_path(split_dir, scene_id)
        infos = load_scene_gt_info(info_p) if info_p.is_file() else None
        sizes = {}
        for im_id in im_ids:
            if im_id not in gts:
                raise ValueError(f"target scene {scene_id} im {im_id} has no entry in {scene_gt_path(split_dir, scene_id)}")
            dp = depth_path(split_dir, scene_id, im_id)
            sizes[im_id] = image_size(dp if dp.is_file() else rgb_path(split_dir, scene_id, im_id))
        sub = {i: gts[i] for i in im_ids}
        out.update(image_gts_from_scene(scene_id, cams, sub, infos, sizes))
    return out
