"""End-to-end tests of ``zeropose eval`` / ``evaluate_dataset`` on a tiny rendered BOP dataset.

The dataset is built here: two coloured, non-symmetric procedural objects (PLY, mm), two
frames of a tabletop rendered with ``Renderer.render_scene`` (clean depth), the GT written in
BOP format (scene_camera / scene_gt / scene_gt_info, mask_visib, BOP19 targets).
"""

from __future__ import annotations

import json
import math
import os
import shutil
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")

import cv2
import numpy as np
import pytest
import trimesh

from zeropose.bop.evaluate import EvalConfig, evaluate_dataset, registration_config_for, score_subset, template_cache_key
from zeropose.bop.io import read_bop_csv, read_coco_results
from zeropose.geometry import look_at, make_transform
from zeropose.registration.config import RegistrationConfig

W, H = 320, 240
K = np.array([[300.0, 0.0, 159.5], [0.0, 300.0, 119.5], [0.0, 0.0, 1.0]])
DEPTH_SCALE = 0.1  # mm per PNG unit
TEMPLATES = 12


def _box(extents, colour, offset=(0, 0, 0)):
    b = trimesh.creation.box(extents)
    b.apply_translation(offset)
    b.visual.vertex_colors = list(colour) + [255]
    return b


def _object_1() -> trimesh.Trimesh:
    """An L of two boxes, red and blue, 80 x 60 x 24 mm."""
    return trimesh.util.concatenate([_box((80, 24, 24), (200, 40, 40), (0, -18, 0)), _box((24, 40, 24), (40, 60, 210), (-28, 14, 0))])


def _object_2() -> trimesh.Trimesh:
    """A slab with an off-centre tower, green and yellow, 90 x 50 x 56 mm."""
    return trimesh.util.concatenate([_box((90, 50, 20), (40, 170, 60), (0, 0, -18)), _box((26, 26, 36), (230, 200, 30), (25, 8, 10))])


def _resting(mesh: trimesh.Trimesh, xy, yaw_deg: float) -> np.ndarray:
    a = np.radians(yaw_deg)
    R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])
    zmin = (np.asarray(mesh.vertices) @ R.T)[:, 2].min()
    return make_transform(R, [xy[0], xy[1], -zmin])


def _write_png(path: Path, img: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    assert cv2.imwrite(str(path), img)


def build_dataset(root: Path, renderer) -> Path:
    """Write the tiny BOP dataset under ``root``; returns the dataset folder."""
    from zeropose.mesh import load_mesh, write_models_info

    meshes = {1: _object_1(), 2: _object_2()}
    (root / "models").mkdir(parents=True)
    infos = {}
    for obj, m in meshes.items():
        p = root / "models" / f"obj_{obj:06d}.ply"
        p.write_bytes(m.export(file_type="ply"))
        infos[obj] = load_mesh(p, units="mm").info
    write_models_info(infos, root / "models" / "models_info.json")

    plane = _box((700, 700, 10), (110, 105, 100), (0, 0, -5))
    placements = [(1, (-70, -30), 20), (2, (60, 40), -40), (1, (5, 75), 150)]
    cams = [look_at(np.array([0.0, -300.0, 330.0]), np.zeros(3)), look_at(np.array([160.0, -250.0, 320.0]), np.array([0.0, 10.0, 0.0]))]
    scene = root / "test" / "000001"
    cam_json, gt_json, info_json, targets = {}, {}, {}, []
    for im_id, cam_from_world in enumerate(cams):
        poses = [cam_from_world @ _resting(meshes[o], xy, yaw) for o, xy, yaw in placements]
        r = renderer.render_scene([plane] + [meshes[o] for o, _, _ in placements], [cam_from_world] + poses, K, (W, H))
        _write_png(scene / "rgb" / f"{im_id:06d}.png", r.rgb)
        _write_png(scene / "depth" / f"{im_id:06d}.png", np.round(r.depth / DEPTH_SCALE).astype(np.uint16))
        cam_json[str(im_id)] = {"cam_K": K.reshape(-1).tolist(), "depth_scale": DEPTH_SCALE}
        gts, gis = [], []
        for k, ((o, _, _), T) in enumerate(zip(placements, poses)):
            visib = r.instance == k + 1
            full = renderer.render(meshes[o], T, K, (W, H)).mask
            _write_png(scene / "mask_visib" / f"{im_id:06d}_{k:06d}.png", visib.astype(np.uint8) * 255)
            gts.append({"cam_R_m2c": T[:3, :3].reshape(-1).tolist(), "cam_t_m2c": T[:3, 3].tolist(), "obj_id": o})
            gis.append({"px_count_all": int(full.sum()), "px_count_visib": int(visib.sum()),
                        "visib_fract": float(visib.sum() / max(1, full.sum()))})
        gt_json[str(im_id)], info_json[str(im_id)] = gts, gis
        targets += [{"scene_id": 1, "im_id": im_id, "obj_id": 1, "inst_count": 2}, {"scene_id": 1, "im_id": im_id, "obj_id": 2, "inst_count": 1}]
    for name, data in (("scene_camera", cam_json), ("scene_gt", gt_json), ("scene_gt_info", info_json)):
        (scene / f"{name}.json").write_text(json.dumps(data))
    (root / "test_targets_bop19.json").write_text(json.dumps(targets))
    return root


@pytest.fixture(scope="module")
def work(tmp_path_factory, renderer):
    root = tmp_path_factory.mktemp("evalds")
    return {"ds": build_dataset(root / "tinybop", renderer), "cache": root / "cache", "out": root / "reports"}


def _cfg(work, name: str, **kw) -> EvalConfig:
    return EvalConfig(out_dir=work["out"] / name, cache_dir=work["cache"], num_templates=TEMPLATES, progress=False, gallery_frames=1, **kw)


def _check_scores_in_unit_interval(res) -> None:
    s = res.scores
    for v in (s.ar, s.ar_vsd, s.ar_mssd, s.ar_mspd):
        assert 0.0 <= v <= 1.0
    assert math.isclose(s.ar, (s.ar_vsd + s.ar_mssd + s.ar_mspd) / 3.0)
    assert s.n_targets == 3 * len(res.images)  # 3 valid GT instances per image
    assert sum(b.n_targets for b in s.per_object.values()) == s.n_targets
    assert sum(b.n_targets for b in s.per_visibility.values()) == s.n_targets
    for im in res.images:
        assert 0.0 <= im.recall <= 1.0
    assert -1.0 <= res.segmentation.map <= 1.0


def _check_files(res) -> None:
    for kind in ("csv", "coco", "report", "scores", "recall_curves", "time_breakdown", "gallery"):
        assert Path(res.files[kind]).is_file(), kind
    assert Path(res.files["csv"]).name == f"{res.label}_tinybop-test.csv"
    rows = read_bop_csv(res.files["csv"])
    assert rows == list(res.pose_rows)
    assert {(r.scene_id, r.im_id) for r in rows} <= {(1, 0), (1, 1)}
    segs = read_coco_results(res.files["coco"])
    assert len(segs) == len(res.seg_rows)
    text = Path(res.files["report"]).read_text()
    for word in ("AR_VSD", "AR_MSSD", "AR_MSPD", "mAP", "Per object", "Per visibility", "discovery", "registration", "## Config"):
        assert word in text
    assert Path(res.files["gallery"]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def gt_mask_result(work, renderer):
    return evaluate_dataset(work["ds"], _cfg(work, "gt", gt_masks=True, top_k=2), renderer=renderer)


def test_gt_masks_on_clean_depth_gives_high_ar(gt_mask_result):
    res = gt_mask_result
    _check_scores_in_unit_interval(res)
    _check_files(res)
    # GT masks + clean depth: the pose stage alone decides, and it should get most poses.
    assert res.scores.ar_mssd >= 0.7
    assert res.scores.ar >= 0.6
    assert res.errors.n_matched >= 5
    assert res.errors.viewpoint_template_deg_median < 40.0
    for im in res.images:
        assert im.total_s >= im.registration_s >= 0.0
    # The segmentation GT is the mask fed in: every valid GT mask comes back (AP50 = 1).
    assert res.segmentation.ap50 > 0.99


def test_dor_end_to_end_and_template_cache(work, renderer, gt_mask_result):
    res = evaluate_dataset(work["ds"], _cfg(work, "dor", top_k=2, max_images=1, registration_seed=3), renderer=renderer)
    _check_scores_in_unit_interval(res)
    _check_files(res)
    assert res.label == "zeropose-dor-top2-t12-rs3"
    assert res.settings["pipeline"]["registration"]["seed"] == 3
    # the GT-masks run onboarded both objects with the same config (the registration seed is not part of it)
    assert res.onboarding_cache_hits == 2
    assert res.mean_timings_s["total"] > 0
    assert len(list(work["cache"].glob("*.npz"))) == 2


def test_grey_cad_onboards_grey_templates_cached_apart(tmp_path, work, renderer):
    from zeropose.onboarding import load_template_set

    def run(name, **kw):
        cfg = replace(_cfg(work, name, gt_masks=True, top_k=2, max_images=1, **kw), cache_dir=tmp_path / "cache")
        return evaluate_dataset(work["ds"], cfg, renderer=renderer)

    colour = run("c")
    grey = run("g", grey_cad=True)
    _check_scores_in_unit_interval(grey)
    assert grey.label == "zeropose-dor-gtmasks-greycad-top2-t12"
    assert grey.onboarding_cache_hits == 0  # the coloured templates just made are not reused
    sets = [load_template_set(p) for p in (tmp_path / "cache").glob("*.npz")]
    assert len(sets) == 4 and sorted(ts.has_colors for ts in sets) == [False, False, True, True]
    again = run("g2", grey_cad=True)
    assert again.onboarding_cache_hits == 2 and again.scores.ar == grey.scores.ar
    assert colour.onboarding_cache_hits == 0


@pytest.fixture(scope="module")
def baseline_result(work, renderer):
    return evaluate_dataset(work["ds"], _cfg(work, "base", method="baseline"), renderer=renderer)


def test_baseline_end_to_end(baseline_result):
    res = baseline_result
    _check_scores_in_unit_interval(res)
    _check_files(res)
    assert res.onboarding_s == 0.0
    # one pose per target object per image
    per = {}
    for r in res.pose_rows:
        per[(r.im_id, r.obj_id)] = per.get((r.im_id, r.obj_id), 0) + 1
    assert max(per.values()) == 1
    assert all(math.isnan(e.viewpoint_template_deg) for e in res.instance_errors)


def test_score_subset_matches_full_run_and_restricts_images(work, renderer, baseline_result):
    res = baseline_result
    full = score_subset(work["ds"], res, len(res.images), renderer=renderer)
    assert full.scores.ar == res.scores.ar and full.n_images == len(res.images)
    assert full.map == pytest.approx(res.map)
    one = score_subset(work["ds"], res, 1, renderer=renderer)
    assert one.n_images == 1 and one.scores.n_targets == 3
    assert one.seconds_per_image == pytest.approx(res.images[0].total_s)


def test_cli_eval_returns_zero(work, capsys):
    from zeropose.cli import main

    out = work["out"] / "cli"
    rc = main(["eval", str(work["ds"]), "--out", str(out), "--method", "baseline", "--max-images", "1", "--no-vsd", "--no-progress"])
    assert rc == 0
    assert "AR" in capsys.readouterr().out
    rows = read_bop_csv(out / "globalreg-baseline_tinybop-test.csv")
    assert {r.im_id for r in rows} == {0}
    summary = json.loads((out / "scores.json").read_text())
    assert summary["ar_vsd"] is None and summary["n_images"] == 1


def test_missing_masks_skip_map_and_refuse_gt_mask_mode(tmp_path, work, renderer):
    ds = tmp_path / "nomasks"
    shutil.copytree(work["ds"], ds, ignore=shutil.ignore_patterns("mask_visib"))
    cfg = EvalConfig(method="baseline", max_images=1, vsd=False, progress=False)
    res = evaluate_dataset(ds, cfg, renderer=renderer)
    assert res.segmentation is None and math.isnan(res.map)
    assert "mask_visib" in res.segmentation_note
    assert res.files == {}
    with pytest.raises(ValueError, match="mask_visib"):
        evaluate_dataset(ds, EvalConfig(gt_masks=True, progress=False), renderer=renderer)


def test_unnormalised_registration_matches_normalised_for_reference_radius():
    base = RegistrationConfig()
    for r in (10.0, 57.5, 400.0):
        mm = registration_config_for(False, r, base)
        assert not mm.normalize
        # an object of radius r sees the same lengths in mm as the normalised config gives it
        for name in ("coarse_voxel", "fine_voxel", "meanshift_bandwidth"):
            assert math.isclose(getattr(mm, name), getattr(base, name) * r)
        assert mm.ransac_distance_factor == base.ransac_distance_factor
    assert registration_config_for(True, None, base) is base
    with pytest.raises(ValueError):
        registration_config_for(False, None, base)


def test_template_cache_key_tracks_mesh_bytes_and_config(tmp_path):
    from zeropose.onboarding import OnboardingConfig

    a, b = tmp_path / "a.ply", tmp_path / "b.ply"
    a.write_bytes(_object_1().export(file_type="ply"))
    b.write_bytes(_object_2().export(file_type="ply"))
    cfg = OnboardingConfig(num_templates=12)
    k = template_cache_key(a, cfg, "handcrafted", "1")
    assert k == template_cache_key(a, OnboardingConfig(num_templates=12), "handcrafted", "1")
    others = {
        template_cache_key(b, cfg, "handcrafted", "1"),
        template_cache_key(a, replace(cfg, num_templates=42), "handcrafted", "1"),
        template_cache_key(a, replace(cfg, geometry=registration_config_for(False, 50.0)), "handcrafted", "1"),
        template_cache_key(a, cfg, "handcrafted", "2"),
        template_cache_key(a, cfg, "handcrafted", "1", grey=True),
    }
    assert k not in others and len(others) == 5
    assert template_cache_key(a, cfg, "handcrafted", "1", grey=False) == k  # existing caches stay valid


def test_eval_config_validation_and_labels():
    with pytest.raises(ValueError):
        EvalConfig(method="nope")
    with pytest.raises(ValueError):
        EvalConfig(top_k=0)
    with pytest.raises(ValueError):
        EvalConfig(method="baseline", gt_masks=True)
    assert EvalConfig().method_label == "zeropose-dor"
    assert EvalConfig(viewpoint_filtering=False, normalization=False, top_k=1).method_label == "zeropose-dor-novpf-nonorm-top1"
    assert EvalConfig(label="my_method").method_label == "my-method"
    assert EvalConfig(grey_cad=True).method_label == "zeropose-dor-greycad"
    assert EvalConfig(registration_seed=2).method_label == "zeropose-dor-rs2"  # seeded runs do not overwrite
    with pytest.raises(ValueError, match="registration_seed"):
        EvalConfig(registration_seed=-1)
    with pytest.raises(ValueError, match="grey_cad"):
        EvalConfig(method="baseline", grey_cad=True)
