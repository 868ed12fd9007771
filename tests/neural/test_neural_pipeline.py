"""The pipeline end to end with the neural backends (random weights, official checkpoint layouts).

DINOv2 ViT-S/14 and FastSAM-s are built here with random weights and saved as their projects
publish them, so nothing is downloaded. With random weights the outputs mean nothing: these tests
check that every stage runs (onboarding, proposals, association, orientation, registration), the
result types and invariants, and that templates made by another visual backend are refused.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh

torch = pytest.importorskip("torch")
pytest.importorskip("timm")
pytest.importorskip("torchvision")
from zeropose.backends_report import set_offline_env  # noqa: E402

set_offline_env()  # before ultralytics is imported
ultralytics = pytest.importorskip("ultralytics")

from zeropose.discovery.fastsam import FastSAMBackend  # noqa: E402
from zeropose.geometry import look_at, make_transform  # noqa: E402
from zeropose.mesh import load_mesh  # noqa: E402
from zeropose.onboarding import OnboardingConfig, onboard, template_set_from_bytes, template_set_to_bytes  # noqa: E402
from zeropose.pipeline import BackendMismatchError, Estimator, Frame, FrameResult, Instance, PipelineConfig  # noqa: E402
from zeropose.pipeline.results import PoseEstimate, StageTimings  # noqa: E402
from zeropose.visual import create_visual_backend  # noqa: E402
from zeropose.visual.dinov2 import DINOv2Backend  # noqa: E402
from neural_checkpoints import build_ultralytics, random_official_state, save_ultralytics_checkpoint  # noqa: E402

W, H = 320, 240
K = np.array([[300.0, 0.0, 159.5], [0.0, 300.0, 119.5], [0.0, 0.0, 1.0]])
NUM_TEMPLATES = 6
# Random networks give near-uniform scores: accept every proposal and id so that each stage runs.
RUN_ALL = dict(score_threshold=-1.0, gate_3d=False, max_proposals=4, max_instances=2, min_quality=0.0)


# --------------------------------------------------------------------------- checkpoints


# --------------------------------------------------------------------------- scene


def box(extents, colour, offset=(0.0, 0.0, 0.0)) -> trimesh.Trimesh:
    b = trimesh.creation.box(extents)
    b.apply_translation(offset)
    b.visual.vertex_colors = list(colour) + [255]
    return b


def object_meshes() -> dict[str, trimesh.Trimesh]:
    """Two small two-coloured boxes (mm), each non-symmetric."""
    a = trimesh.util.concatenate([box((60, 30, 24), (200, 40, 40)), box((20, 20, 20), (40, 60, 210), (15, 0, 22))])
    b = trimesh.util.concatenate([box((40, 40, 40), (40, 170, 60)), box((40, 12, 12), (230, 200, 30), (0, 26, 0))])
    return {"A": a, "B": b}


def resting(mesh: trimesh.Trimesh, xy, yaw_deg: float) -> np.ndarray:
    """world_from_model of ``mesh`` standing on the plane z = 0 at ``xy``, turned by ``yaw_deg`` about z."""
    a = np.radians(yaw_deg)
    R = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    zmin = (np.asarray(mesh.vertices) @ R.T)[:, 2].min()
    return make_transform(R, [xy[0], xy[1], -zmin])


@pytest.fixture(scope="module")
def models():
    return {oid: load_mesh(m.export(file_type="ply"), units="mm", file_type="ply") for oid, m in object_meshes().items()}


@pytest.fixture(scope="module")
def frame(models, renderer):
    """(W x H) RGB-D frame: the two objects on a grey plane, seen obliquely from ~450 mm."""
    cam_from_world = look_at(np.array([0.0, -300.0, 340.0]), np.array([0.0, 0.0, 0.0]))
    plane = box((600, 600, 10), (110, 105, 100), (0, 0, -5))
    meshes = object_meshes()
    scene = [plane, models["A"], models["B"]]
    poses = [cam_from_world, cam_from_world @ resting(meshes["A"], (-50, 10), 30),
             cam_from_world @ resting(meshes["B"], (55, -15), -20)]
    out = renderer.render_scene(scene, poses, K, (W, H))
    assert {1, 2} <= set(np.unique(out.instance))  # both objects visible
    return Frame.create(out.rgb, out.depth, K)


@pytest.fixture(scope="module")
def dinov2(tmp_path_factory):
    path = tmp_path_factory.mktemp("dinov2") / "dinov2_vits14_pretrain.pth"
    torch.save(random_official_state(384, 12, seed=3), path)
    return DINOv2Backend(path, arch="vits14")


@pytest.fixture(scope="module")
def fastsam(tmp_path_factory):
    path = tmp_path_factory.mktemp("fastsam") / "FastSAM-s.pt"
    save_ultralytics_checkpoint(build_ultralytics("yolov8s-seg.yaml", nc=1, seed=1), path)
    return FastSAMBackend(path, imgsz=320, conf=0.001, min_area=64, max_det=20)


@pytest.fixture(scope="module")
def handcrafted():
    return create_visual_backend("handcrafted")


def _onboard(models, renderer, visual, name):
    cfg = OnboardingConfig(num_templates=NUM_TEMPLATES, visual_backend=name)
    return [onboard(m, cfg, object_id=oid, visual=visual, renderer=renderer) for oid, m in models.items()]


@pytest.fixture(scope="module")
def dino_sets(models, renderer, dinov2):
    return _onboard(models, renderer, dinov2, "dinov2")


@pytest.fixture(scope="module")
def hc_sets(models, renderer, handcrafted):
    return _onboard(models, renderer, handcrafted, "handcrafted")


@pytest.fixture(scope="module")
def neural_result(frame, dinov2, fastsam, dino_sets):
    est = Estimator(PipelineConfig(visual_backend="dinov2", proposal_backend="fastsam", **RUN_ALL),
                    visual=dinov2, proposals=fastsam)
    return est, est.estimate(frame, dino_sets)


# --------------------------------------------------------------------------- checks


def check_result(result: FrameResult, sets, max_proposals: int, max_instances: int) -> None:
    """Types, shapes and invariants every FrameResult must satisfy (no accuracy)."""
    assert isinstance(result, FrameResult) and isinstance(result.timings, StageTimings)
    t = result.timings
    assert all(v >= 0.0 for v in dataclasses.asdict(t).values())
    assert t.proposals + t.embedding <= t.discovery + 1e-6
    assert t.discovery + t.orientation + t.registration <= t.total + 1e-6
    assert 0 < result.num_proposals <= max_proposals
    assert 0 < len(result.instances) <= max_instances
    by_id = {ts.object_id: ts for ts in sets}
    scores = [inst.score for inst in result.instances]
    assert scores == sorted(scores, reverse=True)
    for inst in result.instances:
        assert isinstance(inst, Instance) and inst.object_id in by_id
        assert 0.0 <= inst.score <= 1.0 and 0.0 <= inst.visibility <= 1.0
        assert np.isfinite([inst.discovery_score, inst.patch_score]).all()
        assert inst.mask.shape == (H, W) and inst.mask.dtype == bool and inst.mask.any()
        ys, xs = np.nonzero(inst.mask)
        assert inst.bbox == (xs.min(), ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1)
        assert all(isinstance(v, int) for v in inst.bbox)
        if inst.pose is not None:
            p = inst.pose
            assert isinstance(p, PoseEstimate)
            assert p.cam_from_model.shape == (4, 4) and p.cam_from_model.dtype == np.float64
            assert np.isfinite(p.cam_from_model).all()
            np.testing.assert_allclose(p.R @ p.R.T, np.eye(3), atol=1e-6)
            assert np.linalg.det(p.R) == pytest.approx(1.0, abs=1e-6)
            np.testing.assert_array_equal(p.cam_from_model[3], [0, 0, 0, 1])
            assert 0.0 <= p.depth_fit <= 1.0 and p.chamfer_mm >= 0.0 and p.depth_fit_tol_mm > 0.0
            n = by_id[inst.object_id].num_templates
            # (the estimator may try candidates beyond the top-k, so template_index need not be among them)
            assert 0 <= p.template_index < n and isinstance(p.template_index, int)
            assert all(0 <= k < n for k in p.viewpoint_candidates)
            assert len(set(p.viewpoint_candidates)) == len(p.viewpoint_candidates) <= n


def test_dinov2_onboarding_records_backend_and_embeds(dino_sets, dinov2):
    for ts in dino_sets:
        assert ts.num_templates == NUM_TEMPLATES
        assert (ts.visual_backend, ts.visual_version) == ("dinov2", dinov2.version)
        assert ts.image_emb.shape == (NUM_TEMPLATES, 384) and ts.image_emb.dtype == np.float32
        assert ts.patch_emb.shape == (NUM_TEMPLATES, 256, 384)
        assert ts.patch_valid.shape == (NUM_TEMPLATES, 256) and ts.patch_valid.any(axis=1).all()
        np.testing.assert_allclose(np.linalg.norm(ts.image_emb, axis=1), 1.0, atol=1e-4)
    # the stored embeddings are the backend's embeddings of the stored crops
    ts = dino_sets[-1]
    again = dinov2.embed(ts.crops_rgb[-1:], ts.crops_mask[-1:])
    np.testing.assert_allclose(again.image, ts.image_emb[-1:], atol=1e-5)
    np.testing.assert_array_equal(again.patch_valid, ts.patch_valid[-1:])


def test_dinov2_fastsam_pipeline_runs_end_to_end(neural_result, dino_sets, dinov2, fastsam):
    est, result = neural_result
    assert result.backends == {"visual": f"dinov2@{dinov2.version}", "proposals": f"fastsam@{fastsam.version}"}
    check_result(result, dino_sets, RUN_ALL["max_proposals"], RUN_ALL["max_instances"])
    assert any(inst.pose is not None for inst in result.instances)  # registration ran


def test_pipeline_is_deterministic_and_accepts_stored_templates(neural_result, frame, dino_sets):
    est, first = neural_result
    reloaded = [template_set_from_bytes(template_set_to_bytes(ts)) for ts in dino_sets]
    again = est.estimate(frame, reloaded)
    assert again.num_proposals == first.num_proposals
    assert [(i.object_id, i.bbox) for i in again.instances] == [(i.object_id, i.bbox) for i in first.instances]
    for a, b in zip(again.instances, first.instances):
        np.testing.assert_array_equal(a.mask, b.mask)
        assert a.score == pytest.approx(b.score, abs=1e-6)  # templates are stored as they were made


def test_given_masks_skip_fastsam_and_still_register(neural_result, frame, dino_sets):
    est, first = neural_result
    m = first.instances[0].mask
    result = est.estimate(frame, dino_sets, masks=[(first.instances[0].object_id, m)])
    assert result.num_proposals == 1 and result.timings.proposals == 0.0
    assert len(result.instances) == 1 and np.array_equal(result.instances[0].mask, m)


def test_handcrafted_templates_refused_by_dinov2_estimator(frame, hc_sets, dinov2, fastsam):
    est = Estimator(PipelineConfig(visual_backend="dinov2", proposal_backend="fastsam"), visual=dinov2, proposals=fastsam)
    with pytest.raises(BackendMismatchError) as info:
        est.estimate(frame, hc_sets)
    msg = str(info.value)
    assert "handcrafted" in msg and "dinov2" in msg and dinov2.version in msg
    assert all(ts.object_id in msg for ts in hc_sets)
    assert isinstance(info.value, ValueError)


def test_dinov2_templates_of_other_weights_or_backend_refused(frame, dino_sets, dinov2, fastsam, handcrafted):
    other = [dataclasses.replace(dino_sets[0], visual_version="vits14-000000000000"), dino_sets[1]]
    est = Estimator(PipelineConfig(visual_backend="dinov2", proposal_backend="fastsam"), visual=dinov2, proposals=fastsam)
    with pytest.raises(BackendMismatchError, match="vits14-000000000000") as info:
        est.estimate(frame, other)
    assert dino_sets[0].object_id in str(info.value) and f"'{dino_sets[1].object_id}'" not in str(info.value)
    hc_est = Estimator(PipelineConfig(proposal_backend="fastsam"), visual=handcrafted, proposals=fastsam)
    with pytest.raises(BackendMismatchError, match="handcrafted@1"):
        hc_est.estimate(frame, dino_sets)


def test_fastsam_proposals_with_handcrafted_visual(frame, hc_sets, handcrafted, fastsam):
    est = Estimator(PipelineConfig(visual_backend="handcrafted", proposal_backend="fastsam", **RUN_ALL),
                    visual=handcrafted, proposals=fastsam)
    result = est.estimate(frame, hc_sets)
    assert result.backends == {"visual": "handcrafted@1", "proposals": f"fastsam@{fastsam.version}"}
    check_result(result, hc_sets, RUN_ALL["max_proposals"], RUN_ALL["max_instances"])
    # the same proposals as FastSAM gives on its own, capped at max_proposals
    assert result.num_proposals == min(len(fastsam.propose(frame.rgb, frame.depth_mm, frame.K)), RUN_ALL["max_proposals"])
