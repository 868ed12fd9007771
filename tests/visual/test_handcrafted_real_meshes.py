"""HandcraftedBackend on renders of real CAD models (YCB-V 1 and 2 without their textures,
so plain grey; HOPE 2 textured). Skipped when the shared real data is not there."""

from __future__ import annotations

import os

os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")  # before anything imports OpenGL

import logging  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402

pytest.importorskip("pyrender")
trimesh = pytest.importorskip("trimesh")

from hc_render import (  # noqa: E402
    Light,
    Views,
    icosphere_dirs,
    optical_axes,
    patch_scores,
    random_dirs,
    scene_crops,
    template_crops,
)

from zeropose.visual.handcrafted import HandcraftedBackend  # noqa: E402

N_SCENE = 12
MESHES = {"ycbv1": "meshes/ycbv/obj_000001.ply", "ycbv2": "meshes/ycbv/obj_000002.ply", "hope2": "meshes/hope/hope_000002.ply"}


@pytest.fixture(scope="module")
def real_embedded(real_data):
    paths = {k: real_data / v for k, v in MESHES.items()}
    if not all(p.is_file() for p in paths.values()):
        pytest.skip("real meshes missing")
    # YCB-V textures are not shipped: quiet trimesh's complaint while this fixture loads them,
    # and give the level back (left at CRITICAL it hid the missing-texture note from
    # zeropose.mesh.load_mesh in every later test of the process)
    trimesh_log = logging.getLogger("trimesh")
    try:
        views = Views()
    except Exception as exc:
        pytest.skip(f"offscreen rendering unavailable: {exc}")
    be = HandcraftedBackend()
    rng = np.random.default_rng(21)
    out = {}
    try:
        for name, path in paths.items():
            old_level = trimesh_log.level
            trimesh_log.setLevel(logging.CRITICAL)
            try:
                mesh = trimesh.load(path, force="mesh")
            finally:
                trimesh_log.setLevel(old_level)
            t = template_crops(views, mesh, icosphere_dirs(), Light(intensity=7.5, ambient=0.9))
            s = scene_crops(views, mesh, random_dirs(N_SCENE, rng), rng, max_roll=180.0, light_scale=2.5)
            out[name] = (be.embed(t[0], t[1]), be.embed(s[0], s[1]), t[2], s[2])
    finally:
        views.close()
    return out


def test_real_meshes_identity(real_embedded):
    names = list(real_embedded)
    correct = 0
    for k, n in enumerate(names):
        scene = real_embedded[n][1]
        best = np.stack([(scene.image @ real_embedded[m][0].image.T).max(axis=1) for m in names], axis=1)
        correct += int(np.sum(best.argmax(axis=1) == k))
    assert correct / (len(names) * N_SCENE) >= 0.85


def test_real_textured_mesh_viewpoint(real_embedded):
    templates, scene, t_poses, s_poses = real_embedded["hope2"]
    t_axes, s_axes = optical_axes(t_poses), optical_axes(s_poses)
    hits = 0
    for j in range(N_SCENE):
        sp = patch_scores(scene.patches[j], scene.patch_valid[j], templates.patches, templates.patch_valid)
        ang = t_axes @ s_axes[j]
        hits += int(np.argmax(ang) in np.argsort(-sp)[:5])
    assert hits / N_SCENE >= 0.75
