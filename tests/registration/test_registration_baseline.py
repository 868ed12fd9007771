import numpy as np
import pytest

from registration_synth import camera_on_direction, pose_errors
from zeropose.registration import RegistrationConfig, RegistrationError, global_registration_baseline


def test_baseline_easy_case(obj):
    rng = np.random.default_rng(0)
    model = obj.points[rng.choice(len(obj.points), 4000, replace=False)]
    gt = camera_on_direction(obj, [0.3, -0.5, 0.8], distance=500.0, inplane_deg=40.0)
    scene_model = obj.points[rng.choice(len(obj.points), 4000, replace=False)]  # other samples, same surface
    scene = (scene_model @ gt[:3, :3].T + gt[:3, 3]).astype(np.float32)
    T, fitness = global_registration_baseline(scene, model, voxel_mm=0.05 * obj.radius, config=RegistrationConfig())
    assert T.shape == (4, 4) and T.dtype == np.float64
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9)
    assert 0.5 < fitness <= 1.0
    rot, trans = pose_errors(T, gt)
    assert rot < 5.0 and trans < 5.0, (rot, trans)


def test_baseline_errors(obj):
    with pytest.raises(RegistrationError):
        global_registration_baseline(np.zeros((5, 3)), obj.points[:1000], 5.0)
    with pytest.raises(ValueError, match=r"\(5, 2\)"):
        global_registration_baseline(np.zeros((5, 2)), obj.points[:1000], 5.0)
    with pytest.raises(ValueError, match="voxel_mm"):
        global_registration_baseline(obj.points[:1000], obj.points[:1000], 0.0)
