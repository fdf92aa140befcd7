"""The compiled BA kernels (vo.backend.kernels) against their numpy reference definitions.

The window's normal-equation blocks, its cost, the rows of the Schur complement's V and the pose
refinement's system are compared on synthetic windows that hold every case the kernels branch on:
mono and stereo observations, gross outliers (Huber's linear zone), points behind a camera, fixed
keyframes, observation weights, observations outside ``use``, the disparity offset held or free,
and a landmark observed twice by the same keyframe.
"""

from __future__ import annotations

import numpy as np
import pytest

from vo.backend import ba as model
from vo.backend import ba_schur, kernels
from vo.backend.ba_synth import make_window
from vo.geometry import inv_T


def _window_problem(seed: int, offset_sigma, weighted: bool, duplicate: bool):
    rng = np.random.default_rng(seed)
    w = make_window(rng, n_kf=5, n_points=120, noise_px=0.5, outlier_frac=0.1, mono_frac=0.3)
    stereo = np.isfinite(w.obs_u_right)
    meas = np.column_stack([w.obs_uv, np.where(stereo, w.obs_u_right, 0.0)])
    obs_kf, obs_pt = w.obs_kf.copy(), w.obs_pt.copy()
    if duplicate:  # the first observation again, as a mono one of the same keyframe and landmark
        obs_kf, obs_pt = np.r_[obs_kf, obs_kf[:1]], np.r_[obs_pt, obs_pt[:1]]
        meas = np.vstack([meas, meas[:1] + [0.3, -0.2, 0.0]])
        stereo = np.r_[stereo, False]
    T_c_w = inv_T(w.T_w_c_init)
    R, t = T_c_w[:, :3, :3].copy(), T_c_w[:, :3, 3].copy()
    pts = w.points_w_init.copy()
    # one landmark behind the first free keyframe, so its observations there are invalid
    k = int(np.flatnonzero(~w.fixed)[0])
    j = int(obs_pt[obs_kf == k][0])
    pts[j] = inv_T(T_c_w[k])[:3, :3] @ np.array([0.0, 0.0, -2.0]) + inv_T(T_c_w[k])[:3, 3]
    n = len(obs_kf)
    weight = rng.uniform(0.2, 1.0, n) if weighted else None
    prob = ba_schur.WindowProblem(
        len(R), w.fixed, len(pts), obs_kf, obs_pt, meas, stereo, w.cam, 1.0, offset_sigma, None, weight
    )
    use = rng.random(n) > 0.1
    return prob, R, t, pts, use


def _assert_close(a, b, what):
    scale = max(float(np.abs(b).max(initial=0.0)), 1e-300)
    err = float(np.abs(np.asarray(a) - np.asarray(b)).max(initial=0.0)) / scale
    assert err <= 1e-12, f"{what}: relative difference {err:.3g}"


@pytest.mark.parametrize(
    "seed, offset_sigma, weighted, duplicate",
    [(0, None, False, False), (1, 0.3, True, False), (2, 0.3, False, True), (3, None, True, True)],
)
def test_window_kernels_match_the_numpy_reference(seed, offset_sigma, weighted, duplicate):
    prob, R, t, pts, use = _window_problem(seed, offset_sigma, weighted, duplicate)
    delta = 0.0 if offset_sigma is None else 0.07
    # the cases the kernels branch on are really there
    r, valid, _ = prob.residuals(R, t, pts, delta)
    assert (~valid).any() and (~prob.stereo).any() and ((r * r).sum(axis=0) > 1.0).any() and (~use).any()
    assert (prob.free_of_kf < 0).any()

    assert prob.cost(R, t, pts, use, delta) == pytest.approx(prob.cost_reference(R, t, pts, use, delta),
                                                             rel=1e-12)
    got = ba_schur.linearize(prob, R, t, pts, use, delta)
    want = ba_schur.linearize_reference(prob, R, t, pts, use, delta)
    for name, a, b in zip(("Hpp", "gp", "Hll", "gl"), got[:4], want[:4], strict=True):
        _assert_close(a, b, name)
    on_free = prob.obs_free >= 0
    _assert_close(got[4][on_free], want[4][on_free], "B")
    assert not got[4][~on_free].any()  # fixed keyframes' blocks are zero
    if offset_sigma is None:
        assert got[5] is None and want[5] is None
    else:
        for name in ("Hdd", "gd", "Hdp", "Wd"):
            _assert_close(getattr(got[5], name), getattr(want[5], name), name)

    # the rows of V: kernels.schur_rows against V = B U^-1 scattered (duplicates summed) in numpy
    Hpp, gp, Hll, gl, B, off = want
    Hd = Hll.copy()
    Hd[[0, 4, 8]] *= 1.0 + 1e-3  # damped as LM does: mono landmarks of little parallax are singular
    Ui = ba_schur.upper_cholesky_inverse_soa(Hd)
    assert np.isfinite(Ui).all()
    m = prob.n_pt
    V = np.zeros((6 * prob.n_free, 3 * m))
    for o in np.flatnonzero(on_free):
        j, f = prob.obs_pt[o], prob.obs_free[o]
        U_inv = np.array([[Ui[0, j], Ui[1, j], Ui[2, j]], [0.0, Ui[3, j], Ui[4, j]], [0.0, 0.0, Ui[5, j]]])
        V[6 * f : 6 * f + 6, [j, m + j, 2 * m + j]] += B[o] @ U_inv
    Vm = np.full_like(V, np.nan)
    Vm[V == 0.0] = 0.0  # entries no observation touches are left as they are
    kernels.schur_rows(B, np.ascontiguousarray(Ui), prob.obs_pt, prob.obs_free, Vm)
    kernels.schur_rows(B, np.ascontiguousarray(Ui), prob.obs_pt, prob.obs_free, Vm)  # idempotent
    _assert_close(Vm, V, "V")


@pytest.mark.parametrize("offset_sigma", [None, 0.3])
def test_the_compiled_lm_loop_is_the_reference_loop(offset_sigma):
    """kernels.lm_window against ba_schur.lm_window_reference, itself on the numpy linearisation:
    the same iterations, damping and state."""
    prob, R, t, pts, use = _window_problem(5, offset_sigma, True, False)
    delta = 0.0 if offset_sigma is None else 0.05
    got = ba_schur.lm_window(prob, R, t, pts, use, 8, model.INITIAL_DAMPING, 1e-12, delta)

    saved = ba_schur.linearize, ba_schur.WindowProblem.cost
    try:
        ba_schur.linearize = ba_schur.linearize_reference
        ba_schur.WindowProblem.cost = ba_schur.WindowProblem.cost_reference
        want = ba_schur.lm_window_reference(prob, R, t, pts, use, 8, model.INITIAL_DAMPING, 1e-12, delta)
    finally:
        ba_schur.linearize, ba_schur.WindowProblem.cost = saved
    assert got[4] == want[4] == 8  # the same iterations, all used
    assert got[5] == pytest.approx(want[5], rel=1e-9)  # and the same damping at the end
    assert np.abs(got[0] - R).max() > 1e-4  # the poses really moved
    np.testing.assert_allclose(got[0], want[0], atol=1e-10)
    np.testing.assert_allclose(got[1], want[1], atol=1e-10)
    np.testing.assert_allclose(got[2], want[2], atol=1e-9)
    assert got[3] == pytest.approx(want[3], abs=1e-10)
    if offset_sigma is not None:
        assert got[3] != delta


def test_pose_kernels_match_the_numpy_reference():
    rng = np.random.default_rng(7)
    w = make_window(rng, n_kf=3, n_points=300, noise_px=0.5, outlier_frac=0.1, mono_frac=0.3)
    k = 2
    sel = w.obs_kf == k
    pts_T = np.ascontiguousarray(w.points_w_init[w.obs_pt[sel]].T)
    stereo = np.isfinite(w.obs_u_right[sel])
    meas = np.column_stack([w.obs_uv[sel], np.where(stereo, w.obs_u_right[sel], 0.0)])
    meas_T = np.ascontiguousarray(meas.T)
    T_c_w = inv_T(w.T_w_c_init[k])
    R, t = T_c_w[:3, :3].copy(), T_c_w[:3, 3].copy()
    pts_T[:, 0] = R.T @ (np.array([0.0, 0.0, -1.0]) - t)  # one point behind the camera
    n = pts_T.shape[1]
    use = rng.random(n) > 0.1
    weight = rng.uniform(0.2, 1.0, n)
    cam, hk = w.cam, 1.0
    kargs = (cam.fx, cam.fy, cam.cx, cam.cy, cam.baseline_m, hk, model.MIN_DEPTH_M)
    penalty = float(model.huber_rho(model.BEHIND_PENALTY_PX**2, hk))

    H, g = kernels.pose_normal_equations(R, t, pts_T, meas_T, stereo, use, weight, *kargs)
    cost = kernels.pose_cost(R, t, pts_T, meas_T, stereo, use, weight, *kargs, penalty)
    # numpy, from the error model
    p_c = R @ pts_T + t[:, None]
    r, valid = model.residuals_soa(p_c, meas_T, stereo, cam)
    assert (~valid).any() and (~stereo).any()
    wt = model.huber_weight((r * r).sum(axis=0), hk) * (use & valid) * weight
    Jp = ba_schur.pose_rows(p_c, model.jacobian_terms(p_c, valid, stereo, cam), np.sqrt(wt))
    rw = r * np.sqrt(wt)
    H_ref = sum(Jp[:, i] @ Jp[:, i].T for i in range(3))
    g_ref = sum(Jp[:, i] @ rw[i] for i in range(3))
    _assert_close(H, H_ref, "H")
    _assert_close(g, g_ref, "g")
    assert cost == pytest.approx(ba_schur.robust_cost(r, valid, hk, use, weight), rel=1e-12)
