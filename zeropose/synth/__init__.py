"""Synthetic BOP-format scene generator: realistic RGB-D test scenes from any CAD models.

Entry point: ``generate_dataset(model_paths, out_dir, config=SynthConfig()) -> Path`` writes
``models/``, ``<split>/<scene>/{rgb,depth,mask,mask_visib}`` with ``scene_camera.json``,
``scene_gt.json``, ``scene_gt_info.json`` and ``test_targets_bop19.json``. Scenes are "bin"
piles or "tabletop" arrangements with distractors; depth and colour carry sensor-like noise.
Deterministic by ``SynthConfig.seed``.
"""

from zeropose.synth.config import (
    MODES,
    CameraConfig,
    DepthNoiseConfig,
    ImageNoiseConfig,
    LightingConfig,
    SceneConfig,
    SynthConfig,
)
from zeropose.synth.depth_noise import degrade_depth, depth_edges, grazing_angles_deg, projector_shadow
from zeropose.synth.generate import GenerationTiming, generate_dataset, timed_generate
from zeropose.synth.image import RawImage, SynthImage, finish_image, render_image, render_raw
from zeropose.synth.image_noise import degrade_rgb
from zeropose.synth.lighting import kelvin_to_rgb

__all__ = [
    "MODES",
    "CameraConfig",
    "DepthNoiseConfig",
    "ImageNoiseConfig",
    "LightingConfig",
    "SceneConfig",
    "SynthConfig",
    "SynthImage",
    "GenerationTiming",
    "generate_dataset",
    "render_image",
    "render_raw",
    "finish_image",
    "RawImage",
    "timed_generate",
    "degrade_depth",
    "depth_edges",
    "grazing_angles_deg",
    "projector_shadow",
    "degrade_rgb",
    "kelvin_to_rgb",
]
