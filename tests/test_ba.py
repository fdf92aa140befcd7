"""Bundle adjustment and motion-only refinement on synthetic windows with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from vo.backend.ba import (
    BAResult,
    StereoCamera,
    bundle_adjust,
    refine_pose,
    so3_exp_batch,
    stereo_residuals,
)
from vo.backend.ba_synth import dense_normal_equations, make_window, perturb_pose, pose_errors
from vo.errors import InputError
from vo.geometry import inv_T, make_T, so3_exp


def _run(w, **kw):
    return bundle_adjust(
        w.T_w_c_init, w.fixed, w.points_w_init, w.obs_kf, w.obs_pt, w.obs_uv, w.obs_u_right, w.cam, **kw
    )


def _well_observed(w, min_obs=3):
    """Landmarks with at least ``min_obs`` observations and no outlier among them."""
    counts = np.bincount(w.obs_pt, minlength=len(w.points_w_true))
    bad = np.bincount(w.obs_pt, weights=w.outlier, minlength=len(w.points_w_true)) > 0
    return (counts >= min_obs) & ~bad


def test_noise_free_window_converges_to_ground_truth():
    w = make_window(np.random.default_rng(0), n_kf=6, n_points=300, noise_px=0.0, outlier_frac=0.0)
    t0, r0 = pose_errors(w.T_w_c_init, w.T_w_c_true)
    assert t0.max() > 0.02 and r0.max() > 1e-3  # the start is really perturbed
    res = _run(w, max_iters=10)
    assert isinstance(res, BAResult)
    t_err, r_err = pose_errors(res.T_w_c, w.T_w_c_true)
    assert t_err.max() < 1e-4
    assert r_err.max() < 1e-5
    assert np.abs(res.points_w - w.points_w_true).max() < 1e-4
    assert res.inlier.all()
    assert res.cost_final < 1e-6 * res.cost_initial
    assert 1 <= res.iterations <= 10


def test_fixed_keyframes_do_not_move():
    w = make_window(np.random.default_rng(1), n_kf=5, n_points=200, noise_px=0.5, n_fixed=2)
    res = _run(w)
    np.testing.assert_array_equal(res.T_w_c[w.fixed], w.T_w_c_init[w.fixed])
    assert not np.allclose(res.T_w_c[~w.fixed], w.T_w_c_init[~w.fixed])


def test_outliers_are_flagged_and_do_not_pull_the_solution():
    w = make_window(np.random.default_rng(2), n_kf=6, n_points=400, noise_px=0.0, outlier_frac=0.05)
    assert w.outlier.sum() > 20
    res = _run(w, max_iters=12)
    assert not res.inlier[w.outlier].any()
    # Inliers that share a landmark with an outlier of a 2-observation track may be undecidable;
    # all others must pass.
    good = _well_observed(w)[w.obs_pt] & ~w.outlier
    assert res.inlier[good].all()
    t_err, r_err = pose_errors(res.T_w_c, w.T_w_c_true)
    assert t_err.max() < 1e-4
    assert r_err.max() < 1e-5


def test_noisy_window_with_outliers_is_accurate():
    w = make_window(np.random.default_rng(3), n_kf=7, n_points=500, noise_px=0.5, outlier_frac=0.05)
    res = _run(w)
    t_err, r_err = pose_errors(res.T_w_c, w.T_w_c_true)
    t0, _ = pose_errors(w.T_w_c_init, w.T_w_c_true)
    assert t_err.max() < 0.01 < t0.max()
    assert np.rad2deg(r_err.max()) < 0.05
    assert res.cost_final < 0.2 * res.cost_initial
    assert (~res.inlier[w.outlier]).mean() > 0.95
    assert res.inlier[~w.outlier].mean() > 0.95


def test_mono_observations_only():
    # Two fixed keyframes fix the gauge including scale, so a left-only window is well posed.
    w = make_window(
        np.random.default_rng(4), n_kf=6, n_points=300, noise_px=0.0, outlier_frac=0.0, mono_frac=1.0
    )
    assert np.isnan(w.obs_u_right).all()
    res = _run(w, max_iters=20)
    t_err, r_err = pose_errors(res.T_w_c, w.T_w_c_true)
    assert t_err.max() < 1e-4
    assert r_err.max() < 1e-5
    assert res.inlier.all()


def test_point_behind_camera_is_handled():
    w = make_window(np.random.default_rng(5), n_kf=5, n_points=200, noise_px=0.0, outlier_frac=0.0)
    pts = w.points_w_init.copy()
    j = 7
    # put landmark j 5 m behind the first keyframe that sees it
    k = w.obs_kf[np.flatnonzero(w.obs_pt == j)[0]]
    pts[j] = w.T_w_c_true[k, :3, 3] - 5.0 * w.T_w_c_true[k, :3, 2]
    res = bundle_adjust(
        w.T_w_c_init, w.fixed, pts, w.obs_kf, w.obs_pt, w.obs_uv, w.obs_u_right, w.cam, max_iters=10
    )
    assert np.all(np.isfinite(res.points_w)) and np.all(np.isfinite(res.T_w_c))
    assert not res.inlier[(w.obs_pt == j) & (w.obs_kf == k)].any()
    t_err, _ = pose_errors(res.T_w_c, w.T_w_c_true)
    assert t_err.max() < 1e-4


def test_refine_pose_recovers_a_perturbed_pose_exactly():
    w = make_window(np.random.default_rng(6), n_kf=3, n_points=300, noise_px=0.0, outlier_frac=0.0)
    sel = w.obs_kf == 1
    T_true = w.T_w_c_true[1]
    T0 = perturb_pose(T_true, np.random.default_rng(7), 0.1, np.deg2rad(2.0))
    pts = w.points_w_true[w.obs_pt[sel]]
    T, inl = refine_pose(T0, pts, w.obs_uv[sel], w.obs_u_right[sel], w.cam)
    t_err, r_err = pose_errors(T[None], T_true[None])
    assert t_err[0] < 1e-6 and r_err[0] < 1e-7
    assert inl.all()
    # mono only (u_right None)
    T, inl = refine_pose(T0, pts, w.obs_uv[sel], None, w.cam)
    t_err, r_err = pose_errors(T[None], T_true[None])
    assert t_err[0] < 1e-6 and r_err[0] < 1e-7


def test_refine_pose_flags_outliers():
    rng = np.random.default_rng(8)
    w = make_window(rng, n_kf=3, n_points=400, noise_px=0.5, outlier_frac=0.1)
    sel = w.obs_kf == 2
    T_true = w.T_w_c_true[2]
    T0 = perturb_pose(T_true, rng, 0.05, np.deg2rad(0.5))
    T, inl = refine_pose(T0, w.points_w_true[w.obs_pt[sel]], w.obs_uv[sel], w.obs_u_right[sel], w.cam)
    t_err, r_err = pose_errors(T[None], T_true[None])
    assert t_err[0] < 0.01 and np.rad2deg(r_err[0]) < 0.05
    out = w.outlier[sel]
    assert out.sum() > 10
    assert not inl[out].any()
    assert inl[~out].mean() > 0.95


def _numeric_jacobians(R, t, p, meas, stereo, cam, eps=1e-6):
    """Central differences of the residual w.r.t. the left pose increment and the point."""
    n = len(p)
    Jp = np.zeros((n, 3, 6))
    Jl = np.zeros((n, 3, 3))
    for a in range(6):
        d = np.zeros((n, 6))
        d[:, a] = eps
        res = []
        for sgn in (1.0, -1.0):
            dR = so3_exp_batch(sgn * d[:, 3:])
            r, _ = stereo_residuals(
                dR @ R, np.einsum("nij,nj->ni", dR, t) + sgn * d[:, :3], p, meas, stereo, cam
            )
            res.append(r)
        Jp[:, :, a] = (res[0] - res[1]) / (2 * eps)
    for a in range(3):
        dp = np.zeros((n, 3))
        dp[:, a] = eps
        rp, _ = stereo_residuals(R, t, p + dp, meas, stereo, cam)
        rm, _ = stereo_residuals(R, t, p - dp, meas, stereo, cam)
        Jl[:, :, a] = (rp - rm) / (2 * eps)
    return Jp, Jl


def test_analytic_jacobians_match_finite_differences():
    rng = np.random.default_rng(9)
    cam = StereoCamera(fx=700.0, fy=690.0, cx=600.0, cy=180.0, baseline_m=0.5)
    n = 50
    R = so3_exp_batch(rng.normal(0, 0.3, (n, 3)))
    t = rng.normal(0, 1.0, (n, 3))
    p_c = np.column_stack([rng.uniform(-5, 5, n), rng.uniform(-2, 2, n), rng.uniform(2, 30, n)])
    p_w = np.einsum("nji,nj->ni", R, p_c - t)  # R^T (p_c - t)
    meas = rng.uniform(0, 600, (n, 3))
    stereo = rng.random(n) < 0.6
    r, valid, J_pose, J_point = stereo_residuals(R, t, p_w, meas, stereo, cam, True)
    assert valid.all()
    np.testing.assert_allclose(r[~stereo, 2], 0.0)
    Jp_num, Jl_num = _numeric_jacobians(R, t, p_w, meas, stereo, cam)
    np.testing.assert_allclose(J_pose, Jp_num, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(J_point, Jl_num, rtol=1e-5, atol=1e-5)


def test_projection_model_matches_the_rig():
    cam = StereoCamera(fx=700.0, fy=700.0, cx=600.0, cy=180.0, baseline_m=0.5)
    # a point 10 m ahead on the optical axis of the left camera
    uvr = cam.project(np.array([[0.0, 0.0, 10.0]]))[0]
    np.testing.assert_allclose(uvr, [600.0, 180.0, 600.0 - 700.0 * 0.5 / 10.0])
    # the right camera, at +b along x, sees the point x = b straight ahead
    assert cam.project(np.array([[0.5, 0.0, 10.0]]))[0, 2] == pytest.approx(600.0)


def test_camera_frame_convention_T_w_c():
    """A pose is camera -> world (``p_w = T_w_c @ p_c``): points placed in the camera frame and projected
    by hand (the pinhole and the right camera at +b along x) pin ``refine_pose`` to that pose."""
    fx, cx, cy, b = 700.0, 600.0, 180.0, 0.5
    cam = StereoCamera(fx=fx, fy=fx, cx=cx, cy=cy, baseline_m=b)
    T_w_c = make_T(so3_exp([0.1, 0.5, -0.2]), [3.0, -1.0, 2.0])
    rng = np.random.default_rng(14)
    p_c = np.column_stack([rng.uniform(-4, 4, 40), rng.uniform(-2, 2, 40), rng.uniform(4, 30, 40)])
    p_c[0] = [0.0, 0.0, 8.0]  # straight ahead: at (cx, cy), right u = cx - fx b / 8
    uv = np.column_stack([cx + fx * p_c[:, 0] / p_c[:, 2], cy + fx * p_c[:, 1] / p_c[:, 2]])
    u_right = cx + fx * (p_c[:, 0] - b) / p_c[:, 2]
    assert uv[0] == pytest.approx([cx, cy]) and u_right[0] == pytest.approx(cx - fx * b / 8.0)
    p_w = p_c @ T_w_c[:3, :3].T + T_w_c[:3, 3]
    T0 = T_w_c @ make_T(so3_exp([0.02, -0.03, 0.01]), [0.1, -0.05, 0.2])  # 23 cm, 2 deg off
    T, inl = refine_pose(T0, p_w, uv, u_right, cam)
    assert inl.all()
    t_err, r_err = pose_errors(T[None], T_w_c[None])
    # Noise-free observations: what is left is the solver's convergence, far below a micrometre.
    assert t_err[0] < 1e-6 and r_err[0] < 1e-7, (t_err[0], r_err[0])


@pytest.mark.parametrize(
    "change, match",
    [
        ({"fixed": np.zeros(4, dtype=bool)}, "fixed"),
        ({"obs_pt": np.full(10, 99)}, "obs_pt"),
        ({"obs_uv": np.full((10, 2), np.nan)}, "obs_uv"),
        ({"obs_kf": np.zeros(9, dtype=int)}, "obs_kf"),
        ({"huber_px": -1.0}, "huber_px"),
        ({"backend": "magic"}, "backend"),
    ],
)
def test_bad_input_is_rejected(change, match):
    args = dict(
        T_w_c=np.tile(np.eye(4), (4, 1, 1)),
        fixed=np.array([True, False, False, False]),
        points_w=np.ones((5, 3)),
        obs_kf=np.arange(10) % 4,
        obs_pt=np.arange(10) % 5,
        obs_uv=np.zeros((10, 2)),
        obs_u_right=np.full(10, np.nan),
        cam=StereoCamera(fx=700.0, fy=700.0, cx=600.0, cy=180.0, baseline_m=0.5),
    )
    args.update(change)
    with pytest.raises(InputError, match=match):
        bundle_adjust(**args)


def test_camera_validation():
    with pytest.raises(InputError, match="baseline_m"):
        StereoCamera(fx=700.0, fy=700.0, cx=600.0, cy=180.0, baseline_m=0.0)


def test_unobserved_landmark_and_keyframe_stay_put():
    w = make_window(np.random.default_rng(10), n_kf=5, n_points=150, noise_px=0.0, outlier_frac=0.0)
    # an extra landmark no one observes, and an extra free keyframe without observations
    pts = np.vstack([w.points_w_init, [[1.0, 2.0, 3.0]]])
    T = np.concatenate([w.T_w_c_init, w.T_w_c_init[-1:]])
    fixed = np.append(w.fixed, False)
    res = bundle_adjust(T, fixed, pts, w.obs_kf, w.obs_pt, w.obs_uv, w.obs_u_right, w.cam, max_iters=10)
    np.testing.assert_array_equal(res.points_w[-1], [1.0, 2.0, 3.0])
    np.testing.assert_allclose(res.T_w_c[-1], T[-1], atol=1e-12)
    t_err, _ = pose_errors(res.T_w_c[:-1], w.T_w_c_true)
    assert t_err.max() < 1e-4


@pytest.mark.parametrize("backend", ["scipy", "gtsam", "pyceres"])
def test_other_backends_reach_the_same_solution(backend):
    pytest.importorskip({"scipy": "scipy", "gtsam": "gtsam", "pyceres": "pyceres"}[backend])
    w = make_window(np.random.default_rng(12), n_kf=4, n_points=60, noise_px=0.5, outlier_frac=0.05)
    ref = _run(w, max_iters=20)
    res = _run(w, max_iters=20, backend=backend)
    t_ref, _ = pose_errors(ref.T_w_c, w.T_w_c_true)
    t_err, _ = pose_errors(res.T_w_c, w.T_w_c_true)
    t0, _ = pose_errors(w.T_w_c_init, w.T_w_c_true)
    assert t_err.max() < 0.2 * t0.max()
    # same optimum (scipy's Huber acts per residual component, so only close)
    tol_m, tol_cost = (5e-3, 0.1) if backend == "scipy" else (2e-4, 0.01)
    np.testing.assert_allclose(res.T_w_c[:, :3, 3], ref.T_w_c[:, :3, 3], atol=tol_m)
    assert abs(res.cost_final - ref.cost_final) < tol_cost * ref.cost_final
    np.testing.assert_array_equal(res.T_w_c[w.fixed], w.T_w_c_init[w.fixed])


def test_duplicate_observations_and_single_mono_observation():
    w = make_window(np.random.default_rng(13), n_kf=5, n_points=150, noise_px=0.0, outlier_frac=0.0)
    # observation 0 repeated (same keyframe, same landmark), and a landmark seen once, left only
    kf = np.append(w.obs_kf, [w.obs_kf[0], 4])
    k4 = w.T_w_c_true[4]
    p_new = (k4 @ np.array([1.0, 0.5, 12.0, 1.0]))[:3]
    uv_new = w.cam.project(np.array([[1.0, 0.5, 12.0]]))[0, :2]
    pts = np.vstack([w.points_w_init, p_new + [0.3, -0.2, 0.5]])
    pt = np.append(w.obs_pt, [w.obs_pt[0], len(pts) - 1])
    uv = np.vstack([w.obs_uv, w.obs_uv[0], uv_new])
    ur = np.append(w.obs_u_right, [w.obs_u_right[0], np.nan])
    res = bundle_adjust(w.T_w_c_init, w.fixed, pts, kf, pt, uv, ur, w.cam, max_iters=10)
    assert np.all(np.isfinite(res.points_w))
    t_err, r_err = pose_errors(res.T_w_c, w.T_w_c_true)
    assert t_err.max() < 1e-4 and r_err.max() < 1e-5
    # the single mono observation is fitted (its depth is free), so it is an inlier
    assert res.inlier.all()
    T_c_w = inv_T(res.T_w_c[4])
    q = T_c_w[:3, :3] @ res.points_w[-1] + T_c_w[:3, 3]
    np.testing.assert_allclose(w.cam.project(q[None])[0, :2], uv_new, atol=1e-3)


def test_no_observations_returns_the_input():
    T = np.tile(np.eye(4), (2, 1, 1))
    cam = StereoCamera(fx=700.0, fy=700.0, cx=600.0, cy=180.0, baseline_m=0.5)
    e = np.zeros(0, dtype=int)
    res = bundle_adjust(T, np.array([True, False]), np.ones((3, 3)), e, e, np.zeros((0, 2)), np.zeros(0), cam)
    np.testing.assert_array_equal(res.T_w_c, T)
    np.testing.assert_array_equal(res.points_w, np.ones((3, 3)))
    assert res.iterations == 0 and res.inlier.shape == (0,)


def test_schur_blocks_match_the_dense_normal_equations():
    """ba_schur.linearize against J^T W J built from the finite-difference-checked Jacobians."""
    from vo.backend import ba_schur

    w = make_window(np.random.default_rng(14), n_kf=4, n_points=40, noise_px=0.5, outlier_frac=0.1)
    stereo = np.isfinite(w.obs_u_right)
    meas = np.column_stack([w.obs_uv, np.where(stereo, w.obs_u_right, 0.0)])
    T_c_w = inv_T(w.T_w_c_init)
    R, t = T_c_w[:, :3, :3], T_c_w[:, :3, 3]
    pts = w.points_w_init
    prob = ba_schur.WindowProblem(4, w.fixed, len(pts), w.obs_kf, w.obs_pt, meas, stereo, w.cam, 1.0)
    use = np.ones(len(meas), bool)
    Hpp, gp, Hll, gl, B, off = ba_schur.linearize(prob, R, t, pts, use)
    assert off is None  # the offset held fixed: no offset rows
    # dense: parameters = free poses (6 each), then points (3 each)
    H, g = dense_normal_equations(w, R, t, pts, meas, stereo)
    free = np.flatnonzero(~w.fixed)
    nf, m = len(free), len(pts)
    for i in range(nf):
        np.testing.assert_allclose(Hpp[i], H[6 * i : 6 * i + 6, 6 * i : 6 * i + 6], rtol=1e-9, atol=1e-6)
        np.testing.assert_allclose(gp[i], g[6 * i : 6 * i + 6], rtol=1e-9, atol=1e-6)
    for j in range(m):
        c = 6 * nf + 3 * j
        np.testing.assert_allclose(Hll[:, j].reshape(3, 3), H[c : c + 3, c : c + 3], rtol=1e-9, atol=1e-6)
        np.testing.assert_allclose(gl[:, j], g[c : c + 3], rtol=1e-9, atol=1e-6)
    # pose-landmark blocks of the observations from free keyframes
    order_kf, order_pt = prob.obs_kf, prob.obs_pt
    for o in range(len(order_kf)):
        f = np.flatnonzero(free == order_kf[o])
        if f.size:
            c = 6 * nf + 3 * order_pt[o]
            np.testing.assert_allclose(
                B[o], H[6 * f[0] : 6 * f[0] + 6, c : c + 3], rtol=1e-9, atol=1e-6
            )


def test_refine_pose_with_points_behind_the_camera():
    w = make_window(np.random.default_rng(15), n_kf=2, n_points=100, noise_px=0.0, outlier_frac=0.0)
    sel = w.obs_kf == 1
    T_true = w.T_w_c_true[1]
    pts = w.points_w_true[w.obs_pt[sel]].copy()
    # mirror five landmarks to behind the camera (their measurements stay)
    T_c_w = inv_T(T_true)
    p_c = pts[:5] @ T_c_w[:3, :3].T + T_c_w[:3, 3]
    p_c[:, 2] *= -1.0
    pts[:5] = (p_c - T_c_w[:3, 3]) @ T_c_w[:3, :3]
    T0 = perturb_pose(T_true, np.random.default_rng(16), 0.05, np.deg2rad(0.5))
    T, inl = refine_pose(T0, pts, w.obs_uv[sel], w.obs_u_right[sel], w.cam)
    assert not inl[:5].any() and inl[5:].all()
    t_err, r_err = pose_errors(T[None], T_true[None])
    assert t_err[0] < 1e-6 and r_err[0] < 1e-7


def test_zero_iterations_returns_the_input():
    w = make_window(np.random.default_rng(17), n_kf=3, n_points=50)
    res = _run(w, max_iters=0)
    np.testing.assert_array_equal(res.T_w_c, w.T_w_c_init)
    np.testing.assert_array_equal(res.points_w, w.points_w_init)
    assert res.iterations == 0 and res.cost_final == res.cost_initial


def test_solution_does_not_depend_on_observation_order_or_world_frame():
    w = make_window(np.random.default_rng(18), n_kf=5, n_points=150, noise_px=0.5, outlier_frac=0.05)
    ref = _run(w, max_iters=10)
    perm = np.random.default_rng(19).permutation(len(w.obs_kf))
    res = bundle_adjust(
        w.T_w_c_init, w.fixed, w.points_w_init, w.obs_kf[perm], w.obs_pt[perm], w.obs_uv[perm],
        w.obs_u_right[perm], w.cam, max_iters=10,
    )  # fmt: skip
    np.testing.assert_allclose(res.T_w_c, ref.T_w_c, atol=1e-9)
    np.testing.assert_array_equal(res.inlier, ref.inlier[perm])
    # the same problem expressed in another world frame: the solution moves with it
    T_a_w = perturb_pose(np.eye(4), np.random.default_rng(20), 10.0, 1.0)
    pts_a = w.points_w_init @ T_a_w[:3, :3].T + T_a_w[:3, 3]
    res_a = bundle_adjust(
        T_a_w @ w.T_w_c_init, w.fixed, pts_a, w.obs_kf, w.obs_pt, w.obs_uv, w.obs_u_right, w.cam, max_iters=10
    )
    np.testing.assert_allclose(res_a.T_w_c, T_a_w @ ref.T_w_c, atol=1e-6)
    # LM's diagonal damping of the landmarks depends on the world axes, so after 10 iterations a
    # landmark with an outlier among its observations (which it may partly fit) can sit elsewhere;
    # all the others agree
    good = _well_observed(w, min_obs=2)
    moved = res_a.points_w - (ref.points_w @ T_a_w[:3, :3].T + T_a_w[:3, 3])
    assert good.sum() > 100
    assert np.abs(moved[good]).max() < 1e-3
    assert res_a.cost_final == pytest.approx(ref.cost_final, rel=1e-3)


def test_converges_from_a_far_start():
    w = make_window(
        np.random.default_rng(21), n_kf=5, n_points=300, noise_px=0.0, outlier_frac=0.05,
        pose_sigma_m=0.5, pose_sigma_deg=5.0, point_sigma_m=1.0,
    )  # fmt: skip
    t0, r0 = pose_errors(w.T_w_c_init, w.T_w_c_true)
    assert t0.max() > 0.3 and np.rad2deg(r0.max()) > 3.0
    res = _run(w, max_iters=20)
    t_err, r_err = pose_errors(res.T_w_c, w.T_w_c_true)
    assert t_err.max() < 1e-4 and r_err.max() < 1e-5
    # an outlier on a two-view landmark can be fitted exactly by moving the landmark; others cannot
    n_obs = np.bincount(w.obs_pt)[w.obs_pt]
    assert not res.inlier[w.outlier & (n_obs >= 3)].any()


def test_single_view_landmarks_in_closed_form_give_the_joint_optimum():
    rng = np.random.default_rng(22)
    w = make_window(rng, n_kf=5, n_points=200, noise_px=0.5, outlier_frac=0.0)
    # add 60 landmarks seen once (30 stereo, 30 mono) from free keyframes, starting off their rays
    extra_kf = rng.integers(2, 5, 60)
    p_c = np.column_stack([rng.uniform(-5, 5, 60), rng.uniform(-1.5, 1.5, 60), rng.uniform(4, 30, 60)])
    uvr = w.cam.project(p_c) + rng.normal(0, 0.5, (60, 3))
    p_w = np.einsum("nij,nj->ni", w.T_w_c_true[extra_kf, :3, :3], p_c) + w.T_w_c_true[extra_kf, :3, 3]
    m0 = len(w.points_w_init)
    pts = np.vstack([w.points_w_init, p_w + rng.normal(0, 0.3, (60, 3))])
    kf = np.append(w.obs_kf, extra_kf)
    pt = np.append(w.obs_pt, m0 + np.arange(60))
    uv = np.vstack([w.obs_uv, uvr[:, :2]])
    ur = np.append(w.obs_u_right, np.where(np.arange(60) < 30, uvr[:, 2], np.nan))
    args = (w.T_w_c_init, w.fixed, pts, kf, pt, uv, ur, w.cam)
    fast = bundle_adjust(*args, max_iters=30)
    full = bundle_adjust(*args, max_iters=30, single_view_closed_form=False)
    np.testing.assert_allclose(fast.T_w_c, full.T_w_c, atol=1e-6)
    assert fast.cost_final == pytest.approx(full.cost_final, rel=1e-6, abs=1e-6)
    assert fast.inlier[-60:].all()
    # stereo ones: triangulated from the observation in the solved camera
    T_c_w = inv_T(fast.T_w_c[extra_kf[:30]])
    q = np.einsum("nij,nj->ni", T_c_w[:, :3, :3], fast.points_w[m0 : m0 + 30]) + T_c_w[:, :3, 3]
    np.testing.assert_allclose(w.cam.project(q), uvr[:30], atol=1e-6)
    # mono ones: on the observed ray, at the depth they had in that camera (after the poses moved)
    T_c_w = inv_T(fast.T_w_c[extra_kf[30:]])
    q = np.einsum("nij,nj->ni", T_c_w[:, :3, :3], fast.points_w[m0 + 30 :]) + T_c_w[:, :3, 3]
    q0 = np.einsum("nij,nj->ni", T_c_w[:, :3, :3], pts[m0 + 30 :]) + T_c_w[:, :3, 3]
    np.testing.assert_allclose(w.cam.project(q)[:, :2], uvr[30:, :2], atol=1e-6)
    np.testing.assert_allclose(q[:, 2], q0[:, 2], rtol=1e-12)
