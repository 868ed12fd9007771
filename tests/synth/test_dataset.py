"""A generated tiny dataset is complete BOP and its ground truth agrees with the images."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from zeropose.bop.dataset import (
    load_depth,
    load_mask,
    load_models_info,
    load_rgb,
    load_scene_camera,
    load_scene_gt,
    load_scene_gt_info,
    load_targets,
)
from zeropose.geometry import backproject, invert_transform, make_transform

from synth_test_helpers import BOX_EXTENTS, BOX_OFFSET, CYL_HEIGHT, CYL_RADIUS

SCENE = 1


def _scene(ds: Path):
    sd = ds / "test" / f"{SCENE:06d}"
    cams = load_scene_camera(sd / "scene_camera.json")
    return sd, cams, load_scene_gt(sd / "scene_gt.json"), load_scene_gt_info(sd / "scene_gt_info.json")


def _instances(ds: Path):
    sd, cams, gts, infos = _scene(ds)
    for im_id, gt_list in gts.items():
        for g, (gt, info) in enumerate(zip(gt_list, infos[im_id])):
            yield sd, im_id, g, cams[im_id], gt, info


def test_all_bop_files_exist_and_parse(clean_dataset, model_paths):
    ds = clean_dataset
    info = load_models_info(ds / "models" / "models_info.json")
    assert sorted(info) == sorted(model_paths)
    for k in model_paths:
        assert (ds / "models" / f"obj_{k:06d}.ply").is_file()
        assert info[k]["diameter"] > 0 and all(f"size_{a}" in info[k] for a in "xyz")
    box = info[1]
    assert box["min_x"] == pytest.approx(BOX_OFFSET[0] - BOX_EXTENTS[0] / 2)
    assert box["diameter"] == pytest.approx(float(np.linalg.norm(BOX_EXTENTS)), rel=1e-6)
    sd, cams, gts, infos = _scene(ds)
    assert sorted(cams) == sorted(gts) == sorted(infos) == [0, 1]
    for im_id, cam in cams.items():
        assert cam["depth_scale"] == 0.1
        K = cam["cam_K"]
        assert 570 <= K[0, 0] <= 620 and abs(K[0, 2] - 319.5) <= 4 and abs(K[1, 2] - 239.5) <= 4
        rgb = load_rgb(sd / "rgb" / f"{im_id:06d}.png")
        depth = load_depth(sd / "depth" / f"{im_id:06d}.png", cam["depth_scale"])
        assert rgb.shape == (480, 640, 3) and rgb.dtype == np.uint8
        assert depth.shape == (480, 640) and (depth > 0).mean() > 0.5
        assert len(gts[im_id]) == len(infos[im_id]) >= 2
        for g, gt in enumerate(gts[im_id]):
            assert gt["obj_id"] in model_paths
            R = gt["cam_R_m2c"]
            np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-9)
            for sub in ("mask", "mask_visib"):
                assert load_mask(sd / sub / f"{im_id:06d}_{g:06d}.png").shape == (480, 640)
    targets = load_targets(ds / "test_targets_bop19.json")
    assert targets and all(t.scene_id == SCENE for t in targets)
    camera = json.loads((ds / "camera.json").read_text())
    assert (camera["width"], camera["height"]) == (640, 640 * 3 // 4)


def _dist_to_box(p: np.ndarray) -> np.ndarray:
    """Distance of model-frame points (N, 3) to the box surface."""
    q = np.abs(p - np.asarray(BOX_OFFSET)) - np.asarray(BOX_EXTENTS) / 2
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
    inside = np.minimum(np.max(q, axis=1), 0.0)
    return np.abs(outside + inside)


def _dist_to_cylinder(p: np.ndarray) -> np.ndarray:
    """Distance to the surface of the 32-sided prism trimesh builds for the cylinder (z axis)."""
    ang = np.arctan2(p[:, 1], p[:, 0])
    step = 2 * np.pi / 32
    local = np.mod(ang, step) - step / 2  # angle from the facet's normal direction
    r_face = CYL_RADIUS * np.cos(step / 2)  # apothem of the polygon
    radial = np.hypot(p[:, 0], p[:, 1]) * np.cos(local) - r_face
    axial = np.abs(p[:, 2]) - CYL_HEIGHT / 2
    q = np.stack([radial, axial], axis=1)
    return np.abs(np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0))


def test_visible_depth_lifted_with_gt_pose_lands_on_the_model_surface(clean_dataset):
    checked = 0
    for sd, im_id, g, cam, gt, info in _instances(clean_dataset):
        visib = load_mask(sd / "mask_visib" / f"{im_id:06d}_{g:06d}.png")
        if visib.sum() < 20:
            continue
        depth = load_depth(sd / "depth" / f"{im_id:06d}.png", cam["depth_scale"])
        sel = visib & (depth > 0)
        assert sel.sum() == visib.sum()  # noise off: every visible pixel has depth
        pts_cam = backproject(depth, cam["cam_K"], sel).astype(np.float64)
        model_from_cam = invert_transform(make_transform(gt["cam_R_m2c"], gt["cam_t_m2c"]))
        pts = pts_cam @ model_from_cam[:3, :3].T + model_from_cam[:3, 3]
        dist = _dist_to_box(pts) if gt["obj_id"] == 1 else _dist_to_cylinder(pts)
        assert np.max(dist) < 1.0, (im_id, g, float(np.max(dist)))
        checked += 1
    assert checked >= 2


def _model_vertices(obj_id: int) -> np.ndarray:
    import trimesh

    if obj_id == 1:
        return np.asarray(trimesh.creation.box(BOX_EXTENTS).vertices) + np.asarray(BOX_OFFSET)
    return np.asarray(trimesh.creation.cylinder(radius=CYL_RADIUS, height=CYL_HEIGHT, sections=32).vertices)


def test_bbox_obj_matches_the_projected_model(clean_dataset):
    checked = 0
    for sd, im_id, g, cam, gt, info in _instances(clean_dataset):
        if info["px_count_visib"] == 0:
            assert info["bbox_obj"] == [-1, -1, -1, -1] and info["bbox_visib"] == [-1, -1, -1, -1]
            continue
        K = cam["cam_K"]
        pc = _model_vertices(gt["obj_id"]) @ gt["cam_R_m2c"].T + gt["cam_t_m2c"]
        u = K[0, 0] * pc[:, 0] / pc[:, 2] + K[0, 2]
        v = K[1, 1] * pc[:, 1] / pc[:, 2] + K[1, 2]
        # covered pixel centres lie inside the projected hull: [ceil(min), floor(max)]; a
        # pixel column/row at a sharp corner may hold no covered centre, so the rendered box
        # may be smaller by a sliver (at most 2 px per side here), never larger
        x0, y0, x1, y1 = np.ceil(u.min()), np.ceil(v.min()), np.floor(u.max()), np.floor(v.max())
        bx, by, bw, bh = info["bbox_obj"]  # BOP: w = x_max - x_min
        assert x0 <= bx <= x0 + 2 and y0 <= by <= y0 + 2, (info["bbox_obj"], (x0, y0, x1, y1))
        assert x1 - 2 <= bx + bw <= x1 and y1 - 2 <= by + bh <= y1, (info["bbox_obj"], (x0, y0, x1, y1))
        checked += 1
    assert checked >= 2


def test_masks_and_counts_are_consistent(clean_dataset):
    for sd, im_id, g, cam, gt, info in _instances(clean_dataset):
        mask = load_mask(sd / "mask" / f"{im_id:06d}_{g:06d}.png")
        visib = load_mask(sd / "mask_visib" / f"{im_id:06d}_{g:06d}.png")
        depth = load_depth(sd / "depth" / f"{im_id:06d}.png", cam["depth_scale"])
        assert not np.any(visib & ~mask)
        assert info["px_count_visib"] == int(visib.sum())
        assert info["px_count_all"] >= int(mask.sum())
        assert info["px_count_valid"] == int(np.count_nonzero(depth[mask]))
        assert 0.0 <= info["visib_fract"] <= 1.0
        if info["px_count_all"]:
            assert info["visib_fract"] == pytest.approx(info["px_count_visib"] / info["px_count_all"])
        if info["px_count_visib"]:
            ys, xs = np.nonzero(visib)
            assert info["bbox_visib"] == [int(xs.min()), int(ys.min()), int(xs.max() - xs.min()), int(ys.max() - ys.min())]


def test_targets_count_only_instances_visible_enough(noisy_dataset):
    ds = noisy_dataset
    _, _, gts, infos = _scene(ds)
    expected = {}
    for im_id in gts:
        for gt, info in zip(gts[im_id], infos[im_id]):
            if info["visib_fract"] >= 0.1:
                expected[(im_id, gt["obj_id"])] = expected.get((im_id, gt["obj_id"]), 0) + 1
    got = {(t.im_id, t.obj_id): t.inst_count for t in load_targets(ds / "test_targets_bop19.json")}
    assert got == expected and got


def test_noise_switch_keeps_scenes_cameras_and_poses(clean_dataset, noisy_dataset):
    for name in ("scene_gt.json", "scene_camera.json"):
        a = (clean_dataset / "test" / "000001" / name).read_bytes()
        b = (noisy_dataset / "test" / "000001" / name).read_bytes()
        assert a == b
    d_clean = load_depth(clean_dataset / "test" / "000001" / "depth" / "000000.png", 0.1)
    d_noisy = load_depth(noisy_dataset / "test" / "000001" / "depth" / "000000.png", 0.1)
    both = (d_clean > 0) & (d_noisy > 0)
    assert (d_noisy == 0).sum() > (d_clean == 0).sum()  # holes appear
    assert 0.05 < float(np.median(np.abs(d_noisy[both] - d_clean[both]))) < 5.0
