"""The rig's disparity offset as an unknown of the window BA: known answers, derivatives, backends."""

from __future__ import annotations

import numpy as np
import pytest

from vo.backend import ba_schur
from vo.backend.ba import bundle_adjust, stereo_residuals
from vo.backend.ba_synth import dense_normal_equations, make_window, pose_errors
from vo.errors import InputError
from vo.geometry import inv_T

TRUE_OFFSET_PX = 0.25


def _run(w, **kw):
    return bundle_adjust(
        w.T_w_c_init, w.fixed, w.points_w_init, w.obs_kf, w.obs_pt, w.obs_uv, w.obs_u_right, w.cam, **kw
    )


def test_noise_free_window_recovers_the_offset_and_the_poses():
    w = make_window(np.random.default_rng(31), n_kf=6, n_points=400, noise_px=0.0, outlier_frac=0.0,
                    disparity_offset_px=TRUE_OFFSET_PX)
    held = _run(w, max_iters=20)  # offset held at 0: the far points' depths are wrong, so are the poses
    t_held, _ = pose_errors(held.T_w_c, w.T_w_c_true)
    assert t_held.max() > 5e-3 and held.disparity_offset_sigma_px is None
    free = _run(w, max_iters=20, disparity_offset_sigma_px=100.0)  # a prior too weak to matter
    t_err, r_err = pose_errors(free.T_w_c, w.T_w_c_true)
    assert t_err.max() < 1e-6 and r_err.max() < 1e-7
    assert free.disparity_offset_px == pytest.approx(TRUE_OFFSET_PX, abs=1e-5)
    assert free.inlier.all()
    # under the prior N(0, 0.3^2) the estimate is the posterior mean of a (nearly) linear Gaussian
    # problem: the truth shrunk towards 0 by the prior's share of the posterior information
    res = _run(w, max_iters=20, disparity_offset_sigma_px=0.3)
    share = (res.disparity_offset_sigma_px / 0.3) ** 2
    assert 0.01 < share < 0.5
    assert res.disparity_offset_px == pytest.approx(TRUE_OFFSET_PX * (1 - share), abs=1e-3)
    assert 0 < res.disparity_offset_sigma_px < free.disparity_offset_sigma_px
    # given exactly, the offset is subtracted and the window solves to the truth too
    given = _run(w, max_iters=20, disparity_offset_px=TRUE_OFFSET_PX)
    t_given, _ = pose_errors(given.T_w_c, w.T_w_c_true)
    assert t_given.max() < 1e-4 and given.disparity_offset_px == TRUE_OFFSET_PX


def test_noisy_window_estimates_the_offset_within_its_sigma():
    errs, sigmas = [], []
    for seed in range(6):
        w = make_window(np.random.default_rng(40 + seed), n_kf=7, n_points=600, noise_px=0.3,
                        outlier_frac=0.05, disparity_offset_px=TRUE_OFFSET_PX)
        res = _run(w, max_iters=20, disparity_offset_sigma_px=0.3)
        errs.append(res.disparity_offset_px - TRUE_OFFSET_PX)
        sigmas.append(res.disparity_offset_sigma_px)
        held = _run(w, max_iters=20)
        assert pose_errors(res.T_w_c, w.T_w_c_true)[0].max() < pose_errors(held.T_w_c, w.T_w_c_true)[0].max()
    # the sigma is in units of a 1 px observation noise; the data's is 0.3 px
    z = np.abs(errs) / (0.3 * np.array(sigmas))
    assert np.max(np.abs(errs)) < 0.05 and np.median(z) < 2.0, (errs, sigmas)


def test_without_stereo_the_prior_holds_the_offset():
    w = make_window(np.random.default_rng(32), n_kf=4, n_points=200, noise_px=0.3, outlier_frac=0.0,
                    mono_frac=1.0)
    res = _run(w, max_iters=10, disparity_offset_px=0.1, disparity_offset_sigma_px=0.3)
    assert res.disparity_offset_px == pytest.approx(0.1, abs=1e-12)
    assert res.disparity_offset_sigma_px == pytest.approx(0.3, rel=1e-6)


def _problem(w, offset_sigma=0.3):
    stereo = np.isfinite(w.obs_u_right)
    meas = np.column_stack([w.obs_uv, np.where(stereo, w.obs_u_right, 0.0)])
    prob = ba_schur.WindowProblem(len(w.fixed), w.fixed, len(w.points_w_init), w.obs_kf, w.obs_pt, meas,
                                  stereo, w.cam, 1.0, offset_sigma)
    T_c_w = inv_T(w.T_w_c_init)
    return prob, meas, stereo, T_c_w[:, :3, :3].copy(), T_c_w[:, :3, 3].copy()


def _dense(w, prob, meas, stereo, R, t, pts, delta):
    """J^T W J and J^T W r over (free poses, points, offset): the finite-difference-checked pose and
    point Jacobians of ``stereo_residuals`` and a central difference of the residuals in the offset."""
    def resid(d):
        r, valid = stereo_residuals(R[w.obs_kf], t[w.obs_kf], pts[w.obs_pt], meas, stereo, w.cam)
        r[:, 2] += d * (stereo & valid)
        return r

    eps = 1e-4
    Jd = (resid(delta + eps) - resid(delta - eps)) / (2 * eps)  # (o, 3): d r / d offset
    np.testing.assert_allclose(Jd[:, :2], 0.0, atol=1e-9)
    np.testing.assert_allclose(Jd[:, 2], stereo.astype(float), atol=1e-9)
    H, g = dense_normal_equations(w, R, t, pts, meas, stereo, offset=(delta, Jd, prob.offset_info))
    return H, g, int((~w.fixed).sum()), len(pts)


def test_offset_blocks_match_the_dense_normal_equations():
    """ba_schur.linearize's offset rows against J^T W J with a finite-difference offset column."""
    w = make_window(np.random.default_rng(33), n_kf=4, n_points=40, noise_px=0.5, outlier_frac=0.1,
                    disparity_offset_px=TRUE_OFFSET_PX)
    prob, meas, stereo, R, t = _problem(w)
    pts, delta = w.points_w_init, 0.07
    use = np.ones(len(meas), bool)
    _, _, _, _, _, off = ba_schur.linearize(prob, R, t, pts, use, delta)
    H, g, nf, m = _dense(w, prob, meas, stereo, R, t, pts, delta)
    assert off.Hdd == pytest.approx(H[-1, -1], rel=1e-9)
    assert off.gd == pytest.approx(g[-1], rel=1e-9)
    np.testing.assert_allclose(off.Hdp.reshape(-1), H[-1, : 6 * nf], rtol=1e-9, atol=1e-6)
    Wd_dense = H[-1, 6 * nf : 6 * nf + 3 * m].reshape(m, 3).T
    np.testing.assert_allclose(off.Wd, Wd_dense, rtol=1e-9, atol=1e-6)


def test_reduced_system_and_sigma_match_the_dense_schur_complement():
    w = make_window(np.random.default_rng(34), n_kf=4, n_points=40, noise_px=0.5, outlier_frac=0.0,
                    disparity_offset_px=TRUE_OFFSET_PX)
    prob, meas, stereo, R, t = _problem(w)
    pts, delta = w.points_w_init, 0.03
    use = np.ones(len(meas), bool)
    Hpp, gp, Hll, gl, B, off = ba_schur.linearize(prob, R, t, pts, use, delta)
    Ui = ba_schur.upper_cholesky_inverse_soa(Hll)
    z = ba_schur.lower_solve_soa(Ui, gl)
    S, b, _, _ = ba_schur.reduced_system(prob, Hpp, gp, B, off, Ui, z, 0.0, np.zeros((prob.n_free, 6)), 0.0)
    H, g, nf, m = _dense(w, prob, meas, stereo, R, t, pts, delta)
    keep = np.r_[0 : 6 * nf, H.shape[0] - 1]  # free poses and the offset
    lm = np.arange(6 * nf, 6 * nf + 3 * m)
    Hll_inv = np.linalg.inv(H[np.ix_(lm, lm)])
    S_dense = H[np.ix_(keep, keep)] - H[np.ix_(keep, lm)] @ Hll_inv @ H[np.ix_(lm, keep)]
    b_dense = g[keep] - H[np.ix_(keep, lm)] @ Hll_inv @ g[lm]
    np.testing.assert_allclose(S, S_dense, rtol=1e-7, atol=1e-5)
    np.testing.assert_allclose(b, b_dense, rtol=1e-7, atol=1e-5)
    _, sigma = ba_schur.offset_newton(prob, R, t, pts, use, delta)
    assert sigma == pytest.approx(np.sqrt(np.linalg.inv(H)[-1, -1]), rel=1e-5)


def test_scipy_backend_reaches_the_same_offset():
    pytest.importorskip("scipy")
    w = make_window(np.random.default_rng(35), n_kf=5, n_points=150, noise_px=0.3, outlier_frac=0.0,
                    disparity_offset_px=TRUE_OFFSET_PX)
    ref = _run(w, max_iters=40, disparity_offset_sigma_px=0.3)
    res = _run(w, max_iters=40, disparity_offset_sigma_px=0.3, backend="scipy")
    # measured: 0.2154 (schur, 4 iterations) and 0.2224 px (scipy, 40 evaluations): TRF creeps along
    # the valley in which the offset and the far points' depths trade, and stops at a slightly
    # higher cost (+4 %); schur's is the lower one
    assert res.disparity_offset_px == pytest.approx(ref.disparity_offset_px, abs=0.02)
    assert abs(ref.disparity_offset_px - TRUE_OFFSET_PX) < 0.05
    assert ref.cost_final <= res.cost_final < 1.1 * ref.cost_final
    np.testing.assert_allclose(res.T_w_c[:, :3, 3], ref.T_w_c[:, :3, 3], atol=5e-3)
    assert res.disparity_offset_sigma_px == pytest.approx(ref.disparity_offset_sigma_px, rel=0.05)


@pytest.mark.parametrize("backend", ["gtsam", "pyceres"])
def test_backends_without_the_offset_unknown(backend):
    pytest.importorskip(backend)
    w = make_window(np.random.default_rng(36), n_kf=4, n_points=60, noise_px=0.5, outlier_frac=0.05,
                    disparity_offset_px=TRUE_OFFSET_PX)
    with pytest.raises(InputError, match="holds the disparity offset fixed"):
        _run(w, disparity_offset_sigma_px=0.3, backend=backend)
    # a given offset is subtracted before the backend sees the measurements: same optimum as schur
    ref = _run(w, max_iters=20, disparity_offset_px=TRUE_OFFSET_PX)
    res = _run(w, max_iters=20, disparity_offset_px=TRUE_OFFSET_PX, backend=backend)
    np.testing.assert_allclose(res.T_w_c[:, :3, 3], ref.T_w_c[:, :3, 3], atol=2e-4)
    assert abs(res.cost_final - ref.cost_final) < 0.01 * ref.cost_final


@pytest.mark.parametrize("kw, match", [
    ({"disparity_offset_sigma_px": 0.0}, "disparity_offset_sigma_px"),
    ({"disparity_offset_sigma_px": float("nan")}, "disparity_offset_sigma_px"),
    ({"disparity_offset_px": float("inf")}, "disparity_offset_px"),
])
def test_bad_offset_arguments_are_rejected(kw, match):
    w = make_window(np.random.default_rng(37), n_kf=3, n_points=30)
    with pytest.raises(InputError, match=match):
        _run(w, **kw)


def _fixed_keyframe_errors(w):
    """The window's poses with its second fixed keyframe moved: a 1 % error of the fixed baseline
    (scale) and a 1 mrad yaw error, the kind of error a fixed keyframe carries from earlier windows."""
    from vo.geometry import make_T, so3_exp

    scale = w.T_w_c_init.copy()
    scale[1, :3, 3] = scale[0, :3, 3] + 1.01 * (scale[1, :3, 3] - scale[0, :3, 3])
    yaw = w.T_w_c_init.copy()
    yaw[1] = yaw[1] @ make_T(so3_exp([0.0, 1e-3, 0.0]), np.zeros(3))
    return {"scale": scale, "yaw": yaw}


def test_gauge_keyframes_keep_fixed_pose_errors_out_of_the_offset():
    """With two keyframes held, the offset trades with the fixed keyframes' errors (measured: -0.02..
    -0.03 px for a 1 % baseline error, +-0.04 px for 1 mrad of yaw); estimated by a Gauss-Newton step
    with only the oldest held (``disparity_offset_gauge_keyframes=1``) it is what the window's data
    say whatever the fixed poses (measured: within 5e-4 px)."""
    for seed in range(3):
        w = make_window(np.random.default_rng(50 + seed), n_kf=7, n_points=600, noise_px=0.3,
                        outlier_frac=0.05, disparity_offset_px=TRUE_OFFSET_PX, depth_range_m=(3.0, 60.0))
        assert w.fixed[:2].all() and not w.fixed[2:].any()

        def run(T, w=w, **kw):
            return bundle_adjust(T, w.fixed, w.points_w_init, w.obs_kf, w.obs_pt, w.obs_uv, w.obs_u_right,
                                 w.cam, max_iters=20, disparity_offset_sigma_px=100.0, **kw)

        ref = run(w.T_w_c_init)
        ref1 = run(w.T_w_c_init, disparity_offset_gauge_keyframes=1)
        assert abs(ref1.disparity_offset_px - TRUE_OFFSET_PX) < 3 * 0.3 * ref1.disparity_offset_sigma_px
        # freeing a keyframe can only widen the offset's marginal
        assert ref1.disparity_offset_sigma_px > ref.disparity_offset_sigma_px
        moved = []
        for T in _fixed_keyframe_errors(w).values():
            held = run(T)
            free = run(T, disparity_offset_gauge_keyframes=1)
            moved.append(abs(held.disparity_offset_px - ref.disparity_offset_px))
            assert free.disparity_offset_px == pytest.approx(ref1.disparity_offset_px, abs=2e-3)
            np.testing.assert_array_equal(free.T_w_c, held.T_w_c)  # the step moves the estimate only
        assert max(moved) > 0.015, moved


def test_offset_newton_step_reaches_the_joint_optimum():
    """From the solution with the offset held at its prior mean, one Gauss-Newton step of the offset
    lands on the joint solution's estimate (measured: within 2e-3 px, sigma within 1 %); at the joint
    solution the step is (nearly) zero."""
    from vo.backend.ba import chi2_inliers

    for seed in (40, 41):
        w = make_window(np.random.default_rng(seed), n_kf=7, n_points=600, noise_px=0.3, outlier_frac=0.05,
                        disparity_offset_px=TRUE_OFFSET_PX)
        joint = _run(w, max_iters=30, disparity_offset_sigma_px=0.3)
        held = _run(w, max_iters=30)
        prob = _problem(w)[0]
        for res, delta, tol in ((held, 0.0, 5e-3), (joint, joint.disparity_offset_px, 2e-3)):
            T_c_w = inv_T(res.T_w_c)
            R, t = T_c_w[:, :3, :3].copy(), T_c_w[:, :3, 3].copy()
            r, valid, _ = prob.residuals(R, t, res.points_w, delta)  # the problem's (sorted) order
            use = chi2_inliers(r.T, valid, prob.stereo, 1.0)
            est, sigma = ba_schur.offset_newton(prob, R, t, res.points_w, use, delta)
            assert est == pytest.approx(joint.disparity_offset_px, abs=tol)
            assert sigma == pytest.approx(joint.disparity_offset_sigma_px, rel=0.02)


def test_gauge_keyframes_argument_is_checked():
    w = make_window(np.random.default_rng(37), n_kf=3, n_points=30)
    with pytest.raises(InputError, match="disparity_offset_gauge_keyframes"):
        _run(w, disparity_offset_sigma_px=0.3, disparity_offset_gauge_keyframes=0)
    with pytest.raises(InputError, match="disparity_offset_gauge_keyframes needs backend 'schur'"):
        _run(w, disparity_offset_sigma_px=0.3, disparity_offset_gauge_keyframes=1, backend="scipy")


def test_fusion_averages_windows_instead_of_following_the_newest():
    """``vo.pipeline.fuse_disparity_offset``: the window's data count 1/keyframes in the information
    (both modes); "average" counts them so in the mean too, "window" takes the window's posterior."""
    from vo.pipeline import fuse_disparity_offset

    info0 = 1 / 0.5**2
    # a window whose data alone say +0.3 px with information 96 (sigma 0.102), 4 keyframes
    data_info, data_mean, k = 96.0, 0.3, 4
    post_info = info0 + data_info
    post_mean = data_info * data_mean / post_info
    m, i = fuse_disparity_offset(0.0, info0, post_mean, post_info**-0.5, k, "average")
    assert i == pytest.approx(info0 + data_info / k)
    assert m == pytest.approx((data_info / k) * data_mean / (info0 + data_info / k))
    m_w, i_w = fuse_disparity_offset(0.0, info0, post_mean, post_info**-0.5, k, "window")
    assert (m_w, i_w) == (pytest.approx(post_mean), pytest.approx(i))
    assert m < m_w
    # n windows saying the same thing: the average converges to it, the information is capped
    for _ in range(200):
        post_info = i + data_info
        m, i = fuse_disparity_offset(m, i, (i * m + data_info * data_mean) / post_info, post_info**-0.5, k,
                                     "average", max_info=1 / 0.02**2)
    assert m == pytest.approx(data_mean, abs=0.01) and i == pytest.approx(1 / 0.02**2)
    # a window that adds no information leaves the estimate alone
    assert fuse_disparity_offset(0.1, 50.0, 0.4, 50.0**-0.5, 5, "average") == (0.1, 50.0)
