"""The real TYO-L frame: with only the basket onboarded, it is found and its pose passes MSSD at
0.2 x diameter against the ground truth (data read from ../shared; skipped without it)."""

import json

import numpy as np

from zeropose.io import read_depth, read_rgb
from zeropose.mesh import load_mesh
from zeropose.onboarding import OnboardingConfig, onboard
from zeropose.pipeline import Estimator, Frame


def test_basket_found_within_mssd_bound(real_data):
    d = real_data / "tyol-scene19-frame10"
    model = load_mesh(d / "models/obj_000019.ply", units="mm")
    ts = onboard(model, OnboardingConfig(), object_id="19")
    cam = json.loads((d / "test/000019/scene_camera.json").read_text())["10"]
    gt = json.loads((d / "test/000019/scene_gt.json").read_text())["10"][0]
    frame = Frame.create(read_rgb(d / "test/000019/rgb/000010.png"), read_depth(d / "test/000019/depth/000010.png"),
                         np.asarray(cam["cam_K"]).reshape(3, 3), cam["depth_scale"])
    result = Estimator().estimate(frame, [ts])
    assert result.instances, "basket not found"
    best = result.instances[0]  # BOP19: the top-scored estimate of the one target instance
    R_gt, t_gt = np.asarray(gt["cam_R_m2c"]).reshape(3, 3), np.asarray(gt["cam_t_m2c"])
    pts = model.sample_surface(3000, seed=0).astype(np.float64)
    err = np.linalg.norm((pts @ best.pose.R.T + best.pose.t) - (pts @ R_gt.T + t_gt), axis=1).max()
    assert err < 0.2 * model.info.diameter, f"MSSD {err:.1f} mm vs bound {0.2 * model.info.diameter:.1f}"
