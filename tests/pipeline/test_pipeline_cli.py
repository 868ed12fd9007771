"""The library CLI: ``zeropose onboard`` and ``zeropose estimate`` (JSON out, overlay PNG)."""

import json

import numpy as np
import trimesh
from PIL import Image

from zeropose.cli import main
from zeropose.onboarding import load_template_set, save_template_set


def test_onboard_writes_templates_and_warns_about_grey_cad(tmp_path, capsys):
    mesh = tmp_path / "grey.ply"
    mesh.write_bytes(trimesh.creation.box(extents=(70.0, 40.0, 25.0)).export(file_type="ply"))
    out = tmp_path / "grey.npz"
    assert main(["onboard", str(mesh), "--units", "mm", "--templates", "6", "-o", str(out)]) == 0
    captured = capsys.readouterr()
    report = json.loads(captured.out)
    assert report["templates"] == 6 and report["has_color"] is False and report["diameter_mm"] > 0
    assert "no colours or texture" in captured.err and "dinov2" in captured.err
    ts = load_template_set(out)
    assert ts.num_templates == 6 and ts.object_id == "grey"


def test_estimate_prints_instances_and_writes_an_overlay(world, tmp_path, capsys):
    sets, scene, truth, K = world
    rgb, depth = tmp_path / "rgb.png", tmp_path / "depth.png"
    Image.fromarray(scene.rgb).save(rgb)
    Image.fromarray(np.round(scene.depth).astype(np.uint16)).save(depth)
    objects = []
    for ts in sets:
        objects.append(str(tmp_path / f"{ts.object_id}.npz"))
        save_template_set(ts, objects[-1])
    overlay = tmp_path / "overlay.png"
    argv = ["estimate", "--rgb", str(rgb), "--depth", str(depth), "--K", f"{K[0, 0]},{K[1, 1]},{K[0, 2]},{K[1, 2]}",
            "--depth-scale", "1.0", "--objects", *objects, "--overlay", str(overlay), "--workers", "1",
            "--grey-cad-colour", "match"]  # coloured CAD: the same either way
    assert main(argv) == 0
    result = json.loads(capsys.readouterr().out)
    found = sorted(i["object_id"] for i in result["instances"])
    assert found == sorted(oid for oid, _ in truth)  # 3 x A, 2 x B, the distractor left alone
    for inst in result["instances"]:
        assert 0 < inst["depth_fit"] <= 1 and 0 <= inst["quality"] <= inst["depth_fit"]
        assert np.allclose(np.asarray(inst["cam_from_model"])[:3, 3], inst["t_mm"], atol=1e-3)
    img = np.asarray(Image.open(overlay))
    assert img.shape == (480, 640, 3) and not np.array_equal(img, scene.rgb)


def test_estimate_bad_input_is_a_clear_error(tmp_path, capsys):
    assert main(["estimate", "--rgb", str(tmp_path / "none.png"), "--depth", str(tmp_path / "none.png"),
                 "--K", "500,500,320,240", "--objects", str(tmp_path / "none.npz")]) == 2
    assert "zeropose estimate: error:" in capsys.readouterr().err
