"""HandcraftedBackend on rendered views: object identity (image level), viewpoint (patch
level S_p), background rejection.

Templates: 42 icosphere views of each procedural object, light from the camera. Scene
crops: random viewpoints, light from elsewhere, brightness x0.7..1.4, colour temperature
+-15 %, sensor noise, a random constant background (see ``hc_render``). The thresholds sit
below the rates measured with these seeds (reported by the backend's author), not at them.
"""

from __future__ import annotations

import os

os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")  # before anything imports OpenGL

import numpy as np  # noqa: E402
import pytest  # noqa: E402

pytest.importorskip("pyrender")

from hc_render import (  # noqa: E402
    Light,
    Views,
    clutter_crops,
    icosphere_dirs,
    make_objects,
    optical_axes,
    patch_scores,
    random_dirs,
    scene_crops,
    template_crops,
)

from zeropose.visual.handcrafted import HandcraftedBackend  # noqa: E402

N_SCENE = 24


@pytest.fixture(scope="module")
def rendered():
    try:
        views = Views()
    except Exception as exc:  # no offscreen GL here
        pytest.skip(f"offscreen rendering unavailable: {exc}")
    try:
        rng = np.random.default_rng(11)
        dirs = icosphere_dirs()
        out = {}
        for name, mesh in make_objects().items():
            templates = template_crops(views, mesh, dirs, Light())
            scenes = scene_crops(views, mesh, random_dirs(N_SCENE, rng), rng, max_roll=180.0 if name == "block" else 10.0)
            out[name] = (templates, scenes)
    finally:
        views.close()
    return out


@pytest.fixture(scope="module")
def embedded(rendered):
    be = HandcraftedBackend()
    return {n: (be.embed(t[0], t[1]), be.embed(s[0], s[1])) for n, (t, s) in rendered.items()}


def test_object_identity_under_lighting_change(embedded):
    names = list(embedded)
    correct, margins = 0, []
    for n in names:
        scene = embedded[n][1]
        best = np.stack([(scene.image @ embedded[m][0].image.T).max(axis=1) for m in names], axis=1)
        correct += int(np.sum(best.argmax(axis=1) == names.index(n)))
        others = np.delete(best, names.index(n), axis=1).max(axis=1)
        margins.append(best[:, names.index(n)] - others)
    rate = correct / (len(names) * N_SCENE)
    assert rate >= 0.9, rate
    assert np.median(np.concatenate(margins)) > 0.05


def test_viewpoint_top5_under_any_roll(rendered, embedded):
    """For the non-symmetric block (scene roll uniform in +-180 deg) the template nearest in
    viewing direction is among the top-5 by S_p for most views, far above chance (5/42)."""
    templates, scene = embedded["block"]
    t_axes = optical_axes(rendered["block"][0][2])
    s_axes = optical_axes(rendered["block"][1][2])
    hits, errs = 0, []
    for j in range(N_SCENE):
        sp = patch_scores(scene.patches[j], scene.patch_valid[j], templates.patches, templates.patch_valid)
        ang = np.degrees(np.arccos(np.clip(t_axes @ s_axes[j], -1, 1)))
        top5 = np.argsort(-sp)[:5]
        hits += int(np.argmin(ang) in top5)
        errs.append(ang[top5].min())
    assert hits / N_SCENE >= 0.8, hits
    assert np.median(errs) < 25.0


def test_background_clutter_scores_lower(embedded):
    be = HandcraftedBackend()
    clutter = be.embed(*clutter_crops(30, np.random.default_rng(3)))
    all_templates = np.concatenate([t.image for t, _ in embedded.values()])
    clutter_best = (clutter.image @ all_templates.T).max(axis=1)
    own_best = np.concatenate([(s.image @ t.image.T).max(axis=1) for t, s in embedded.values()])
    auc = float((own_best[:, None] > clutter_best[None, :]).mean())
    assert auc >= 0.95, auc
