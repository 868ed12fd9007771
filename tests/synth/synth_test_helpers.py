"""Constants and configs shared by the synth tests (imported by conftest and the tests)."""

from __future__ import annotations

from zeropose.synth import DepthNoiseConfig, ImageNoiseConfig, SceneConfig, SynthConfig

BOX_EXTENTS = (60.0, 40.0, 30.0)
BOX_OFFSET = (5.0, -3.0, 10.0)  # the model frame is not centred on the box
CYL_RADIUS, CYL_HEIGHT = 20.0, 50.0


def tiny_config(
    seed: int = 0, noise: bool = True, images: int = 2, mode: str = "bin", depth_scale: float = 0.1, symmetry: bool = False
) -> SynthConfig:
    """1 scene of ``images`` images with 1-2 instances of each test object and one distractor."""
    return SynthConfig(
        detect_symmetry=symmetry,
        num_scenes=1,
        images_per_scene=images,
        seed=seed,
        depth_scale=depth_scale,
        scene=SceneConfig(mode=mode, instances_per_object=(1, 2), distractors=(1, 1), density=0.8),
        depth_noise=DepthNoiseConfig(enabled=noise),
        image_noise=ImageNoiseConfig(enabled=noise),
    )
