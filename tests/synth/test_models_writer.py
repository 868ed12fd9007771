"""models/ export (copy or decimated mesh) and the BOP file writers."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from zeropose.bop.dataset import load_depth, load_models_info
from zeropose.mesh import load_mesh
from zeropose.synth.models import load_object, write_models
from zeropose.synth.writer import quantize_depth, write_depth, write_json


def test_a_plain_ply_in_mm_is_copied_byte_for_byte(model_paths, tmp_path):
    obj = load_object(1, model_paths[1])
    write_models([obj], tmp_path)
    assert (tmp_path / "obj_000001.ply").read_bytes() == model_paths[1].read_bytes()
    info = load_models_info(tmp_path / "models_info.json")[1]
    assert info["diameter"] == pytest.approx(obj.model.info.diameter)


def test_detected_symmetries_reach_models_info_unless_colours_break_them(model_paths, tmp_path):
    write_models([load_object(2, model_paths[2], detect_symmetry=True)], tmp_path / "plain")
    info = load_models_info(tmp_path / "plain" / "models_info.json")[2]
    assert info["symmetries_continuous"][0]["axis"] == [0.0, 0.0, 1.0]  # the cylinder's axis
    cyl = trimesh.load(model_paths[2], force="mesh")
    colours = np.full((len(cyl.vertices), 4), 255, np.uint8)
    colours[cyl.vertices[:, 0] > 0, :3] = (250, 0, 0)  # one half painted: no longer symmetric
    cyl.visual.vertex_colors = colours
    src = tmp_path / "painted.ply"
    src.write_bytes(cyl.export(file_type="ply"))
    write_models([load_object(2, src, detect_symmetry=True)], tmp_path / "painted")
    info = load_models_info(tmp_path / "painted" / "models_info.json")[2]
    assert "symmetries_continuous" not in info and "symmetries_discrete" not in info


def test_decimated_or_rescaled_models_are_exported_as_rendered(tmp_path):
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.04)  # metres, 1280 faces
    src = tmp_path / "ball.ply"
    src.write_bytes(sphere.export(file_type="ply"))
    obj = load_object(3, src, units="m", target_faces=200)
    write_models([obj], tmp_path / "models")
    out = load_mesh(tmp_path / "models" / "obj_000003.ply", units="mm")
    assert len(out.faces) <= 200
    np.testing.assert_allclose(out.vertices, obj.model.vertices, atol=1e-4)  # the GT refers to this mesh
    assert out.info.diameter == pytest.approx(80.0, rel=0.05)


def test_object_ids_must_be_positive(model_paths):
    with pytest.raises(ValueError, match=">= 1"):
        load_object(0, model_paths[1])


def test_depth_quantisation_round_trips_and_drops_what_does_not_fit(tmp_path):
    d = np.array([[0.0, 512.34, 1000.06], [6553.4, 7000.0, 12.0]], dtype=np.float32)
    q = quantize_depth(d, 0.1)
    assert q.dtype == np.uint16 and q[1, 1] == 0 and q[0, 0] == 0  # 70000 units do not fit 16 bits
    p = write_depth(tmp_path / "d.png", q)
    back = load_depth(p, 0.1)
    ok = q > 0
    assert np.all(np.abs(back[ok] - d[ok]) <= 0.05 + 1e-4)
    with pytest.raises(ValueError, match="uint16"):
        write_depth(tmp_path / "e.png", q.astype(np.int32))


def test_json_files_are_bop_style_and_ordered_by_integer_keys(tmp_path):
    p = write_json(tmp_path / "x.json", {10: [1], 2: {"b": 1, "a": 2}})
    text = p.read_text()
    assert text.index('"2"') < text.index('"10"') and '{"a": 2, "b": 1}' in text
    assert json.loads(text) == {"2": {"a": 2, "b": 1}, "10": [1]}
    with pytest.raises(ValueError):
        write_json(tmp_path / "y.json", 3)


def test_targets_leave_out_instances_below_the_visibility_threshold():
    from zeropose.synth.generate import _targets

    def entry(pairs):
        return ({}, [{"obj_id": o} for o, _ in pairs], [{"visib_fract": v} for _, v in pairs])

    entries = {0: entry([(1, 0.5), (1, 0.09), (2, 0.05)]), 3: entry([(2, 0.1), (2, 1.0), (1, 0.0)])}
    assert _targets(7, entries, 0.1) == [
        {"im_id": 0, "inst_count": 1, "obj_id": 1, "scene_id": 7},
        {"im_id": 3, "inst_count": 2, "obj_id": 2, "scene_id": 7},
    ]
