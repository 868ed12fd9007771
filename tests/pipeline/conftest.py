import os
import sys

sys.path.insert(0, os.path.dirname(__file__))

import pytest  # noqa: E402

from scenes import build_scene, object_a, object_b  # noqa: E402


@pytest.fixture(scope="session")
def world():
    """Two onboarded objects (A, B) and a rendered tabletop with five instances and a distractor:
    (template sets, RenderOutput, [(object id, cam_from_model)], K)."""
    from zeropose.mesh import load_mesh
    from zeropose.onboarding import OnboardingConfig, onboard
    from zeropose.render import Renderer

    ren = Renderer()
    sets = []
    for oid, mesh in (("A", object_a()), ("B", object_b())):
        model = load_mesh(mesh.export(file_type="ply"), units="mm", file_type="ply")
        sets.append(onboard(model, OnboardingConfig(num_templates=42), object_id=oid, renderer=ren))
    models, poses, ids, K = build_scene()
    scene = ren.render_scene(models, poses, K, (640, 480), shading="lit", light_intensity=2.0)
    ren.close()
    truth = [(oid, T) for oid, T in zip(ids, poses) if oid is not None]
    return sets, scene, truth, K
