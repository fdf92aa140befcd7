"""BA backend on gtsam 4.3 (GenericStereoFactor3D / GenericProjectionFactorCal3_S2, Huber noise,
LevenbergMarquardtOptimizer).

Kept selectable (``bundle_adjust(..., backend="gtsam")``) for the measurements in docs/optimiser.md.
gtsam's ``Pose3`` of a camera is ``T_w_c`` and its camera axes are OpenCV's, so no convention change.
Its Huber kernel acts on the whitened residual norm of a factor, as the default backend's does.
Fixed keyframes are ``NonlinearEqualityPose3`` constraints; landmarks without an observation in the
round are left out of the graph and returned unchanged.
"""

from __future__ import annotations

import numpy as np

from vo.geometry import inv_T


def solve_gtsam(R_cw, t_cw, pts, fixed, obs_kf, obs_pt, meas, stereo, cam, huber_px, use, max_iters):
    """One round of LM in gtsam on observations ``use``; returns (R_cw, t_cw, pts, iterations)."""
    import gtsam

    X = lambda k: gtsam.symbol("x", int(k))  # noqa: E731
    L = lambda j: gtsam.symbol("l", int(j))  # noqa: E731
    K_st = gtsam.Cal3_S2Stereo(cam.fx, cam.fy, 0.0, cam.cx, cam.cy, cam.baseline_m)
    K_mono = gtsam.Cal3_S2(cam.fx, cam.fy, 0.0, cam.cx, cam.cy)
    huber = gtsam.noiseModel.mEstimator.Huber.Create(huber_px)
    noise3 = gtsam.noiseModel.Robust.Create(huber, gtsam.noiseModel.Isotropic.Sigma(3, 1.0))
    noise2 = gtsam.noiseModel.Robust.Create(huber, gtsam.noiseModel.Isotropic.Sigma(2, 1.0))

    T_c_w = np.tile(np.eye(4), (len(R_cw), 1, 1))
    T_c_w[:, :3, :3], T_c_w[:, :3, 3] = R_cw, t_cw
    T_w_c = inv_T(T_c_w)
    graph = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    sel = np.flatnonzero(use)
    kfs = np.unique(obs_kf[sel])
    for k in kfs:
        pose = gtsam.Pose3(T_w_c[k])
        values.insert(X(k), pose)
        if fixed[k]:
            graph.add(gtsam.NonlinearEqualityPose3(X(k), pose))
    landmarks = np.unique(obs_pt[sel])
    for j in landmarks:
        values.insert(L(j), np.asarray(pts[j], dtype=float))
    for o in sel:
        k, j = obs_kf[o], obs_pt[o]
        if stereo[o]:
            graph.add(
                gtsam.GenericStereoFactor3D(
                    gtsam.StereoPoint2(meas[o, 0], meas[o, 2], meas[o, 1]),
                    noise3,
                    X(k),
                    L(j),
                    K_st,
                    False,
                    False,
                )
            )
        else:
            graph.add(
                gtsam.GenericProjectionFactorCal3_S2(meas[o, :2], noise2, X(k), L(j), K_mono, False, False)
            )
    if not fixed[kfs].any():
        # the gauge is held by a fixed keyframe that has no observation in this round
        anchor = kfs[0]
        graph.add(gtsam.NonlinearEqualityPose3(X(anchor), gtsam.Pose3(T_w_c[anchor])))
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(max(1, max_iters))
    params.setRelativeErrorTol(1e-6)
    params.setlambdaInitial(1e-4)
    # measured on a 7 keyframe / 1000 landmark window, 5 iterations: 87 ms against 150 ms with the
    # default MULTIFRONTAL_CHOLESKY and 208 ms with METIS ordering
    params.setLinearSolverType("SEQUENTIAL_CHOLESKY")
    optimizer = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
    result = optimizer.optimize()
    R_out, t_out, P = R_cw.copy(), t_cw.copy(), pts.copy()
    for k in kfs:
        if not fixed[k]:
            T = inv_T(result.atPose3(X(k)).matrix())
            R_out[k], t_out[k] = T[:3, :3], T[:3, 3]
    for j in landmarks:
        P[j] = result.atPoint3(L(j))
    return R_out, t_out, P, int(optimizer.iterations())
