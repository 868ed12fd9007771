"""One synthetic image: render the scene, light it, degrade colour and depth, annotate GT.

Every random draw comes from ``numpy.random.SeedSequence(seed)`` streams keyed by (purpose,
scene, image), so results do not depend on the order of work, and turning noise off keeps
the same scenes, cameras and lights.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from zeropose.synth.camera import sample_camera, sample_intrinsics
from zeropose.render.renderer import SceneRender
from zeropose.synth.config import SynthConfig
from zeropose.synth.depth_noise import degrade_depth
from zeropose.synth.gt import gt_info, silhouette
from zeropose.synth.image_noise import degrade_rgb, luminance
from zeropose.synth.lighting import Lighting, sample_lighting
from zeropose.synth.scene import SynthScene
from zeropose.synth.shading import shade
from zeropose.synth.writer import quantize_depth

STREAM_SCENE, _STREAM_CAMERA, _STREAM_LIGHT, _STREAM_DEPTH, _STREAM_RGB = range(5)


def rng_stream(seed: int, *key: int) -> np.random.Generator:
    """The generator of stream ``key`` (ints) under ``seed``."""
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


def silhouette_tile(config: SynthConfig) -> tuple[int, int]:
    """Tile (W, H) the silhouettes are rendered in: a quarter of the image (fast readback)."""
    return (config.camera.width + 1) // 2, (config.camera.height + 1) // 2


@dataclass(frozen=True)
class SceneView:
    """One camera's render of a scene: K (3, 3), cam_from_world (4, 4), lighting, poses (one
    (4, 4) cam_from_mesh per scene item), and the render (albedo, or lit rgb with renderer
    lights; exact depth; instance map)."""

    K: np.ndarray
    cam_from_world: np.ndarray
    lighting: Lighting
    poses: tuple
    render: SceneRender


@dataclass(frozen=True)
class RawImage:
    """The rendering half of an image: its ``SceneView`` and the GT instances' silhouettes."""

    view: SceneView
    silhouettes: tuple


def _stream(config: SynthConfig, purpose: int, scene_id: int, im_id: int, *extra: int) -> np.random.Generator:
    return rng_stream(config.seed, purpose, scene_id, im_id, *extra)


def render_view(scene: SynthScene, config: SynthConfig, renderer, scene_id: int, im_id: int) -> SceneView:
    """Draw the camera and lights of image ``im_id`` and render the scene."""
    cam = config.camera
    K = sample_intrinsics(cam, _stream(config, _STREAM_CAMERA, scene_id, im_id))
    cam_from_world = sample_camera(scene.center, scene.radius, K, cam, _stream(config, _STREAM_CAMERA, scene_id, im_id, 1))
    light = sample_lighting(config.lighting, scene.center, _stream(config, _STREAM_LIGHT, scene_id, im_id))
    poses = [cam_from_world @ it.world_from_mesh for it in scene.items]
    meshes = [it.mesh for it in scene.items]
    size = (cam.width, cam.height)
    if config.lighting.renderer_lights:
        sr = renderer.render_scene(
            meshes, poses, K, size, shading="lit", light_intensity=3.0 * light.key_intensity, light_color=tuple(light.key_color),
            ambient=light.ambient, extra_light_poses=light.point_light_poses_in(cam_from_world),
        )
    else:
        sr = renderer.render_scene(meshes, poses, K, size, shading="flat")
    return SceneView(K, cam_from_world, light, tuple(poses), sr)


def view_silhouettes(scene: SynthScene, view: SceneView, renderer, tile: tuple[int, int] | None = None) -> tuple:
    """Silhouettes of the scene's GT instances in ``view`` (``zeropose.synth.gt.silhouette``)."""
    sr = view.render
    objs = [scene.items[i].obj for i in range(scene.num_gt)]
    return tuple(
        silhouette(renderer, o.model, o.hull, view.poses[i], view.K, sr.instance, sr.depth, i, tile=tile) for i, o in enumerate(objs)
    )


def render_raw(scene: SynthScene, config: SynthConfig, renderer, scene_id: int, im_id: int) -> RawImage:
    """All GL work of image ``im_id`` on one renderer (the scene, then the silhouettes)."""
    view = render_view(scene, config, renderer, scene_id, im_id)
    return RawImage(view, view_silhouettes(scene, view, renderer))


def finish_image(raw: RawImage, scene: SynthScene, config: SynthConfig, scene_id: int, im_id: int) -> SynthImage:
    """Light (unless the renderer did), degrade colour and depth, and annotate a ``RawImage``."""
    view = raw.view
    sr, K = view.render, view.K
    lit = sr.rgb if config.lighting.renderer_lights else shade(sr.rgb, sr.depth, K, view.lighting, view.cam_from_world)
    depth_mm = degrade_depth(sr.depth, K, luminance(sr.rgb), config.depth_noise, _stream(config, _STREAM_DEPTH, scene_id, im_id))
    depth = quantize_depth(depth_mm, config.depth_scale)
    rgb = degrade_rgb(lit, config.image_noise, _stream(config, _STREAM_RGB, scene_id, im_id))
    obj_ids, masks, visibs, infos = [], [], [], []
    for i, sil in enumerate(raw.silhouettes):
        visib = (sr.instance == i) & sil.mask
        obj_ids.append(scene.items[i].obj.obj_id)
        masks.append(sil.mask)
        visibs.append(visib)
        infos.append(gt_info(sil, visib, depth))
    gt_poses = tuple(view.poses[: scene.num_gt])
    return SynthImage(rgb, depth, K, view.cam_from_world, tuple(obj_ids), gt_poses, tuple(masks), tuple(visibs), tuple(infos))


def render_image(scene: SynthScene, config: SynthConfig, renderer, scene_id: int, im_id: int) -> SynthImage:
    """Render, degrade and annotate image ``im_id`` of ``scene`` (see ``SynthImage``)."""
    return finish_image(render_raw(scene, config, renderer, scene_id, im_id), scene, config, scene_id, im_id)


__all__ = [
    "STREAM_SCENE",
    "rng_stream",
    "silhouette_tile",
    "SceneView",
    "RawImage",
    "SynthImage",
    "render_view",
    "view_silhouettes",
    "render_raw",
    "finish_image",
    "render_image",
]
