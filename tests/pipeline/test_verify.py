"""Pose verification: a near-symmetric part turned the wrong way round is turned back; the
flips' ICP slides along the model surface between its samples."""

import numpy as np
import pytest
import trimesh

from zeropose.geometry import look_at
from zeropose.geometry.camera import backproject
from zeropose.pipeline.fit import depth_fit
from zeropose.pipeline.verify import MARGIN, flips_about_center, model_normals, refine_to_scene, verify_pose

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


@pytest.mark.parametrize("icp", ["point_to_point", "point_to_plane", "both"])
def test_the_depth_residual_turns_a_flipped_pose_back(views, icp):
    """Given the pose turned about each bbox axis, verification with the depth residual returns
    the true pose (within 1 degree) every time, with each ICP; by depth fit alone it keeps the
    flip wherever the flip fits the depth as well (the raised corner lies inside the tolerance)."""
    pts, centre, cases = views
    normals = model_normals(pts) if icp != "point_to_point" else None
    rgb = np.zeros((480, 640, 3), np.uint8)
    kept_wrong = 0
    for T, depth, scene in cases:
        for F in flips_about_center(centre):
            flipped = T @ F
            fixed = verify_pose(flipped, scene, pts, None, centre, rgb, depth, K, TOL, residual_weight=3.0,
                                model_normals=normals, icp=icp)
            assert _angle_deg(fixed.cam_from_model, T) < 1.0
            assert np.linalg.norm(fixed.cam_from_model[:3, 3] - T[:3, 3]) < 2.0
            if depth_fit(flipped, pts, depth, K, TOL) > 0.99:
                plain = verify_pose(flipped, scene, pts, None, centre, rgb, depth, K, TOL, residual_weight=0.0,
                                    model_normals=normals, icp=icp)
                kept_wrong += _angle_deg(plain.cam_from_model, T) > 170.0
    assert kept_wrong >= 6  # most flips fit the depth as well as the truth: the fit alone cannot tell


def test_both_ways_score_at_least_either_way_less_the_margin(views):
    """Refining each flip both ways adds hypotheses before the same arbiter: the pose kept scores
    at least as well as either way's alone, less the replacement margin (nudged starting poses,
    so that the flips' refinements matter)."""
    pts, centre, cases = views
    normals = model_normals(pts)
    rgb = np.zeros((480, 640, 3), np.uint8)
    rng = np.random.default_rng(5)
    for T, depth, scene in cases:
        for F in flips_about_center(centre):
            start = _nudged(T @ F, rng, 3.0, 4.0)
            q = {icp: verify_pose(start, scene, pts, None, centre, rgb, depth, K, TOL, model_normals=normals, icp=icp).quality
                 for icp in ("point_to_point", "point_to_plane", "both")}
            assert q["both"] >= max(q["point_to_point"], q["point_to_plane"]) - MARGIN


def test_verify_pose_checks_its_icp_and_normals(views):
    pts, centre, cases = views
    T, depth, scene = cases[0]
    rgb = np.zeros((480, 640, 3), np.uint8)
    with pytest.raises(ValueError, match="icp must be one of"):
        verify_pose(T, scene, pts, None, centre, rgb, depth, K, TOL, icp="plane")
    with pytest.raises(ValueError, match="needs model_normals"):
        verify_pose(T, scene, pts, None, centre, rgb, depth, K, TOL, icp="both")
    with pytest.raises(ValueError, match=r"model_normals must have shape \(3000, 3\), got \(10, 3\)"):
        verify_pose(T, scene, pts, None, centre, rgb, depth, K, TOL, icp="both", model_normals=np.zeros((10, 3)))


def _nudged(T: np.ndarray, rng: np.random.Generator, deg: float, mm: float) -> np.ndarray:
    """T (4, 4) turned by ``deg`` about a random axis and moved by ``mm`` along a random direction."""
    a = rng.normal(size=3)
    a /= np.linalg.norm(a)
    S = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    th = np.radians(deg)
    out = T.copy()
    out[:3, :3] = (np.eye(3) + np.sin(th) * S + (1 - np.cos(th)) * S @ S) @ T[:3, :3]
    d = rng.normal(size=3)
    out[:3, 3] += mm * d / np.linalg.norm(d)
    return out


def test_point_to_plane_refinement_lands_between_the_samples(views):
    """From poses 2 degrees and 3 mm off, ICP of 500 scene points onto the 3000 surface samples
    (about 3 mm apart) lands within 1 mm / 1 degree of the truth with the samples' normals;
    point-to-point pulls the points onto the samples and stays further off on average."""
    pts, centre, cases = views
    normals = model_normals(pts)
    rng = np.random.default_rng(3)
    err = {"point_to_point": [], "point_to_plane": []}
    for T, _, scene in cases:
        for _ in range(3):
            start = _nudged(T, rng, 2.0, 3.0)
            for icp, nrm in (("point_to_point", None), ("point_to_plane", normals)):
                E = refine_to_scene(start, scene, pts, TOL, model_normals=nrm)
                moved = np.linalg.norm((E[:3, :3] - T[:3, :3]) @ centre + E[:3, 3] - T[:3, 3])
                err[icp].append((moved, _angle_deg(E, T)))
    plane, point = np.array(err["point_to_plane"]), np.array(err["point_to_point"])
    assert plane[:, 0].max() < 1.0 and plane[:, 1].max() < 1.0
    assert plane[:, 0].mean() < 0.5 * point[:, 0].mean() and plane[:, 1].mean() < 0.5 * point[:, 1].mean()


def test_model_normals_are_the_surface_normals():
    """Random samples of a sphere get radial normals; those of a box, away from its edges, the
    normals of their faces (but for the few in sparse spots, which get the cloud's plane normal:
    2% of these sphere samples, 0.3% of the box's). Unit length; the sign is free."""
    rng = np.random.default_rng(0)
    u = rng.normal(size=(4096, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    n = model_normals(50.0 * u)
    assert n.shape == (4096, 3)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-6)
    assert (np.abs((n * u).sum(axis=1)) > 0.95).mean() > 0.95
    box = trimesh.creation.box((60.0, 160.0, 210.0))
    pts, face = trimesh.sample.sample_surface(box, 4096, seed=0)
    half = np.array([30.0, 80.0, 105.0])
    on = np.abs(box.face_normals[face]).argmax(axis=1)  # the axis of each sample's face
    to_edge = np.array([min(half[b] - abs(p[b]) for b in range(3) if b != a) for p, a in zip(pts, on)])
    inner = to_edge > 15.0  # three sample spacings (~5 mm) from every edge
    cos = np.abs((model_normals(pts) * box.face_normals[face]).sum(axis=1))
    assert inner.sum() > 2000 and (cos[inner] > 0.99).mean() > 0.98


def test_model_normals_check_their_input():
    with pytest.raises(ValueError, match=r"\(5, 2\)"):
        model_normals(np.zeros((5, 2)))
    with pytest.raises(ValueError, match="at least 3"):
        model_normals(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="radius_factor"):
        model_normals(np.random.default_rng(0).normal(size=(10, 3)), radius_factor=0.0)
