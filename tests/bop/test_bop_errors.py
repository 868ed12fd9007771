import numpy as np
import pytest

from zeropose.bop.errors import add, adi, depth_to_dist, mspd, mssd, viewpoint_error_deg, vsd, vsd_from_poses
from zeropose.bop.symmetries import symmetry_transforms
from zeropose.geometry import look_at, random_rotation

from bop_test_helpers import box_corners, cylinder_points, make_K, pose, render_points_depth, rot_x, rot_z

TAUS = [0.05 * k for k in range(1, 11)]


def test_identical_poses_have_zero_error():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(200, 3)) * 30
    R, t = random_rotation(rng), np.array([10.0, -5.0, 600.0])
    K = make_K()
    # zero up to float rounding of the (separately computed) transforms
    assert mssd(R, t, R, t, pts) < 1e-9
    assert mspd(R, t, R, t, K, pts) < 1e-9
    assert add(R, t, R, t, pts) < 1e-9
    assert adi(R, t, R, t, pts) < 1e-9
    syms = symmetry_transforms({"symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]})
    assert mssd(R, t, R, t, pts, syms) < 1e-9


def test_translation_error_equals_shift_length():
    pts = box_corners(60, 40, 30)
    R = np.eye(3)
    t_g = np.array([0.0, 0.0, 500.0])
    v = np.array([3.0, 4.0, 12.0])  # |v| = 13
    assert np.isclose(mssd(R, t_g + v, R, t_g, pts), 13.0)
    assert np.isclose(add(R, t_g + v, R, t_g, pts), 13.0)


def test_mssd_of_quarter_turn_by_hand():
    # A corner (a, b, c) turned 90 deg about z moves to (-b, a, c): distance sqrt(2 (a^2 + b^2)).
    a, b = 30.0, 20.0
    pts = box_corners(2 * a, 2 * b, 30)
    t = np.array([0.0, 0.0, 700.0])
    e = mssd(rot_z(90), t, np.eye(3), t, pts)
    assert np.isclose(e, np.sqrt(2 * (a * a + b * b)))


def test_mssd_is_invariant_to_a_common_camera_motion():
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(300, 3)) * 40
    for _ in range(5):
        T_e = pose(random_rotation(rng), rng.normal(size=3) * 50 + [0, 0, 800])
        T_g = pose(random_rotation(rng), rng.normal(size=3) * 50 + [0, 0, 800])
        M = pose(random_rotation(rng), rng.normal(size=3) * 100)
        a = mssd(T_e[:3, :3], T_e[:3, 3], T_g[:3, :3], T_g[:3, 3], pts)
        Me, Mg = M @ T_e, M @ T_g
        b = mssd(Me[:3, :3], Me[:3, 3], Mg[:3, :3], Mg[:3, 3], pts)
        assert np.isclose(a, b, rtol=1e-10)
        # MSSD is the max over points, ADD the mean: ADD <= MSSD; ADI <= ADD.
        ad = add(T_e[:3, :3], T_e[:3, 3], T_g[:3, :3], T_g[:3, 3], pts)
        assert ad <= a + 1e-9
        assert adi(T_e[:3, :3], T_e[:3, 3], T_g[:3, :3], T_g[:3, 3], pts) <= ad + 1e-9


def test_continuous_symmetry_forgives_rotation_about_axis():
    radius, height = 40.0, 100.0
    pts = cylinder_points(radius, height)
    info = {"diameter": float(np.hypot(2 * radius, height)), "symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]}
    syms = symmetry_transforms(info, 0.01)
    R_g, t = rot_x(30) @ rot_z(10), np.array([20.0, 0.0, 600.0])
    theta = 37.3
    R_e = R_g @ rot_z(theta)
    step = 2 * np.pi / len(syms)
    bound = 2 * radius * np.sin(step / 4)  # residual angle <= step / 2
    assert mssd(R_e, t, R_g, t, pts, syms) <= bound + 1e-9
    assert mspd(R_e, t, R_g, t, make_K(), pts, syms) < 1.0
    # without the symmetry, the rim moves by the chord of the full angle
    assert np.isclose(mssd(R_e, t, R_g, t, pts), 2 * radius * np.sin(np.radians(theta) / 2))


def test_discrete_symmetry_forgives_half_turn():
    pts = box_corners(60, 40, 30)
    flip = pose(rot_z(180), [0, 0, 0])
    syms = symmetry_transforms({"symmetries_discrete": [flip.reshape(-1).tolist()]})
    R_g, t = rot_x(20), np.array([0.0, 10.0, 500.0])
    R_e = R_g @ rot_z(180)
    assert mssd(R_e, t, R_g, t, pts, syms) < 1e-9
    assert mspd(R_e, t, R_g, t, make_K(), pts, syms) < 1e-9
    assert np.isclose(mssd(R_e, t, R_g, t, pts), 2 * np.hypot(30, 20))


def test_mspd_planar_shift_in_pixels():
    # Points in the plane z = 0 of the model, facing the camera at depth Z: a shift dx
    # parallel to the image moves every projection by fx * dx / Z pixels.
    g = np.linspace(-20, 20, 5)
    X, Y = np.meshgrid(g, g)
    pts = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], axis=1)
    K = make_K(fx=500.0)
    t = np.array([0.0, 0.0, 500.0])
    e = mspd(np.eye(3), t + [12.0, 0, 0], np.eye(3), t, K, pts)
    assert np.isclose(e, 12.0)
    e2 = mspd(np.eye(3), t + [0, 5.0, 0], np.eye(3), t, make_K(fx=800.0), pts)
    assert np.isclose(e2, 8.0)


def test_pose_shapes_are_checked():
    pts = box_corners(1, 1, 1)
    with pytest.raises(ValueError, match=r"\(3, 3\)"):
        mssd(np.eye(4), np.zeros(3), np.eye(3), np.zeros(3), pts)
    with pytest.raises(ValueError, match="3 values"):
        mssd(np.eye(3), np.zeros(4), np.eye(3), np.zeros(3), pts)
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        add(np.eye(3), np.zeros(3), np.eye(3), np.zeros(3), np.zeros((4, 2)))
    with pytest.raises(ValueError, match="syms"):
        mssd(np.eye(3), np.zeros(3), np.eye(3), np.zeros(3), pts, np.zeros((0, 4, 4)))


# --- VSD -------------------------------------------------------------------------------------

H, W = 60, 80
K_VSD = make_K(fx=5000.0, cx=40.0, cy=30.0)  # long focal length: distance ~= depth


def _plate(depth, rows=slice(20, 30), cols=slice(30, 40)):
    d = np.zeros((H, W), np.float32)
    d[rows, cols] = depth
    return d


def test_vsd_identical_renders_is_zero():
    d = _plate(500.0)
    test = np.full((H, W), 1000.0, np.float32)
    test[d > 0] = 500.0
    assert vsd(d, d, test, K_VSD, 15, TAUS, True, 100.0) == [0.0] * len(TAUS)


def test_vsd_zero_also_under_occlusion_and_missing_depth():
    d = _plate(500.0)
    test = np.full((H, W), 1000.0, np.float32)
    test[d > 0] = 500.0
    test[20:25, 30:40] = 300.0  # occluder over half the plate
    test[25:27, 30:40] = 0.0  # missing depth
    assert vsd(d, d, test, K_VSD, 15, TAUS, True, 100.0) == [0.0] * len(TAUS)


def test_vsd_depth_offset_step_cost():
    # The estimate is 12 mm behind the GT (diameter 100 -> 0.12): every pixel costs 1 for
    # tau <= 0.12 and 0 above (the distance factor here is < 1.0001).
    d_gt, d_est = _plate(500.0), _plate(512.0)
    test = np.full((H, W), 1000.0, np.float32)
    test[d_gt > 0] = 500.0
    errs = vsd(d_est, d_gt, test, K_VSD, 15, TAUS, True, 100.0)
    expected = [1.0 if tau <= 0.12 else 0.0 for tau in TAUS]
    assert errs == expected


def test_vsd_tlinear_cost_by_hand():
    d_gt, d_est = _plate(500.0), _plate(510.0)
    test = d_gt.copy()
    errs = vsd(d_est, d_gt, test, K_VSD, 15, [0.2, 0.05], True, 100.0, cost_type="tlinear")
    v, u = np.nonzero(d_gt)
    factor = np.sqrt(((u - 40.0) / 5000.0) ** 2 + ((v - 30.0) / 5000.0) ** 2 + 1)
    rel = 10.0 * factor / 100.0
    assert np.isclose(errs[0], np.mean(np.minimum(rel / 0.2, 1.0)))
    assert np.isclose(errs[1], 1.0)


def test_vsd_partial_overlap_counts_the_complement():
    # 10x10 GT plate; estimate shifted by 2 columns, same depth, in front of a wall:
    # union 120 px, intersection 80 px -> error 40 / 120 for every tau.
    d_gt = _plate(500.0)
    d_est = _plate(500.0, cols=slice(32, 42))
    test = np.full((H, W), 1000.0, np.float32)
    test[d_gt > 0] = 500.0
    errs = vsd(d_est, d_gt, test, K_VSD, 15, TAUS, True, 100.0)
    assert np.allclose(errs, 1.0 / 3.0)


def test_vsd_estimate_hidden_behind_scene_is_invisible():
    # Estimate 100 mm behind a surface where the GT is not: not visible, so it only adds
    # nothing; the GT region unmatched -> error 1.
    d_gt = _plate(500.0)
    d_est = _plate(600.0, cols=slice(50, 60))
    test = np.full((H, W), 1000.0, np.float32)
    test[d_gt > 0] = 500.0
    test[20:30, 50:60] = 450.0
    assert vsd(d_est, d_gt, test, K_VSD, 15, TAUS, True, 100.0) == [1.0] * len(TAUS)


def test_vsd_no_visible_pixels_is_one():
    z = np.zeros((H, W), np.float32)
    assert vsd(z, z, z, K_VSD, 15, TAUS, True, 100.0) == [1.0] * len(TAUS)


def test_vsd_checks_shapes_and_args():
    d = _plate(500.0)
    with pytest.raises(ValueError, match=r"\(60, 80\)"):
        vsd(d, d[:10], d, K_VSD, 15, TAUS, True, 100.0)
    with pytest.raises(ValueError, match="cost_type"):
        vsd(d, d, d, K_VSD, 15, TAUS, True, 100.0, cost_type="huber")
    with pytest.raises(ValueError, match="diameter"):
        vsd(d, d, d, K_VSD, 15, TAUS, True, 0.0)


def test_depth_to_dist_by_hand():
    K = make_K(fx=100.0, cx=0.0, cy=0.0)
    d = np.zeros((2, 4))
    d[1, 3] = 100.0  # pixel (u=3, v=1): ray (0.03, 0.01, 1)
    out = depth_to_dist(d, K)
    assert np.isclose(out[1, 3], 100.0 * np.sqrt(0.03**2 + 0.01**2 + 1))
    assert out[0, 0] == 0.0


def test_vsd_from_poses_renders_both_poses():
    pts = cylinder_points(30.0, 60.0, n_around=200, n_up=40)
    K = make_K(fx=300.0, cx=40.0, cy=30.0)
    T_g = pose(rot_x(90), [0.0, 0.0, 600.0])
    T_e = pose(rot_x(90), [0.0, 0.0, 650.0])
    render = lambda T, K_, size: render_points_depth(pts, T, K_, size)  # noqa: E731
    test = render(T_g, K, (W, H))
    errs = vsd_from_poses(T_e, T_g, test, K, render, 15, TAUS, True, 67.0)
    direct = vsd(render(T_e, K, (W, H)), test, test, K, 15, TAUS, True, 67.0)
    assert errs == direct
    assert vsd_from_poses(T_g, T_g, test, K, render, 15, TAUS, True, 67.0) == [0.0] * len(TAUS)
    with pytest.raises(ValueError, match="rendered depth"):
        vsd_from_poses(T_e, T_g, test, K, lambda T, K_, size: np.zeros((3, 3)), 15, TAUS, True, 67.0)


# --- viewpoint --------------------------------------------------------------------------------


def test_viewpoint_error_of_an_orbit():
    center = np.array([5.0, -3.0, 10.0])
    for deg in (0.0, 15.0, 90.0, 150.0):
        a = np.radians(deg)
        eye_a = center + 500 * np.array([1.0, 0.0, 0.0])
        eye_b = center + 700 * np.array([np.cos(a), np.sin(a), 0.0])  # farther too: must not matter
        T_a = look_at(eye_a, center)  # cam_from_model (model = world here)
        T_b = look_at(eye_b, center)
        assert np.isclose(viewpoint_error_deg(T_a, T_b, center), deg, atol=1e-6)


def test_viewpoint_ignores_in_plane_rotation():
    center = np.zeros(3)
    T = pose(rot_x(25) @ rot_z(40), [0.0, 0.0, 800.0])  # centre on the optical axis
    T_roll = pose(rot_z(70), [0, 0, 0]) @ T  # roll the camera about its optical axis
    assert viewpoint_error_deg(T, T_roll, center) < 1e-6
    with pytest.raises(ValueError, match="center"):
        viewpoint_error_deg(T, T, np.zeros(2))


# --- vectorised code against plain loops over the definitions ---------------------------------


def _naive_mssd_mspd(R_e, t_e, R_g, t_g, K, pts, syms):
    def proj(p):
        q = K @ p
        return q[:2] / q[2]

    best_s, best_p = np.inf, np.inf
    for S in syms:
        worst_s = worst_p = 0.0
        for p in pts:
            pe = R_e @ p + t_e
            pg = R_g @ (S[:3, :3] @ p + S[:3, 3]) + t_g
            worst_s = max(worst_s, float(np.linalg.norm(pe - pg)))
            worst_p = max(worst_p, float(np.linalg.norm(proj(pe) - proj(pg))))
        best_s, best_p = min(best_s, worst_s), min(best_p, worst_p)
    return best_s, best_p


def test_mssd_mspd_match_a_plain_loop():
    rng = np.random.default_rng(7)
    pts = rng.normal(size=(25, 3)) * 30
    flip = pose(rot_z(180), [0.0, 0.0, 3.0])
    info = {"symmetries_discrete": [flip.reshape(-1).tolist()], "symmetries_continuous": [{"axis": [0, 1, 0], "offset": [1, 0, 2]}]}
    syms = symmetry_transforms(info, 0.15)
    assert len(syms) > 32  # more than one batch
    K = make_K(fx=520.0, fy=480.0)
    for _ in range(3):
        R_e, R_g = random_rotation(rng), random_rotation(rng)
        t_e, t_g = rng.normal(size=3) * 20 + [0, 0, 600], rng.normal(size=3) * 20 + [0, 0, 600]
        ref_s, ref_p = _naive_mssd_mspd(R_e, t_e, R_g, t_g, K, pts, syms)
        assert np.isclose(mssd(R_e, t_e, R_g, t_g, pts, syms), ref_s, rtol=1e-10)
        assert np.isclose(mspd(R_e, t_e, R_g, t_g, K, pts, syms), ref_p, rtol=1e-10)


def test_vsd_matches_a_per_pixel_loop():
    rng = np.random.default_rng(11)
    h, w = 12, 15
    K = make_K(fx=20.0, cx=7.0, cy=6.0)
    mk = lambda: np.where(rng.random((h, w)) < 0.6, rng.uniform(480, 520, (h, w)), 0.0).astype(np.float32)  # noqa: E731
    d_est, d_gt, d_test = mk(), mk(), mk()
    taus, delta, diam = [5.0, 10.0, 20.0], 15.0, 100.0
    # the definition, pixel by pixel (distances, not depths; missing test depth = visible)
    def dist(d, v, u):
        return d * np.sqrt(((u - 7.0) / 20.0) ** 2 + ((v - 6.0) / 20.0) ** 2 + 1.0)

    union = inter = 0
    dists = []
    for v in range(h):
        for u in range(w):
            te, tg, tt = dist(d_est[v, u], v, u), dist(d_gt[v, u], v, u), dist(d_test[v, u], v, u)
            vis_g = tg > 0 and (tt == 0 or tg - tt <= delta)
            vis_e = te > 0 and (tt == 0 or te - tt <= delta or vis_g)
            union += vis_g or vis_e
            if vis_g and vis_e:
                inter += 1
                dists.append(abs(tg - te))
    expected = [(sum(d >= tau for d in dists) + union - inter) / union for tau in taus]
    got = vsd(d_est, d_gt, d_test, K, delta, taus, False, diam)
    assert np.allclose(got, expected)
