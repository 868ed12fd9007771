"""Pose verification: a near-symmetric part turned the wrong way round is turned back."""

import numpy as np
import pytest
import trimesh

from zeropose.geometry import look_at
from zeropose.geometry.camera import backproject
from zeropose.pipeline.fit import depth_fit
from zeropose.pipeline.verify import flips_about_center, verify_pose

K = np.array([[580.0, 0, 319.5], [0, 580.0, 239.5], [0, 0, 1]])
TOL = 10.0


def _raised_corner_box(rise_mm: float) -> trimesh.Trimesh:
    """An 80 x 60 x 40 mm box with one top corner raised by ``rise_mm`` (convex, watertight): a
    180-degree turn about any of its axes moves the corner, by less than the fit tolerance."""
    v = np.array([[x, y, z] for x in (-40, 40) for y in (-30, 30) for z in (-20, 20)], float)
    v[(v[:, 0] > 0) & (v[:, 1] > 0) & (v[:, 2] > 0), 2] += rise_mm
    return trimesh.convex.convex_hull(v)


def _angle_deg(A: np.ndarray, B: np.ndarray) -> float:
    c = (np.trace(A[:3, :3].T @ B[:3, :3]) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


@pytest.fixture(scope="module")
def views(renderer):
    """(model points (3000, 3) float32, bbox centre, [(cam_from_model, exact depth, 500 scene
    points)] for four seeded views from above)."""
    mesh = _raised_corner_box(6.0)
    pts = trimesh.sample.sample_surface_even(mesh, 3000, seed=0)[0].astype(np.float32)
    rng = np.random.default_rng(0)
    out = []
    for _ in range(4):
        az, el = rng.uniform(0, 2 * np.pi), rng.uniform(0.5, 1.2)
        eye = 450.0 * np.array([np.cos(az) * np.cos(el), np.sin(az) * np.cos(el), np.sin(el)])
        T = look_at(eye, np.zeros(3))
        depth = renderer.render(mesh, T, K, (640, 480)).depth.astype(np.float32)
        scene = backproject(depth, K, depth > 0)
        scene = scene[rng.choice(len(scene), 500, replace=False)]
        out.append((T, depth, scene))
    return pts, mesh.bounds.mean(axis=0), out


def test_the_depth_residual_turns_a_flipped_pose_back(views):
    """Given the pose turned about each bbox axis, verification with the depth residual returns
    the true pose (within 1 degree) every time; by depth fit alone it keeps the flip wherever the
    flip fits the depth as well (the raised corner lies inside the tolerance)."""
    pts, centre, cases = views
    rgb = np.zeros((480, 640, 3), np.uint8)
    kept_wrong = 0
    for T, depth, scene in cases:
        for F in flips_about_center(centre):
            flipped = T @ F
            fixed = verify_pose(flipped, scene, pts, None, centre, rgb, depth, K, TOL, residual_weight=3.0)
            assert _angle_deg(fixed.cam_from_model, T) < 1.0
            assert np.linalg.norm(fixed.cam_from_model[:3, 3] - T[:3, 3]) < 2.0
            if depth_fit(flipped, pts, depth, K, TOL) > 0.99:
                plain = verify_pose(flipped, scene, pts, None, centre, rgb, depth, K, TOL, residual_weight=0.0)
                kept_wrong += _angle_deg(plain.cam_from_model, T) > 170.0
    assert kept_wrong >= 6  # most flips fit the depth as well as the truth: the fit alone cannot tell
