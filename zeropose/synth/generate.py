"""``generate_dataset``: CAD models in, a complete BOP-format test dataset out.

Layout written under ``out_dir``::

    models/obj_XXXXXX.ply, models/models_info.json
    <split>/<scene:06d>/{rgb,depth,mask,mask_visib}/..., scene_camera.json, scene_gt.json,
        scene_gt_info.json
    test_targets_bop19.json, camera.json, synth_config.json

Every random draw comes from ``numpy.random.SeedSequence(config.seed)`` streams keyed by
(scene, image, purpose), so the same seed and inputs give byte-identical files, and turning
noise off keeps the same scenes, cameras and lights.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from zeropose.synth.camera import sample_camera, sample_intrinsics
from zeropose.synth.config import SynthConfig
from zeropose.synth.depth_noise import degrade_depth
from zeropose.synth.gt import gt_info, silhouette
from zeropose.synth.image_noise import degrade_rgb, luminance
from zeropose.synth.lighting import sample_lighting
from zeropose.synth.models import SynthObject, load_object, write_models
from zeropose.synth.scene import SynthScene, build_scene
from zeropose.synth.writer import quantize_depth, write_depth, write_json, write_mask, write_rgb

_STREAM_SCENE, _STREAM_CAMERA, _STREAM_LIGHT, _STREAM_DEPTH, _STREAM_RGB = range(5)


def _rng(seed: int, *key: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=tuple(int(k) for k in key)))


@dataclass(frozen=True)
class SynthImage:
    """One generated image before writing: rgb (H, W, 3) uint8, depth (H, W) uint16 in
    ``depth_scale`` units, K (3, 3), cam_from_world (4, 4), and per GT instance: obj_id,
    cam_from_model (4, 4), mask / mask_visib (H, W) bool, BOP gt_info dict."""

    rgb: np.ndarray
    depth: np.ndarray
    K: np.ndarray
    cam_from_world: np.ndarray
    obj_ids: tuple[int, ...]
    cam_from_models: tuple[np.ndarray, ...]
    masks: tuple[np.ndarray, ...]
    masks_visib: tuple[np.ndarray, ...]
    infos: tuple[dict, ...]


def render_image(scene: SynthScene, config: SynthConfig, renderer, scene_id: int, im_id: int) -> SynthImage:
    """Render, degrade and annotate image ``im_id`` of ``scene`` (see ``SynthImage``)."""
    cam = config.camera
    K = sample_intrinsics(cam, _rng(config.seed, _STREAM_CAMERA, scene_id, im_id))
    cam_from_world = sample_camera(scene.center, scene.radius, K, cam, _rng(config.seed, _STREAM_CAMERA, scene_id, im_id, 1))
    light = sample_lighting(config.lighting, scene.center, _rng(config.seed, _STREAM_LIGHT, scene_id, im_id))
    poses = [cam_from_world @ it.world_from_mesh for it in scene.items]
    sr = renderer.render_scene(
        [it.mesh for it in scene.items],
        poses,
        K,
        (cam.width, cam.height),
        shading="lit",
        light_intensity=light.intensity,
        light_color=tuple(light.color),
        ambient=light.ambient,
        extra_light_poses=light.light_poses_in(cam_from_world),
    )
    depth_mm = degrade_depth(sr.depth, K, luminance(sr.rgb), config.depth_noise, _rng(config.seed, _STREAM_DEPTH, scene_id, im_id))
    depth = quantize_depth(depth_mm, config.depth_scale)
    rgb = degrade_rgb(sr.rgb, config.image_noise, _rng(config.seed, _STREAM_RGB, scene_id, im_id))
    obj_ids, masks, visibs, infos = [], [], [], []
    for i in range(scene.num_gt):
        obj = scene.items[i].obj
        sil = silhouette(renderer, obj.model, obj.hull, poses[i], K, sr.instance, sr.depth, i)
        visib = (sr.instance == i) & sil.mask
        obj_ids.append(obj.obj_id)
        masks.append(sil.mask)
        visibs.append(visib)
        infos.append(gt_info(sil, visib, depth))
    return SynthImage(rgb, depth, K, cam_from_world, tuple(obj_ids), tuple(poses[: scene.num_gt]), tuple(masks), tuple(visibs), tuple(infos))


def _floats(a: np.ndarray) -> list[float]:
    return [float(x) for x in np.asarray(a, dtype=np.float64).reshape(-1)]


def _write_scene(scene_dir: Path, images: dict[int, SynthImage], depth_scale: float) -> None:
    cams, gts, infos = {}, {}, {}
    for im_id, im in images.items():
        name = f"{im_id:06d}"
        write_rgb(scene_dir / "rgb" / f"{name}.png", im.rgb)
        write_depth(scene_dir / "depth" / f"{name}.png", im.depth)
        for g, (m, mv) in enumerate(zip(im.masks, im.masks_visib)):
            write_mask(scene_dir / "mask" / f"{name}_{g:06d}.png", m)
            write_mask(scene_dir / "mask_visib" / f"{name}_{g:06d}.png", mv)
        cams[im_id] = {
            "cam_K": _floats(im.K),
            "depth_scale": float(depth_scale),
            "cam_R_w2c": _floats(im.cam_from_world[:3, :3]),
            "cam_t_w2c": _floats(im.cam_from_world[:3, 3]),
        }
        gts[im_id] = [
            {"cam_R_m2c": _floats(T[:3, :3]), "cam_t_m2c": _floats(T[:3, 3]), "obj_id": int(o)}
            for o, T in zip(im.obj_ids, im.cam_from_models)
        ]
        infos[im_id] = list(im.infos)
    for sub in ("mask", "mask_visib"):
        (scene_dir / sub).mkdir(parents=True, exist_ok=True)
    write_json(scene_dir / "scene_camera.json", cams)
    write_json(scene_dir / "scene_gt.json", gts)
    write_json(scene_dir / "scene_gt_info.json", infos)


def _targets(scene_id: int, images: dict[int, SynthImage], min_visib: float) -> list[dict]:
    out = []
    for im_id, im in images.items():
        counts: dict[int, int] = {}
        for o, info in zip(im.obj_ids, im.infos):
            if info["visib_fract"] >= min_visib:
                counts[o] = counts.get(o, 0) + 1
        out += [{"im_id": int(im_id), "inst_count": int(c), "obj_id": int(o), "scene_id": int(scene_id)} for o, c in sorted(counts.items())]
    return out


def _check_inputs(model_paths: dict, out_dir: Path, config: SynthConfig, overwrite: bool) -> list[tuple[int, Path]]:
    if not isinstance(config, SynthConfig):
        raise ValueError(f"config must be a SynthConfig, got {type(config).__name__}")
    if not model_paths:
        raise ValueError("model_paths must name at least one object, got none")
    items = []
    for k, p in model_paths.items():
        if isinstance(k, bool) or int(k) != k or int(k) < 1:
            raise ValueError(f"object ids must be ints >= 1, got {k!r}")
        p = Path(p)
        if not p.is_file():
            raise FileNotFoundError(f"model file for object {k} not found: {str(p)!r}")
        items.append((int(k), p))
    split = out_dir / config.split
    if not overwrite and split.is_dir() and any(split.iterdir()):
        raise ValueError(f"{split} already holds scenes; pass overwrite=True or choose another folder")
    return sorted(items)


def generate_dataset(
    model_paths: dict[int, str | Path],
    out_dir: str | Path,
    config: SynthConfig | None = None,
    *,
    renderer=None,
    overwrite: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> Path:
    """Write a BOP-format dataset of ``config.num_scenes`` x ``config.images_per_scene`` images.

    model_paths: object id (>= 1) -> mesh file (in ``config.units``, mm by default).
    out_dir: dataset folder (created). renderer: a ``zeropose.render.Renderer`` to use (else
    one is made and closed). overwrite: allow writing into a split folder that already holds
    scenes. progress: called with (images done, images total).
    Returns ``out_dir`` as a Path.
    """
    config = config if config is not None else SynthConfig()
    out_dir = Path(out_dir)
    items = _check_inputs(model_paths, out_dir, config, overwrite)
    objects: list[SynthObject] = [
        load_object(k, p, units=config.units, target_faces=config.target_faces, detect_symmetry=config.detect_symmetry) for k, p in items
    ]
    write_models(objects, out_dir / "models")
    own = renderer is None
    if own:
        os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
        from zeropose.render import Renderer

        renderer = Renderer(mesh_cache=64)
    total = config.num_scenes * config.images_per_scene
    targets: list[dict] = []
    done = 0
    try:
        for scene_id in range(1, config.num_scenes + 1):
            scene = build_scene(objects, config.scene, _rng(config.seed, _STREAM_SCENE, scene_id))
            images = {}
            for im_id in range(config.images_per_scene):
                images[im_id] = render_image(scene, config, renderer, scene_id, im_id)
                done += 1
                if progress is not None:
                    progress(done, total)
            _write_scene(out_dir / config.split / f"{scene_id:06d}", images, config.depth_scale)
            targets += _targets(scene_id, images, config.min_visib_fract)
    finally:
        if own:
            renderer.close()
    write_json(out_dir / f"{config.split}_targets_bop19.json", targets)
    cam = config.camera
    write_json(out_dir / "camera.json", {
        "cx": (cam.width - 1) / 2.0, "cy": (cam.height - 1) / 2.0, "depth_scale": float(config.depth_scale),
        "fx": float(np.mean(cam.focal_px)), "fy": float(np.mean(cam.focal_px)), "height": cam.height, "width": cam.width,
    })
    (out_dir / "synth_config.json").write_text(json.dumps({
        "config": config.to_dict(), "models": {str(k): p.name for k, p in items},
    }, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    return out_dir


def timed_generate(model_paths: dict[int, str | Path], out_dir: str | Path, config: SynthConfig | None = None, **kw) -> tuple[Path, float]:
    """``generate_dataset`` returning (out_dir, images per second of the whole run)."""
    config = config if config is not None else SynthConfig()
    t0 = time.perf_counter()
    path = generate_dataset(model_paths, out_dir, config, **kw)
    return path, config.num_scenes * config.images_per_scene / (time.perf_counter() - t0)


__all__ = ["SynthImage", "render_image", "generate_dataset", "timed_generate"]
