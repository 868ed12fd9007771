import pytest
import trimesh

from zeropose.onboarding import OnboardingConfig, onboard


def coloured_l_shape() -> trimesh.Trimesh:
    """A small non-symmetric object (mm): an L of two boxes with per-part vertex colours."""
    a = trimesh.creation.box((60.0, 20.0, 20.0))
    b = trimesh.creation.box((20.0, 40.0, 20.0))
    b.apply_translation((-20.0, 30.0, 0.0))
    a.visual.vertex_colors = [200, 40, 40, 255]
    b.visual.vertex_colors = [40, 40, 200, 255]
    return trimesh.util.concatenate([a, b])


def ply_bytes(mesh: trimesh.Trimesh) -> bytes:
    return mesh.export(file_type="ply")


@pytest.fixture(scope="session")
def l_model():
    from zeropose.mesh import load_mesh

    return load_mesh(ply_bytes(coloured_l_shape()), units="mm", file_type="ply")


@pytest.fixture(scope="session")
def l_templates(l_model):
    return onboard(l_model, OnboardingConfig(num_templates=12), object_id="L")
