"""Shared fixtures: two small procedural objects saved as PLY, and tiny generated datasets."""

from __future__ import annotations

import numpy as np
import pytest
from synth_test_helpers import BOX_EXTENTS, BOX_OFFSET, CYL_HEIGHT, CYL_RADIUS, tiny_config

from zeropose.synth import generate_dataset


def _coloured(mesh, rgb):
    mesh.visual.vertex_colors = np.tile(np.array([*rgb, 255], dtype=np.uint8), (len(mesh.vertices), 1))
    return mesh


@pytest.fixture(scope="session")
def model_paths(tmp_path_factory):
    import trimesh

    d = tmp_path_factory.mktemp("models_src")
    box = _coloured(trimesh.creation.box(BOX_EXTENTS), (200, 60, 40))
    box.apply_translation(BOX_OFFSET)
    cyl = _coloured(trimesh.creation.cylinder(radius=CYL_RADIUS, height=CYL_HEIGHT, sections=32), (40, 90, 210))
    paths = {1: d / "box.ply", 2: d / "cyl.ply"}
    paths[1].write_bytes(box.export(file_type="ply"))
    paths[2].write_bytes(cyl.export(file_type="ply"))
    return paths


@pytest.fixture(scope="session")
def renderer():
    from zeropose.render import Renderer

    r = Renderer(mesh_cache=64)
    yield r
    r.close()


@pytest.fixture(scope="session")
def clean_dataset(model_paths, tmp_path_factory):
    """Noise off, depth in 0.1 mm units: depth is the exact rendered depth, quantised."""
    return generate_dataset(model_paths, tmp_path_factory.mktemp("clean"), tiny_config(noise=False))


@pytest.fixture(scope="session")
def noisy_dataset(model_paths, tmp_path_factory):
    return generate_dataset(model_paths, tmp_path_factory.mktemp("noisy"), tiny_config(noise=True))
