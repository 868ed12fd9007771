import numpy as np
import pytest

from zeropose.geometry import invert_transform
from zeropose.onboarding import (
    OnboardingCancelled,
    OnboardingConfig,
    TemplateStoreError,
    load_template_set,
    onboard,
    save_template_set,
    template_set_from_bytes,
    template_set_to_bytes,
)


def test_template_set_shapes(l_templates):
    ts = l_templates
    R = ts.num_templates
    assert R == 12
    assert ts.cam_from_model.shape == (R, 4, 4)
    assert ts.crops_rgb.shape == (R, 224, 224, 3) and ts.crops_rgb.dtype == np.uint8
    assert ts.image_emb.shape[0] == R and np.allclose(np.linalg.norm(ts.image_emb, axis=1), 1, atol=1e-4)
    assert ts.patch_emb.shape[:2] == ts.patch_valid.shape and ts.patch_valid.any(axis=1).all()
    assert len(ts.geometric) == R
    assert ts.visual_backend == "handcrafted"


def test_geometric_clouds_are_the_visible_side_in_the_model_frame(l_templates):
    ts = l_templates
    for T, g in zip(ts.cam_from_model, ts.geometric):
        pts_mm = g.fine_points / g.scale
        # the points lie inside the model's bbox (model frame, never recentred)
        lo, hi = ts.info.min - 1.0, ts.info.min + ts.info.size + 1.0
        assert ((pts_mm >= lo) & (pts_mm <= hi)).all()
        # and face the template camera: they are on the camera's half of the object
        cam_centre = invert_transform(T)[:3, 3]
        view = cam_centre - ts.info.center
        assert ((pts_mm - ts.info.center) @ view).mean() > 0


def test_store_round_trip_is_exact(l_templates, tmp_path):
    path = tmp_path / "obj.npz"
    save_template_set(l_templates, path)
    back = load_template_set(path)
    assert back.equals(l_templates)
    assert template_set_to_bytes(back) == template_set_to_bytes(l_templates)
    assert not list(tmp_path.glob(".*tmp"))  # no temp file left behind


def test_onboarding_is_deterministic(l_model, l_templates):
    again = onboard(l_model, OnboardingConfig(num_templates=12), object_id="L")
    assert template_set_to_bytes(again) == template_set_to_bytes(l_templates)


def test_units_do_not_change_the_result(l_model):
    """A model declared in metres (0.001 scale) and the same in mm give identical templates."""
    from zeropose.mesh import load_mesh

    m = l_model.mesh.copy()
    m.apply_scale(0.001)
    model_m = load_mesh(m.export(file_type="ply"), units="m", file_type="ply")
    a = onboard(l_model, OnboardingConfig(num_templates=6), object_id="L")
    b = onboard(model_m, OnboardingConfig(num_templates=6), object_id="L")
    assert np.allclose(a.cam_from_model, b.cam_from_model, atol=1e-6)
    assert abs(a.diameter - b.diameter) < 1e-6
    assert np.abs(a.crops_mask.astype(int) - b.crops_mask.astype(int)).sum() < 0.001 * a.crops_mask.size


def test_truncated_or_foreign_blob_is_refused(l_templates):
    data = template_set_to_bytes(l_templates)
    with pytest.raises(TemplateStoreError):
        template_set_from_bytes(data[: len(data) // 2])
    with pytest.raises(TemplateStoreError):
        template_set_from_bytes(b"not a zip")


def test_cancel_stops_onboarding(l_model):
    with pytest.raises(OnboardingCancelled):
        onboard(l_model, OnboardingConfig(num_templates=12), object_id="L", should_cancel=lambda: True)


def test_progress_reports_every_template(l_model):
    seen = []
    onboard(l_model, OnboardingConfig(num_templates=6), object_id="L", progress=lambda d, t: seen.append((d, t)))
    assert seen[-1] == (6, 6) and [d for d, _ in seen] == list(range(1, 7))
