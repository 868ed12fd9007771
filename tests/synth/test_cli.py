"""The ``zeropose synth`` subcommand and a tabletop dataset written through it."""

from __future__ import annotations

import json

import numpy as np
import pytest
from synth_test_helpers import BOX_EXTENTS, BOX_OFFSET

from zeropose.bop.dataset import load_scene_camera, load_scene_gt, load_scene_gt_info
from zeropose.cli import build_parser, main
from zeropose.synth.cli import parse_model_args, shared_model_paths


def test_parse_model_args():
    assert {k: p.name for k, p in parse_model_args(["1=a.ply", "7=dir/b.obj"]).items()} == {1: "a.ply", 7: "b.obj"}
    for bad in (["a.ply"], ["x=a.ply"], ["0=a.ply"], ["1=a.ply", "1=b.ply"], ["1="]):
        with pytest.raises(ValueError):
            parse_model_args(bad)


def test_synth_subcommand_is_registered():
    args = build_parser().parse_args(["synth", "out", "--models", "1=a.ply", "--mode", "tabletop", "--seed", "3"])
    assert args.command == "synth" and args.mode == "tabletop" and args.seed == 3 and callable(args.fn)


def test_shared_paths_skip_missing_files(tmp_path):
    assert shared_model_paths(tmp_path) == {}
    (tmp_path / "meshes" / "ycbv").mkdir(parents=True)
    (tmp_path / "meshes" / "ycbv" / "obj_000002.ply").write_bytes(b"ply")
    assert list(shared_model_paths(tmp_path)) == [2]


def test_cli_writes_a_tabletop_dataset_with_objects_resting_on_the_table(model_paths, tmp_path, capsys):
    out = tmp_path / "ds"
    rc = main(["synth", str(out), "--models", f"1={model_paths[1]}", f"2={model_paths[2]}", "--scenes", "1", "--images", "1",
               "--mode", "tabletop", "--seed", "4", "--no-noise", "--depth-scale", "0.1", "--no-symmetry"])
    assert rc == 0
    report = json.loads(capsys.readouterr().out)
    assert report["images"] == 1 and report["images_per_s"] > 0
    sd = out / "test" / "000001"
    cam = load_scene_camera(sd / "scene_camera.json")[0]
    gts = load_scene_gt(sd / "scene_gt.json")[0]
    assert len(gts) >= 2 and len(load_scene_gt_info(sd / "scene_gt_info.json")[0]) == len(gts)
    import trimesh

    verts = {1: np.asarray(trimesh.creation.box(BOX_EXTENTS).vertices) + BOX_OFFSET,
             2: np.asarray(trimesh.load(model_paths[2], force="mesh").vertices)}
    for g in gts:
        # world_from_model = inv(cam_from_world) @ cam_from_model; the table top is world z = 0
        p_cam = verts[g["obj_id"]] @ g["cam_R_m2c"].T + g["cam_t_m2c"]
        p_world = (p_cam - cam["cam_t_w2c"]) @ cam["cam_R_w2c"]
        assert 0.0 <= p_world[:, 2].min() < 0.5


def test_cli_reports_bad_arguments_as_exit_code_2(tmp_path, capsys):
    assert main(["synth", str(tmp_path / "x"), "--models", "nonsense"]) == 2
    assert "OBJ_ID=PATH" in capsys.readouterr().err
    assert main(["synth", str(tmp_path / "x")]) == 2


def test_shared_textured_mesh_is_copied_with_its_texture(real_data, tmp_path):
    from zeropose.synth import SceneConfig, SynthConfig, generate_dataset

    paths = {k: p for k, p in shared_model_paths(real_data).items() if p.name == "hope_000002.ply"}
    if not paths:
        pytest.skip("the shared HOPE mesh is missing")
    scene = SceneConfig(instances_per_object=(1, 1), distractors=(0, 0))
    cfg = SynthConfig(images_per_scene=1, detect_symmetry=False, scene=scene)
    out = generate_dataset(paths, tmp_path / "ds", cfg)
    (k, src), = paths.items()
    assert (out / "models" / f"obj_{k:06d}.ply").read_bytes() == src.read_bytes()
    assert (out / "models" / "hope_000002.png").read_bytes() == (src.parent / "hope_000002.png").read_bytes()
    info = load_scene_gt_info(out / "test" / "000001" / "scene_gt_info.json")[0]
    assert len(info) == 1 and info[0]["px_count_all"] > 0
