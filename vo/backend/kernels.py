"""Compiled kernels (numba) of the default BA backend and of the motion-only refinement.

The window BA (``ba_schur.lm_window``) and the refinement of every frame's pose (``ba_schur.lm_pose``)
spend their time in the linearisation: per observation a projection, a 3x3 camera-frame Jacobian,
the landmark and pose Jacobians and their outer products, accumulated per landmark and per
keyframe. In numpy that is some hundred whole-array operations per iteration, each a pass over a
few thousand columns with its own temporary and Python call: 1.7 ms per iteration on a 4700
observation window, 0.25 ms on a 400 point pose. Here it is one loop over the observations, with
every quantity in registers.

The kernels compute exactly the error model of ``vo.backend.ba`` (``residuals_soa``,
``jacobian_terms``, ``huber_weight``, ``robust_cost_sq``) and the normal-equation blocks of
``ba_schur.linearize``; ``tests/test_ba_kernels.py`` checks them against those numpy
definitions (which stay the reference) to 1e-12 relative. Only the order of summation differs
(sequential here, pairwise or BLAS in numpy), so results agree to rounding, not bit for bit.

Compiled on first use and cached next to this file (``cache=True``; numba falls back to a
per-user cache directory when the package directory is read-only): the first run of a fresh
checkout spends a few seconds compiling, later processes load the cache. ``nogil`` lets another
thread run meanwhile. IEEE semantics are kept (no ``fastmath``): no contraction into fused
multiply-adds, so the same input gives the same bits on every x86-64 machine.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_JIT = {"cache": True, "nogil": True, "fastmath": False, "error_model": "numpy"}


@njit(**_JIT)
def _huber_rho(s, k):
    kk = k * k
    if s <= kk:
        return s
    return 2.0 * k * np.sqrt(s) - kk


@njit(**_JIT)
def _huber_weight(s, k):
    if s <= k * k:
        return 1.0
    return k / np.sqrt(s)


@njit(**_JIT)
def _observe(R, t, kf, X, Y, Z, m0, m1, m2, stereo, fx, fy, cx, cy, bl, min_depth):
    """Point (X, Y, Z) in keyframe ``kf``'s camera and its residual against (m0, m1, m2):
    (x, y, z, r0, r1, r2, valid); r2 is 0 for a mono observation, residuals 0 when not valid."""
    x = R[kf, 0, 0] * X + R[kf, 0, 1] * Y + R[kf, 0, 2] * Z + t[kf, 0]
    y = R[kf, 1, 0] * X + R[kf, 1, 1] * Y + R[kf, 1, 2] * Z + t[kf, 1]
    z = R[kf, 2, 0] * X + R[kf, 2, 1] * Y + R[kf, 2, 2] * Z + t[kf, 2]
    if not z >= min_depth:
        return x, y, z, 0.0, 0.0, 0.0, False
    iz = 1.0 / z
    u = fx * x * iz + cx
    r0 = u - m0
    r1 = fy * y * iz + cy - m1
    r2 = 0.0
    if stereo:
        r2 = u - fx * bl * iz - m2
    return x, y, z, r0, r1, r2, True


@njit(**_JIT)
def _pose_jacobian(x, y, z, stereo, fx, fy, bl, Jp):
    """Fill ``Jp`` (3, 6) with ``d r / d (rho, phi)`` of an observation at ``(x, y, z)`` in its camera
    (``z`` valid): ``J [I, -[p_c]_x]`` with the camera-frame rows ``(a, 0, c0)``, ``(0, d, c1)``,
    ``(a s, 0, c2)`` of ``ba.jacobian_terms``; its first three columns are ``J`` itself. A mono
    observation's third row is zero (as its residual), so every sum below runs over three rows:
    the zeros add exactly nothing, and the fixed trip counts let the compiler unroll the loops."""
    iz = 1.0 / z
    a = fx * iz
    d = fy * iz
    s = 1.0 if stereo else 0.0
    Jp[0, 0], Jp[0, 1], Jp[0, 2] = a, 0.0, -a * x * iz
    Jp[1, 0], Jp[1, 1], Jp[1, 2] = 0.0, d, -d * y * iz
    Jp[2, 0], Jp[2, 1], Jp[2, 2] = a * s, 0.0, -a * (x - bl) * iz * s
    for i in range(3):  # row q of J times -[p]_x is p x q
        q0, q1, q2 = Jp[i, 0], Jp[i, 1], Jp[i, 2]
        Jp[i, 3] = y * q2 - z * q1
        Jp[i, 4] = z * q0 - x * q2
        Jp[i, 5] = x * q1 - y * q0


@njit(**_JIT)
def _add_pose_block(Jp, r, w, H, g):
    """``H += w Jp^T Jp`` (upper triangle only) and ``g += w Jp^T r``."""
    for a_ in range(6):
        g[a_] += w * (Jp[0, a_] * r[0] + Jp[1, a_] * r[1] + Jp[2, a_] * r[2])
        for b_ in range(a_, 6):
            H[a_, b_] += w * (Jp[0, a_] * Jp[0, b_] + Jp[1, a_] * Jp[1, b_] + Jp[2, a_] * Jp[2, b_])


@njit(**_JIT)
def window_cost(R, t, pts, obs_kf, obs_pt, meas, stereo, offset_obs, obs_w, use, delta,
                fx, fy, cx, cy, bl, k, min_depth, penalty_rho):
    """``0.5 * sum w rho(|r|^2)`` over the observations ``use`` (``ba_schur.WindowProblem.cost``
    without the offset's prior): ``R`` (n_kf, 3, 3), ``t`` (n_kf, 3), ``pts`` (m, 3), ``meas``
    (3, o), ``obs_w`` (o,) weights; ``delta`` is added to the right-image residual of the
    ``offset_obs`` observations; an invalid observation costs ``penalty_rho``."""
    total = 0.0
    for o in range(obs_kf.shape[0]):
        if not use[o]:
            continue
        j = obs_pt[o]
        x, y, z, r0, r1, r2, valid = _observe(
            R, t, obs_kf[o], pts[j, 0], pts[j, 1], pts[j, 2], meas[0, o], meas[1, o], meas[2, o],
            stereo[o], fx, fy, cx, cy, bl, min_depth,
        )
        if valid:
            if offset_obs[o]:
                r2 += delta
            total += obs_w[o] * _huber_rho(r0 * r0 + r1 * r1 + r2 * r2, k)
        else:
            total += obs_w[o] * penalty_rho
    return 0.5 * total


@njit(**_JIT)
def window_normal_equations(R, t, pts, obs_kf, obs_pt, meas, stereo, offset_obs, obs_w, use, delta,
                            fx, fy, cx, cy, bl, k, min_depth, free_of_kf, n_free, offset_free):
    """The blocks of ``ba_schur.linearize`` in one pass over the observations.

    Returns ``Hpp`` (n_free, 6, 6), ``gp`` (n_free, 6), ``Hll`` (m, 9) (row-major 3x3 blocks) and
    ``gl`` (m, 3) per landmark, ``B`` (o, 6, 3) (``w J_pose^T J_point`` of each observation of a free
    keyframe, 0 otherwise), and the offset's sums ``Hdd`` (of ``w``), ``gd`` (of ``w r_2``), ``Hdp``
    (n_free, 6) and ``Wd`` (m, 3) over the stereo ``offset_obs`` observations (zeros unless
    ``offset_free``; the prior is the caller's). Weights are the IRLS ones (Huber) times ``obs_w``,
    0 outside ``use`` and for invalid observations. Empty landmark and pose blocks are made the
    identity, as numpy's. Everything an observation writes is contiguous (one row per landmark or
    observation), the layout that suits a scatter from a loop over observations.
    """
    m = pts.shape[0]
    n = obs_kf.shape[0]
    Hpp = np.zeros((n_free, 6, 6))
    gp = np.zeros((n_free, 6))
    Hll = np.zeros((m, 9))
    gl = np.zeros((m, 3))
    B = np.zeros((n, 6, 3))
    Hdp = np.zeros((n_free, 6))
    Wd = np.zeros((m, 3))
    Hdd = 0.0
    gd = 0.0
    Jl = np.empty((3, 3))
    Jp = np.empty((3, 6))
    r = np.empty(3)
    for o in range(n):
        if not use[o]:
            continue
        kf = obs_kf[o]
        j = obs_pt[o]
        x, y, z, r0, r1, r2, valid = _observe(
            R, t, kf, pts[j, 0], pts[j, 1], pts[j, 2], meas[0, o], meas[1, o], meas[2, o],
            stereo[o], fx, fy, cx, cy, bl, min_depth,
        )
        if not valid:
            continue
        on_offset = offset_obs[o]
        if on_offset:
            r2 += delta
        w = _huber_weight(r0 * r0 + r1 * r1 + r2 * r2, k) * obs_w[o]
        if w == 0.0:
            continue
        _pose_jacobian(x, y, z, stereo[o], fx, fy, bl, Jp)
        r[0], r[1], r[2] = r0, r1, r2
        for i in range(3):  # J_point = J R
            J0, J1, J2 = Jp[i, 0], Jp[i, 1], Jp[i, 2]
            for col in range(3):
                Jl[i, col] = J0 * R[kf, 0, col] + J1 * R[kf, 1, col] + J2 * R[kf, 2, col]
        for a_ in range(3):
            gl[j, a_] += w * (Jl[0, a_] * r[0] + Jl[1, a_] * r[1] + Jl[2, a_] * r[2])
            for b_ in range(3):
                h = Jl[0, a_] * Jl[0, b_] + Jl[1, a_] * Jl[1, b_] + Jl[2, a_] * Jl[2, b_]
                Hll[j, 3 * a_ + b_] += w * h
        f = free_of_kf[kf]
        if f >= 0:
            _add_pose_block(Jp, r, w, Hpp[f], gp[f])
            for a_ in range(6):
                for b_ in range(3):
                    h = Jp[0, a_] * Jl[0, b_] + Jp[1, a_] * Jl[1, b_] + Jp[2, a_] * Jl[2, b_]
                    B[o, a_, b_] = w * h
        if offset_free and on_offset and stereo[o]:
            Hdd += w
            gd += w * r2
            if f >= 0:
                for a_ in range(6):
                    Hdp[f, a_] += w * Jp[2, a_]
            for b_ in range(3):
                Wd[j, b_] += w * Jl[2, b_]
    for f in range(n_free):
        for a_ in range(6):
            for b_ in range(a_):
                Hpp[f, a_, b_] = Hpp[f, b_, a_]
        tr = 0.0
        for a_ in range(6):
            tr += Hpp[f, a_, a_]
        if not tr > 0.0:
            for a_ in range(6):
                for b_ in range(6):
                    Hpp[f, a_, b_] = 1.0 if a_ == b_ else 0.0
    for j in range(m):
        if Hll[j, 0] + Hll[j, 4] + Hll[j, 8] <= 0.0:
            for e in range(9):
                Hll[j, e] = 1.0 if e == 0 or e == 4 or e == 8 else 0.0
    return Hpp, gp, Hll, gl, B, Hdd, gd, Hdp, Wd


@njit(**_JIT)
def _observe_column(R3, t3, pts_T, meas_T, stereo, o, fx, fy, cx, cy, bl, min_depth):
    """:func:`_observe` of column ``o`` of ``pts_T`` / ``meas_T`` (3, n) in the one camera ``R3``, ``t3``."""
    return _observe(R3, t3, 0, pts_T[0, o], pts_T[1, o], pts_T[2, o], meas_T[0, o], meas_T[1, o],
                    meas_T[2, o], stereo[o], fx, fy, cx, cy, bl, min_depth)


@njit(**_JIT)
def pose_cost(R, t, pts_T, meas_T, stereo, use, weight, fx, fy, cx, cy, bl, k, min_depth, penalty_rho):
    """The robust cost of one pose (``R`` (3, 3), ``t`` (3,)) against fixed points ``pts_T`` (3, n)
    on the observations ``use``, weights ``weight`` (n,): ``ba_schur.lm_pose``'s cost."""
    R3 = R.reshape(1, 3, 3)
    t3 = t.reshape(1, 3)
    total = 0.0
    for o in range(pts_T.shape[1]):
        if not use[o]:
            continue
        x, y, z, r0, r1, r2, valid = _observe_column(R3, t3, pts_T, meas_T, stereo, o, fx, fy, cx, cy, bl,
                                                     min_depth)
        if valid:
            total += weight[o] * _huber_rho(r0 * r0 + r1 * r1 + r2 * r2, k)
        else:
            total += weight[o] * penalty_rho
    return 0.5 * total


@njit(**_JIT)
def pose_normal_equations(R, t, pts_T, meas_T, stereo, use, weight, fx, fy, cx, cy, bl, k, min_depth):
    """``H`` (6, 6) and ``g`` (6,) of one pose's Gauss-Newton system (IRLS Huber weights times
    ``weight``, observations ``use``), as ``ba_schur.lm_pose`` forms them."""
    R3 = R.reshape(1, 3, 3)
    t3 = t.reshape(1, 3)
    H = np.zeros((6, 6))
    g = np.zeros(6)
    Jp = np.empty((3, 6))
    r = np.empty(3)
    for o in range(pts_T.shape[1]):
        if not use[o]:
            continue
        x, y, z, r0, r1, r2, valid = _observe_column(R3, t3, pts_T, meas_T, stereo, o, fx, fy, cx, cy, bl,
                                                     min_depth)
        if not valid:
            continue
        w = _huber_weight(r0 * r0 + r1 * r1 + r2 * r2, k) * weight[o]
        if w == 0.0:
            continue
        _pose_jacobian(x, y, z, stereo[o], fx, fy, bl, Jp)
        r[0], r[1], r[2] = r0, r1, r2
        _add_pose_block(Jp, r, w, H, g)
    for a_ in range(6):
        for b_ in range(a_):
            H[a_, b_] = H[b_, a_]
    return H, g


@njit(**_JIT)
def schur_rows(B, Ui, obs_pt, obs_free, Vm):
    """``V_o = B_o U_j^-1`` of every observation of a free keyframe, summed into ``Vm`` (6 n_free, 3 m)
    at row ``6 f + a`` (``f = obs_free[o]``, -1 for a fixed keyframe: skipped) and column ``c m + j``
    (``j = obs_pt[o]``): ``ba_schur.reduced_system``'s ``V``. ``B`` (o, 6, 3),
    ``Ui`` (6, m) the rows i00, i01, i02, i11, i12, i22 of each ``U_j^-1``. Only the entries that
    observations touch are written (zeroed first, so observations sharing a keyframe and a landmark
    add up); the rest of ``Vm`` is left as it is."""
    m = Ui.shape[1]
    for o in range(obs_pt.shape[0]):
        f = obs_free[o]
        if f < 0:
            continue
        j = obs_pt[o]
        for a in range(6):
            row = 6 * f + a
            Vm[row, j] = 0.0
            Vm[row, m + j] = 0.0
            Vm[row, 2 * m + j] = 0.0
    for o in range(obs_pt.shape[0]):
        f = obs_free[o]
        if f < 0:
            continue
        j = obs_pt[o]
        u0, u1, u2, u3, u4, u5 = Ui[0, j], Ui[1, j], Ui[2, j], Ui[3, j], Ui[4, j], Ui[5, j]
        for a in range(6):
            row = 6 * f + a
            b0, b1, b2 = B[o, a, 0], B[o, a, 1], B[o, a, 2]
            Vm[row, j] += b0 * u0
            Vm[row, m + j] += b0 * u1 + b1 * u3
            Vm[row, 2 * m + j] += b0 * u2 + b1 * u4 + b2 * u5


@njit(**_JIT)
def lm_verdict(cost, cost_new, pred, lam, nu):
    """Judge one Levenberg-Marquardt step with Nielsen's damping update: ``(accepted, rel, lam,
    nu)``. The step is accepted when its gain ratio (the actual decrease of the cost over ``pred``,
    the decrease its damped quadratic model predicted; -1 when that predicted none) is positive;
    then ``rel`` is the cost's relative decrease, the damping shrinks by ``max(1/3, 1 - (2 gain -
    1)^3)`` and ``nu`` resets to 2. A rejected step multiplies the damping by ``nu`` and doubles
    ``nu`` (``rel`` 0). The one rule of every LM loop here (``lm_pose``, ``lm_window`` and
    ``ba_schur.lm_window_reference``)."""
    gain = (cost - cost_new) / pred if pred > 0 else -1.0
    if gain > 0:
        shrink = max(1.0 / 3.0, 1.0 - (2.0 * gain - 1.0) ** 3)
        return True, (cost - cost_new) / max(cost, 1e-300), lam * shrink, 2.0
    return False, 0.0, lam * nu, nu * 2.0


@njit(**_JIT)
def _cholesky_solve(A, b):
    """``(x, ok)``: the solution of ``A x = b`` for a symmetric positive definite ``A`` (n, n) by
    Cholesky (``A`` is left as it is); ``ok`` False when ``A`` is not positive definite (a pivot
    not above 0 or not finite). The damped LM systems here are positive definite; where one is not,
    the step is rejected and the damping raised. A hand-written solver rather than
    ``np.linalg.solve``, whose LAPACK binding took numba some 10 s to compile."""
    n = A.shape[0]
    L = np.zeros((n, n))
    x = np.zeros(n)
    for j in range(n):
        s = A[j, j]
        for q in range(j):
            s -= L[j, q] * L[j, q]
        if not (s > 0.0 and s < np.inf):
            return x, False
        L[j, j] = np.sqrt(s)
        for i in range(j + 1, n):
            s = A[i, j]
            for q in range(j):
                s -= L[i, q] * L[j, q]
            L[i, j] = s / L[j, j]
    for i in range(n):  # L y = b
        s = b[i]
        for q in range(i):
            s -= L[i, q] * x[q]
        x[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):  # L^T x = y
        s = x[i]
        for q in range(i + 1, n):
            s -= L[q, i] * x[q]
        x[i] = s / L[i, i]
    return x, True


@njit(**_JIT)
def _apply_increment(R, t, d):
    """``T_c_w <- Exp(d) T_c_w`` for one pose, ``d = (rho, phi)``: ``ba._apply_pose_increment``
    (Rodrigues' formula as ``ba.so3_exp_batch``, with its series below 1e-6 rad). Written out
    (no ``@``): numba compiles a BLAS binding per matrix product, a second each."""
    p0, p1, p2 = d[3], d[4], d[5]
    theta2 = p0 * p0 + p1 * p1 + p2 * p2
    theta = np.sqrt(theta2)
    if theta < 1e-6:
        a = 1.0 - theta2 / 6.0
        b = 0.5 - theta2 / 24.0
    else:
        a = np.sin(theta) / theta
        b = (1.0 - np.cos(theta)) / (theta * theta)
    K = np.zeros((3, 3))
    K[0, 1], K[0, 2], K[1, 2] = -p2, p1, -p0
    K[1, 0], K[2, 0], K[2, 1] = p2, -p1, p0
    dR = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            kk = K[i, 0] * K[0, j] + K[i, 1] * K[1, j] + K[i, 2] * K[2, j]
            dR[i, j] = (1.0 if i == j else 0.0) + a * K[i, j] + b * kk
    R_new = np.empty((3, 3))
    t_new = np.empty(3)
    for i in range(3):
        for j in range(3):
            R_new[i, j] = dR[i, 0] * R[0, j] + dR[i, 1] * R[1, j] + dR[i, 2] * R[2, j]
        t_new[i] = dR[i, 0] * t[0] + dR[i, 1] * t[1] + dR[i, 2] * t[2] + d[i]
    return R_new, t_new


@njit(**_JIT)
def _dot(a, b):
    s = 0.0
    for i in range(a.shape[0]):
        s += a[i] * b[i]
    return s


@njit(**_JIT)
def _matvec(A, x):
    """``A @ x`` for a C-contiguous (n, p) ``A``."""
    out = np.zeros(A.shape[0])
    for i in range(A.shape[0]):
        s = 0.0
        for j in range(A.shape[1]):
            s += A[i, j] * x[j]
        out[i] = s
    return out


@njit(**_JIT)
def _abs_max(x):
    """Largest absolute entry of ``x`` (0 when empty)."""
    best = 0.0
    for v in x.ravel():
        best = max(best, abs(v))
    return best


@njit(**_JIT)
def _finite(x):
    """Every entry of the 1-D or 2-D array ``x`` is finite."""
    for v in x.ravel():
        if not np.isfinite(v):
            return False
    return True


@njit(**_JIT)
def lm_pose(R, t, pts_T, meas_T, stereo, use, weight, fx, fy, cx, cy, bl, k, min_depth, penalty_rho,
            max_iters, lam, function_tolerance):
    """Levenberg-Marquardt on one pose against fixed points (``ba_schur.lm_pose``, which documents
    the arguments): Nielsen's damping on ``H + lam diag(H)`` (diagonal clipped to [1e-6, 1e32]),
    a step accepted when it lowers the cost, stopping when an accepted step lowers it by less than
    ``function_tolerance`` (relative), when the gradient vanishes, when the damping passes 1e16 or
    after ``max_iters`` iterations (accepted and rejected steps). Returns R, t, iterations, damping,
    converged."""
    iters = 0
    nu = 2.0
    data = (pts_T, meas_T, stereo, use, weight, fx, fy, cx, cy, bl, k, min_depth)
    cost = pose_cost(R, t, *data, penalty_rho)
    while iters < max_iters:
        H, g = pose_normal_equations(R, t, *data)
        gmax = 0.0
        for i in range(6):
            gmax = max(gmax, abs(g[i]))
        if gmax < 1e-12:
            return R, t, iters, lam, True
        D = np.empty(6)
        for i in range(6):
            D[i] = min(max(H[i, i], 1e-6), 1e32)
        while iters < max_iters:
            iters += 1
            A = H.copy()
            for i in range(6):
                A[i, i] += lam * D[i]
            d, solved = _cholesky_solve(A, g)
            d = -d
            if not (solved and _finite(d)):
                lam *= nu
                nu *= 2.0
                continue
            R_new, t_new = _apply_increment(R, t, d)
            cost_new = pose_cost(R_new, t_new, *data, penalty_rho)
            gd_ = 0.0
            dq = 0.0
            for i in range(6):
                gd_ += g[i] * d[i]
                dq += D[i] * d[i] * d[i]
            accepted, rel, lam, nu = lm_verdict(cost, cost_new, 0.5 * (-gd_ + lam * dq), lam, nu)
            if accepted:
                R, t, cost = R_new, t_new, cost_new
                if rel < function_tolerance:
                    return R, t, iters, lam, True
                break
            if lam > 1e16:
                return R, t, iters, lam, True
    return R, t, iters, lam, False


@njit(**_JIT)
def _upper_cholesky_inverse(H, j, out):
    """``ba_schur.upper_cholesky_inverse_soa`` of landmark ``j``'s block ``H[j]`` (row-major 3x3):
    ``out[j]`` = (i00, i01, i02, i11, i12, i22) of ``U^-1``, ``H = U^T U``; NaN when not positive
    definite."""
    u00 = np.sqrt(H[j, 0])
    u01 = H[j, 1] / u00
    u02 = H[j, 2] / u00
    u11 = np.sqrt(H[j, 4] - u01 * u01)
    u12 = (H[j, 5] - u01 * u02) / u11
    u22 = np.sqrt(H[j, 8] - u02 * u02 - u12 * u12)
    i00 = 1.0 / u00
    i11 = 1.0 / u11
    i22 = 1.0 / u22
    out[j, 0] = i00
    out[j, 3] = i11
    out[j, 5] = i22
    out[j, 1] = -u01 * i00 * i11
    out[j, 4] = -u12 * i11 * i22
    out[j, 2] = (u01 * u12 - u02 * u11) * i00 * i11 * i22


@njit(**_JIT)
def lm_window(R, t, pts, obs_kf, obs_pt, meas, stereo, offset_obs, obs_w, use, delta,
              fx, fy, cx, cy, bl, k, min_depth, penalty_rho, free_of_kf, obs_free, n_free, offset_free,
              offset_info, Vm, max_iters, lam, function_tolerance):
    """``ba_schur.lm_window`` compiled whole (``ba_schur.lm_window_reference`` is the same loop in
    Python): Levenberg-Marquardt on the window with the landmarks eliminated, ``Vm`` the problem's
    dense ``V`` buffer (6 n_free, 3 m). The reduced system is solved by Cholesky; one that is not
    positive definite (the reference falls back to least squares) rejects the step and raises the
    damping. Returns R, t, pts, delta, iterations, damping, converged."""
    m = pts.shape[0]
    nf = n_free
    n_sys = 6 * nf + (1 if offset_free else 0)
    iters = 0
    nu = 2.0
    cost = window_cost(R, t, pts, obs_kf, obs_pt, meas, stereo, offset_obs, obs_w, use, delta,
                       fx, fy, cx, cy, bl, k, min_depth, penalty_rho) + 0.5 * offset_info * delta * delta
    Ui = np.empty((m, 6))
    z = np.empty(3 * m)  # column c m + j, as Vm's
    y = np.empty(3 * m)
    dl = np.empty((m, 3))
    while iters < max_iters:
        Hpp, gp, Hll, gl, B, Hdd, gd, Hdp, Wd = window_normal_equations(
            R, t, pts, obs_kf, obs_pt, meas, stereo, offset_obs, obs_w, use, delta,
            fx, fy, cx, cy, bl, k, min_depth, free_of_kf, nf, offset_free,
        )
        if offset_free:
            Hdd += offset_info
            gd += offset_info * delta
        else:
            gd = 0.0
        if max(_abs_max(gl), _abs_max(gp), abs(gd)) < 1e-12:
            return R, t, pts, delta, iters, lam, True
        dpp = np.empty((nf, 6))
        for f in range(nf):
            for a in range(6):
                dpp[f, a] = min(max(Hpp[f, a, a], 1e-6), 1e32)
        dll = np.empty((m, 3))
        for j in range(m):
            for c in range(3):
                dll[j, c] = min(max(Hll[j, 4 * c], 1e-6), 1e32)
        ddd = min(max(Hdd, 1e-6), 1e32) if offset_free else 0.0
        while iters < max_iters:
            iters += 1
            Hd = Hll.copy()
            for j in range(m):
                for c in range(3):
                    Hd[j, 4 * c] += lam * dll[j, c]
                _upper_cholesky_inverse(Hd, j, Ui)
                # z_j = U_j^-T gl_j
                z[j] = Ui[j, 0] * gl[j, 0]
                z[m + j] = Ui[j, 1] * gl[j, 0] + Ui[j, 3] * gl[j, 1]
                z[2 * m + j] = Ui[j, 2] * gl[j, 0] + Ui[j, 4] * gl[j, 1] + Ui[j, 5] * gl[j, 2]
            S = np.zeros((n_sys, n_sys))
            b = np.zeros(n_sys)
            UiT = np.ascontiguousarray(Ui.T)
            if nf:
                schur_rows(B, UiT, obs_pt, obs_free, Vm)
                VVt = Vm @ Vm.T  # the one BLAS product: 6 n_free x 3 m x 6 n_free
                Vz = _matvec(Vm, z)
                for r_ in range(6 * nf):
                    for c_ in range(6 * nf):
                        S[r_, c_] = -VVt[r_, c_]
                    b[r_] = gp[r_ // 6, r_ % 6] - Vz[r_]
                for f in range(nf):
                    for a in range(6):
                        for c in range(6):
                            S[6 * f + a, 6 * f + c] += Hpp[f, a, c]
                        S[6 * f + a, 6 * f + a] += lam * dpp[f, a]
            Vd = np.zeros(3 * m)
            if offset_free:
                for j in range(m):  # the row vector W_d,j U_j^-1 of every landmark
                    w0, w1, w2 = Wd[j, 0], Wd[j, 1], Wd[j, 2]
                    Vd[j] = w0 * Ui[j, 0]
                    Vd[m + j] = w0 * Ui[j, 1] + w1 * Ui[j, 3]
                    Vd[2 * m + j] = w0 * Ui[j, 2] + w1 * Ui[j, 4] + w2 * Ui[j, 5]
                S[n_sys - 1, n_sys - 1] = Hdd + lam * ddd - _dot(Vd, Vd)
                b[n_sys - 1] = gd - _dot(Vd, z)
                if nf:
                    VmVd = _matvec(Vm, Vd)
                    for r_ in range(6 * nf):
                        S[n_sys - 1, r_] = Hdp[r_ // 6, r_ % 6] - VmVd[r_]
                        S[r_, n_sys - 1] = S[n_sys - 1, r_]
            dx, solved = _cholesky_solve(S, b)
            dx = -dx
            if not solved:  # not positive definite: too little damping
                lam *= nu
                nu *= 2.0
                continue
            dd = dx[n_sys - 1] if offset_free else 0.0
            for i in range(3 * m):
                y[i] = z[i]
            if nf:
                for r_ in range(6 * nf):  # y += Vm^T dp
                    dr = dx[r_]
                    for c_ in range(3 * m):
                        y[c_] += Vm[r_, c_] * dr
            if offset_free:
                y += Vd * dd
            finite = _finite(dx)
            for j in range(m):  # dl_j = -U_j^-1 y_j
                y0, y1, y2 = y[j], y[m + j], y[2 * m + j]
                dl[j, 0] = -(Ui[j, 0] * y0 + Ui[j, 1] * y1 + Ui[j, 2] * y2)
                dl[j, 1] = -(Ui[j, 3] * y1 + Ui[j, 4] * y2)
                dl[j, 2] = -(Ui[j, 5] * y2)
            if not (finite and _finite(dl)):
                lam *= nu
                nu *= 2.0
                continue
            R_new = R.copy()
            t_new = t.copy()
            for kf in range(R.shape[0]):
                f = free_of_kf[kf]
                if f >= 0:
                    R_new[kf], t_new[kf] = _apply_increment(R[kf], t[kf], dx[6 * f : 6 * f + 6])
            pts_new = pts + dl
            delta_new = delta + dd
            cost_new = window_cost(R_new, t_new, pts_new, obs_kf, obs_pt, meas, stereo, offset_obs, obs_w,
                                   use, delta_new, fx, fy, cx, cy, bl, k, min_depth, penalty_rho)
            cost_new += 0.5 * offset_info * delta_new * delta_new
            # decrease predicted by the damped quadratic model: 0.5 (-g.d + lam d^T D d)
            gdp = 0.0
            dq = 0.0
            for f in range(nf):
                for a in range(6):
                    d_ = dx[6 * f + a]
                    gdp += gp[f, a] * d_
                    dq += dpp[f, a] * d_ * d_
            for j in range(m):
                for c in range(3):
                    gdp += gl[j, c] * dl[j, c]
                    dq += dll[j, c] * dl[j, c] * dl[j, c]
            pred = 0.5 * (-gdp - gd * dd + lam * (dq + ddd * dd * dd))
            accepted, rel, lam, nu = lm_verdict(cost, cost_new, pred, lam, nu)
            if accepted:
                R, t, pts, delta, cost = R_new, t_new, pts_new, delta_new, cost_new
                if rel < function_tolerance:
                    return R, t, pts, delta, iters, lam, True
                break
            if lam > 1e16:
                return R, t, pts, delta, iters, lam, True
    return R, t, pts, delta, iters, lam, False
