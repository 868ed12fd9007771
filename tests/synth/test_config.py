"""Config validation and serialisation."""

from __future__ import annotations

import dataclasses
import json

import pytest

from zeropose.synth import CameraConfig, DepthNoiseConfig, LightingConfig, SceneConfig, SynthConfig


@pytest.mark.parametrize(
    "make",
    [
        lambda: SceneConfig(mode="pile"),
        lambda: SceneConfig(instances_per_object=(3, 1)),
        lambda: SceneConfig(density=0.0),
        lambda: CameraConfig(elevation_deg=(30.0, 120.0)),
        lambda: DepthNoiseConfig(edge_drop_prob=1.5),
        lambda: LightingConfig(color_temperature_k=(500.0, 3000.0)),
        lambda: SynthConfig(depth_scale=0.0),
        lambda: SynthConfig(images_per_scene=0),
        lambda: SynthConfig(split="a/b"),
    ],
)
def test_bad_settings_raise_value_error(make):
    with pytest.raises(ValueError):
        make()


def test_config_is_json_serialisable_and_overridable():
    cfg = SynthConfig().with_overrides(seed=5, depth_scale=0.1)
    d = json.loads(json.dumps(cfg.to_dict()))
    assert d["seed"] == 5 and d["depth_scale"] == 0.1 and d["scene"]["mode"] == "bin"
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.seed = 1
