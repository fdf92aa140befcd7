"""The default BA backend: Levenberg-Marquardt with the landmarks eliminated (Schur complement).

The linearisation (residuals, Jacobians and the normal-equation blocks, one pass over the
observations), the cost and the rows of ``V`` below are compiled kernels (``vo.backend.kernels``,
numba): 0.40 instead of 1.74 ms per linearisation of a 4700 observation window (indoor_handheld,
line profile), the per-iteration cost 4x lower; so is the whole LM loop (``kernels.lm_window``:
``V V^T`` one BLAS product, the reduced system solved by Cholesky). :func:`linearize_reference`,
``WindowProblem.cost_reference`` and :func:`lm_window_reference` are the same in numpy, column-wise
(structure of arrays: one column per observation, observations sorted by keyframe so that a
keyframe's are one contiguous slice), kept as the kernels' reference in the tests;
:func:`reduced_system` also serves :func:`offset_newton`.

With the projection Jacobian rows ``(a, 0, c0)``, ``(0, d, c1)``, ``s (a, 0, c2)``
(:func:`vo.backend.ba.jacobian_terms`), the IRLS weight ``w``, ``M = w J^T J`` (camera frame) and
``G = [I, -[p_c]_x]`` (the left pose increment ``(rho, phi)`` of ``T_c_w``):

* landmark block ``Hll_o = R^T M R``: ``vec(Hll_o) = kron(R, R)^T vec(M)``, one 9x9 GEMM per keyframe;
* landmark gradient ``gl_o = R^T w J^T r``;
* pose block: ``Hpp_k = sum_o (sqrt(w) J G)^T (sqrt(w) J G)``, three (6 x n_k) GEMMs per keyframe;
* pose-landmark block ``B_o = G^T M R = [M R; [p_c]_x M R]``.

The reduced system ``S = Hpp - W Hll^-1 W^T`` is dense ``(6 n_free)^2``. With ``Hll_j = U_j^T U_j``
(3x3 Cholesky, closed form on columns) it is ``S = Hpp - V V^T`` for ``V = W U^-1``, which is
formed per observation (``B_o U_j^-1``) in a dense ``6 n_free x 3 m`` buffer whose non-zero
positions are fixed for the problem, so it is written in place and never re-zeroed; ``V V^T`` is
one BLAS product.
Damping: ``H + lambda diag(H)`` (diagonal clipped to [1e-6, 1e32], as Ceres), Nielsen's update.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vo.backend import ba as model
from vo.backend import kernels


def kernel_args(cam, huber_px: float) -> tuple:
    """The error model's scalars as the kernels take them: ``fx, fy, cx, cy, baseline, k, min_depth``."""
    return cam.fx, cam.fy, cam.cx, cam.cy, cam.baseline_m, float(huber_px), model.MIN_DEPTH_M


def penalty_rho(huber_px: float) -> float:
    """The robust cost an invalid (behind-camera) observation is charged, ``rho(BEHIND_PENALTY_PX^2)``."""
    return float(model.huber_rho(model.BEHIND_PENALTY_PX**2, float(huber_px)))


class WindowProblem:
    """The fixed structure of one BA problem (observations sorted by keyframe).

    ``offset_sigma_px``: None holds the rig's disparity offset fixed (``meas`` already corrected by
    it); a positive number makes its correction ``delta`` (px, added to every right-image residual,
    0 at the start) one more unknown, with the Gaussian prior ``N(0, offset_sigma_px^2)`` in the
    units of the reprojection residuals (module docstring of ``vo.backend.ba``).
    """

    def __init__(
        self, n_kf, fixed, n_pt, obs_kf, obs_pt, meas, stereo, cam, huber_px, offset_sigma_px=None,
        offset_obs=None, obs_weight=None,
    ):
        self.offset_free = offset_sigma_px is not None
        self.offset_info = 0.0 if offset_sigma_px is None else 1.0 / float(offset_sigma_px) ** 2
        order = np.argsort(obs_kf, kind="stable")
        # the stereo observations the estimated offset's correction enters (all stereo ones by default)
        self.offset_obs = stereo[order] if offset_obs is None else (stereo & offset_obs)[order]
        self.order = order
        self.cam = cam
        self.k = huber_px
        self.obs_kf = obs_kf[order]
        self.obs_pt = obs_pt[order]
        self.meas = np.ascontiguousarray(meas[order].T)  # (3, o)
        self.stereo = stereo[order]
        # each observation's weight (None: all 1), multiplying its robust cost and IRLS weight
        self.obs_w = None if obs_weight is None else np.asarray(obs_weight, float)[order]
        self.n_kf, self.n_pt = n_kf, n_pt
        n_obs = len(order)
        self.n_obs = n_obs
        bounds = np.searchsorted(self.obs_kf, np.arange(n_kf + 1))
        self.slices = [slice(int(bounds[i]), int(bounds[i + 1])) for i in range(n_kf)]
        self.free = np.flatnonzero(~fixed)
        nf = self.n_free = len(self.free)
        free_of_kf = np.full(n_kf, -1, dtype=np.intp)
        free_of_kf[self.free] = np.arange(nf)
        fo = free_of_kf[self.obs_kf]
        m = n_pt
        # the dense V = W U^-1 (6 n_free, 3 m): observation o of free keyframe f and landmark j writes
        # rows 6 f .. 6 f + 5 of columns j, m + j, 2 m + j, always the same entries for this problem,
        # so the buffer is allocated once and never re-zeroed (kernels.schur_rows)
        self.Vm = np.zeros((6 * nf, 3 * m))
        self.free_of_kf = free_of_kf
        self.obs_free = np.ascontiguousarray(fo, dtype=np.intp)
        # the compiled kernels' inputs: contiguous, weights always given, the camera as scalars
        self.obs_kf = np.ascontiguousarray(self.obs_kf, dtype=np.intp)
        self.obs_pt = np.ascontiguousarray(self.obs_pt, dtype=np.intp)
        self.stereo = np.ascontiguousarray(self.stereo, dtype=bool)
        self.offset_obs = np.ascontiguousarray(self.offset_obs, dtype=bool)
        self.weight = np.ones(n_obs) if self.obs_w is None else np.ascontiguousarray(self.obs_w)
        self.kernel_args = kernel_args(cam, huber_px)
        self.penalty_rho = penalty_rho(huber_px)

    def transform(self, R_cw, t_cw, pts):
        """Landmarks in their observing camera, (3, o)."""
        pts_o = pts[self.obs_pt]  # (o, 3), one contiguous gather
        p_c = np.empty((3, self.n_obs))
        for k, sl in enumerate(self.slices):
            if sl.stop > sl.start:
                p_c[:, sl] = R_cw[k] @ pts_o[sl].T + t_cw[k][:, None]
        return p_c

    def residuals(self, R_cw, t_cw, pts, delta=0.0):
        p_c = self.transform(R_cw, t_cw, pts)
        r, valid = model.residuals_soa(p_c, self.meas, self.stereo, self.cam)
        if delta:
            r[2] += delta * (self.offset_obs & valid)
        return r, valid, p_c

    def prior_cost(self, delta):
        """0.5 (delta / sigma)^2: the disparity offset's prior (0 when it is held fixed)."""
        return 0.5 * self.offset_info * delta * delta

    def cost(self, R_cw, t_cw, pts, use, delta=0.0) -> float:
        """The robust cost on ``use`` plus the offset's prior (compiled: ``kernels.window_cost``)."""
        c = kernels.window_cost(
            np.ascontiguousarray(R_cw), np.ascontiguousarray(t_cw), np.ascontiguousarray(pts),
            self.obs_kf, self.obs_pt, self.meas, self.stereo, self.offset_obs, self.weight,
            np.ascontiguousarray(use, bool), float(delta), *self.kernel_args, self.penalty_rho,
        )
        return c + self.prior_cost(delta)

    def cost_reference(self, R_cw, t_cw, pts, use, delta=0.0) -> float:
        """:meth:`cost` in numpy, from the error model of ``vo.backend.ba`` (the kernels' reference)."""
        r, valid, _ = self.residuals(R_cw, t_cw, pts, delta)
        return robust_cost(r, valid, self.k, use, self.obs_w) + self.prior_cost(delta)

def robust_cost(r, valid, k, use, weight=None):
    """0.5 * sum of w Huber(|r|^2) over the observations ``use`` (weights ``weight``, None: 1);
    ``r`` is (3, o)."""
    return model.robust_cost_sq((r * r).sum(axis=0), valid, k, use, weight)


def pose_rows(p_c, terms, sw):
    """``sqrt(w) J G`` as (6, 3, o): column c of the pose Jacobian, residual row i, observation o."""
    a, d, c0, c1, c2, s = terms
    px, py, pz = p_c
    Jp = np.zeros((6, 3, p_c.shape[1]))
    a_w, c0_w = sw * a, sw * c0
    Jp[0, 0], Jp[2, 0] = a_w, c0_w
    Jp[3, 0], Jp[4, 0], Jp[5, 0] = py * c0_w, pz * a_w - px * c0_w, -py * a_w
    d_w, c1_w = sw * d, sw * c1
    Jp[1, 1], Jp[2, 1] = d_w, c1_w
    Jp[3, 1], Jp[4, 1], Jp[5, 1] = py * c1_w - pz * d_w, -px * c1_w, px * d_w
    a2_w, c2_w = a_w * s, sw * c2
    Jp[0, 2], Jp[2, 2] = a2_w, c2_w
    Jp[3, 2], Jp[4, 2], Jp[5, 2] = py * c2_w, pz * a2_w - px * c2_w, -py * a2_w
    return Jp


@dataclass(frozen=True)
class OffsetBlocks:
    """The disparity offset's rows of the normal equations: ``Hdd`` and ``gd`` (scalars, prior
    included), ``Hdp`` (n_free, 6) against the free poses and ``Wd`` (3, m) against the landmarks
    (summed over each landmark's observations)."""

    Hdd: float
    gd: float
    Hdp: np.ndarray
    Wd: np.ndarray


def linearize(prob: WindowProblem, R_cw, t_cw, pts, use, delta=0.0):
    """Normal-equation blocks at the current state, by the compiled kernel
    (``kernels.window_normal_equations``); :func:`linearize_reference` is the same in numpy.

    Returns ``Hpp`` (n_free, 6, 6), ``gp`` (n_free, 6), ``Hll`` (9, m) and ``gl`` (3, m) as columns,
    ``B`` (o, 6, 3), the pose-landmark block of every observation (0 for fixed keyframes), and
    the disparity offset's ``OffsetBlocks`` (None when it is held fixed).
    """
    Hpp, gp, Hll, gl, B, Hdd, gd, Hdp, Wd = kernels.window_normal_equations(
        np.ascontiguousarray(R_cw), np.ascontiguousarray(t_cw), np.ascontiguousarray(pts), prob.obs_kf,
        prob.obs_pt, prob.meas, prob.stereo, prob.offset_obs, prob.weight, np.ascontiguousarray(use, bool),
        float(delta), *prob.kernel_args, prob.free_of_kf, prob.n_free, prob.offset_free,
    )
    off = None
    if prob.offset_free:
        off = OffsetBlocks(Hdd=Hdd + prob.offset_info, gd=gd + prob.offset_info * delta, Hdp=Hdp,
                           Wd=np.ascontiguousarray(Wd.T))
    return Hpp, gp, np.ascontiguousarray(Hll.T), np.ascontiguousarray(gl.T), B, off


def linearize_reference(prob: WindowProblem, R_cw, t_cw, pts, use, delta=0.0):
    """Normal-equation blocks at the current state, in numpy (the reference of :func:`linearize`).

    Returns ``Hpp`` (n_free, 6, 6), ``gp`` (n_free, 6), ``Hll`` (9, m) and ``gl`` (3, m) as columns,
    ``B`` (o, 6, 3), the pose-landmark block of every observation (unused for fixed keyframes), and
    the disparity offset's ``OffsetBlocks`` (None when it is held fixed). The offset enters every
    stereo observation's right-image residual with derivative 1, so its blocks are the sums of
    ``w s`` (``Hdd``), ``w s r_2`` (``gd``) and ``w s`` times row 2 of the pose and landmark Jacobians.
    """
    r, valid, p_c = prob.residuals(R_cw, t_cw, pts, delta)
    w = model.huber_weight((r * r).sum(axis=0), prob.k) * (use & valid)
    if prob.obs_w is not None:
        w = w * prob.obs_w
    terms = model.jacobian_terms(p_c, valid, prob.stereo, prob.cam)
    a, d, c0, c1, c2, s = terms
    n = len(w)
    M = np.zeros((3, 3, n))
    M[0, 0] = w * a * a * (1.0 + s)
    M[0, 2] = M[2, 0] = w * a * (c0 + c2)
    M[1, 1] = w * d * d
    M[1, 2] = M[2, 1] = w * d * c1
    M[2, 2] = w * (c0 * c0 + c1 * c1 + c2 * c2)
    gc = np.empty((3, n))
    gc[0] = w * a * (r[0] + r[2])
    gc[1] = w * d * r[1]
    gc[2] = w * (c0 * r[0] + c1 * r[1] + c2 * r[2])
    sw = np.sqrt(w)
    Jp = pose_rows(p_c, terms, sw)
    rw = r * sw
    sums = np.empty((12, n))  # rows 0..8: vec(R^T M R), rows 9..11: R^T gc
    MR = np.empty((3, 3, n))
    Mf = M.reshape(9, n)
    # kron(R, R)^T for every keyframe: [(a, b), (i, j)] = R[i, a] R[j, b]
    kronT = (
        R_cw.transpose(0, 2, 1)[:, :, None, :, None] * R_cw.transpose(0, 2, 1)[:, None, :, None, :]
    ).reshape(-1, 9, 9)
    for k, sl in enumerate(prob.slices):
        if sl.stop > sl.start:
            R = R_cw[k]
            sums[:9, sl] = kronT[k] @ Mf[:, sl]
            sums[9:, sl] = R.T @ gc[:, sl]
            MR[:, :, sl] = R.T @ M[:, :, sl]  # row i of M R, for each i: (M R)[i, j] = (R^T M[i])[j]
    m = prob.n_pt
    sum_idx = (prob.obs_pt[None, :] + m * np.arange(12)[:, None]).ravel()  # 12 rows per landmark
    per_pt = np.bincount(sum_idx, weights=sums.ravel(), minlength=12 * m).reshape(12, m)
    Hll, gl = per_pt[:9], per_pt[9:]
    # A landmark without an active observation (none, all outliers or behind the camera) has a zero
    # block and gradient: make the block the identity so that its step is exactly 0.
    empty = (Hll[0] + Hll[4] + Hll[8]) <= 0.0
    if empty.any():
        Hll[:, empty] = np.eye(3).reshape(9, 1)
    nf = prob.n_free
    Hpp = np.empty((nf, 6, 6))
    gp = np.empty((nf, 6))
    for i, k in enumerate(prob.free):
        sl = prob.slices[k]
        J0, J1, J2 = Jp[:, 0, sl], Jp[:, 1, sl], Jp[:, 2, sl]
        Hpp[i] = J0 @ J0.T + J1 @ J1.T + J2 @ J2.T
        gp[i] = J0 @ rw[0, sl] + J1 @ rw[1, sl] + J2 @ rw[2, sl]
        if not np.trace(Hpp[i]) > 0.0:
            Hpp[i] = np.eye(6)  # a free keyframe without active observations stays where it is
    px, py, pz = p_c
    B = np.empty((6, 3, n))
    B[:3] = MR
    # [p_c]_x (M R), column by column
    B[3] = py * MR[2] - pz * MR[1]
    B[4] = pz * MR[0] - px * MR[2]
    B[5] = px * MR[1] - py * MR[0]
    off = None
    if prob.offset_free:
        s = s * prob.offset_obs
        ws = w * s  # 0 for mono, invalid, unused or offset-blind observations
        Hdp = np.zeros((nf, 6))
        for i, k in enumerate(prob.free):
            sl = prob.slices[k]
            Hdp[i] = Jp[:, 2, sl] @ (sw * s)[sl]
        # row 2 of the landmark Jacobian: (a s, 0, c2) R (camera-frame row times R)
        bd = np.zeros((3, n))
        for k, sl in enumerate(prob.slices):
            if sl.stop > sl.start:
                rows = np.vstack([ws[sl] * a[sl], np.zeros(sl.stop - sl.start), ws[sl] * c2[sl]])
                bd[:, sl] = R_cw[k].T @ rows
        idx = sum_idx[: 3 * n]  # rows 0..2 of the per-landmark sums
        Wd = np.bincount(idx, weights=bd.ravel(), minlength=3 * m).reshape(3, m)
        off = OffsetBlocks(
            Hdd=float(ws.sum()) + prob.offset_info,
            gd=float((ws * r[2]).sum()) + prob.offset_info * delta,
            Hdp=Hdp,
            Wd=Wd,
        )
    return Hpp, gp, Hll, gl, np.ascontiguousarray(B.transpose(2, 0, 1)), off


def upper_cholesky_inverse_soa(H):
    """``U^-1`` of ``H = U^T U`` (U upper triangular) for symmetric 3x3 matrices given as columns
    (9, m), row-major entries. Returns (6, m): rows i00, i01, i02, i11, i12, i22. NaN where ``H`` is
    not positive definite (the LM step is then rejected and the damping raised)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        u00 = np.sqrt(H[0])
        u01 = H[1] / u00
        u02 = H[2] / u00
        u11 = np.sqrt(H[4] - u01 * u01)
        u12 = (H[5] - u01 * u02) / u11
        u22 = np.sqrt(H[8] - u02 * u02 - u12 * u12)
        out = np.empty((6, H.shape[1]))
        out[0] = 1.0 / u00
        out[3] = 1.0 / u11
        out[5] = 1.0 / u22
        out[1] = -u01 * out[0] * out[3]
        out[4] = -u12 * out[3] * out[5]
        out[2] = (u01 * u12 - u02 * u11) * out[0] * out[3] * out[5]
    return out


def lower_solve_soa(Ui, g):
    """``U^-T g`` for columns ``g`` (3, m), with ``Ui`` from :func:`upper_cholesky_inverse_soa`."""
    out = np.empty_like(g)
    out[0] = Ui[0] * g[0]
    out[1] = Ui[1] * g[0] + Ui[3] * g[1]
    out[2] = Ui[2] * g[0] + Ui[4] * g[1] + Ui[5] * g[2]
    return out


def upper_mul_soa(Ui, y):
    """``U^-1 y`` for columns ``y`` (3, m)."""
    out = np.empty_like(y)
    out[0] = Ui[0] * y[0] + Ui[1] * y[1] + Ui[2] * y[2]
    out[1] = Ui[3] * y[1] + Ui[4] * y[2]
    out[2] = Ui[5] * y[2]
    return out


def reduced_system(prob: WindowProblem, Hpp, gp, B, off, Ui, z, lam, dpp, ddd):
    """The landmarks eliminated: ``S`` and ``b`` of the free poses (6 each) and, when it is free, the
    disparity offset (last row), with damping ``lam`` on ``dpp`` / ``ddd``; and ``Vm`` (6 n_free, 3m),
    ``Vd`` (3m,) or None, so that the landmark step is ``-U^-1 (z + Vm^T dp + Vd dd)``.

    With ``Hll_j = U_j^T U_j``, ``V_o = B_o U_j^-1`` and ``z_j = U_j^-T gl_j``: ``S = H - V V^T``,
    ``b = g - V z``.
    """
    nf = prob.n_free
    n_sys = 6 * nf + (1 if off is not None else 0)
    S = np.zeros((n_sys, n_sys))
    b = np.zeros(n_sys)
    Vm = Vd = None
    if nf:
        Vm = prob.Vm
        kernels.schur_rows(B, np.ascontiguousarray(Ui), prob.obs_pt, prob.obs_free, Vm)
        S[: 6 * nf, : 6 * nf] = -(Vm @ Vm.T)
        for i in range(nf):
            blk = S[6 * i : 6 * i + 6, 6 * i : 6 * i + 6]
            blk += Hpp[i]
            blk[np.arange(6), np.arange(6)] += lam * dpp[i]
        b[: 6 * nf] = gp.reshape(-1) - Vm @ z.reshape(-1)
    if off is not None:
        W = off.Wd
        Vd = np.empty_like(W)  # the row vector W_d,j U_j^-1 of every landmark
        Vd[0] = W[0] * Ui[0]
        Vd[1] = W[0] * Ui[1] + W[1] * Ui[3]
        Vd[2] = W[0] * Ui[2] + W[1] * Ui[4] + W[2] * Ui[5]
        Vd = Vd.reshape(-1)
        S[-1, -1] = off.Hdd + lam * ddd - Vd @ Vd
        b[-1] = off.gd - Vd @ z.reshape(-1)
        if nf:
            S[-1, : 6 * nf] = S[: 6 * nf, -1] = off.Hdp.reshape(-1) - Vm @ Vd
    return S, b, Vm, Vd


def lm_window(prob: WindowProblem, R_cw, t_cw, pts, use, max_iters, lam, function_tolerance, delta=0.0):
    """Levenberg-Marquardt on the observations ``use`` (in the problem's order).

    ``delta``: the disparity offset's correction at the start (an unknown when ``prob.offset_free``).
    Returns the new state ``(R_cw, t_cw, pts, delta)``, the iterations done, the final damping and
    whether it converged. Compiled whole (``kernels.lm_window``); :func:`lm_window_reference` is the
    same loop in Python, on :func:`linearize` and :func:`reduced_system`.
    """
    R, t, p, d, iters, lam, converged = kernels.lm_window(
        np.ascontiguousarray(R_cw, dtype=float), np.ascontiguousarray(t_cw, dtype=float),
        np.ascontiguousarray(pts, dtype=float), prob.obs_kf, prob.obs_pt, prob.meas, prob.stereo,
        prob.offset_obs, prob.weight, np.ascontiguousarray(use, bool), float(delta), *prob.kernel_args,
        prob.penalty_rho, prob.free_of_kf, prob.obs_free, prob.n_free, prob.offset_free,
        float(prob.offset_info), prob.Vm, int(max_iters), float(lam), float(function_tolerance),
    )
    return R, t, p, float(d), int(iters), float(lam), bool(converged)


def lm_window_reference(prob: WindowProblem, R_cw, t_cw, pts, use, max_iters, lam, function_tolerance,
                        delta=0.0):
    """:func:`lm_window` as a Python loop (the compiled kernel's reference in the tests)."""
    nf, m = prob.n_free, prob.n_pt
    iters = 0
    nu = 2.0
    diag3 = [0, 4, 8]
    cost = prob.cost(R_cw, t_cw, pts, use, delta)
    while iters < max_iters:
        Hpp, gp, Hll, gl, B, off = linearize(prob, R_cw, t_cw, pts, use, delta)
        gd = 0.0 if off is None else off.gd
        if max(np.abs(gl).max(initial=0.0), np.abs(gp).max(initial=0.0), abs(gd)) < 1e-12:
            return R_cw, t_cw, pts, delta, iters, lam, True
        dpp = np.clip(np.einsum("nii->ni", Hpp), 1e-6, 1e32)
        dll = np.clip(Hll[diag3], 1e-6, 1e32)
        ddd = 0.0 if off is None else float(np.clip(off.Hdd, 1e-6, 1e32))
        while iters < max_iters:
            iters += 1
            Hd = Hll.copy()
            Hd[diag3] += lam * dll
            Ui = upper_cholesky_inverse_soa(Hd)  # rows i00, i01, i02, i11, i12, i22
            z = lower_solve_soa(Ui, gl)
            S, b, Vm, Vd = reduced_system(prob, Hpp, gp, B, off, Ui, z, lam, dpp, ddd)
            if len(b):
                try:
                    dx = -np.linalg.solve(S, b)
                except np.linalg.LinAlgError:
                    dx = -np.linalg.lstsq(S, b, rcond=None)[0]
            else:
                dx = np.zeros(0)
            dp = dx[: 6 * nf]
            dd = float(dx[-1]) if off is not None else 0.0
            y = z.reshape(-1).copy()
            if nf:
                y += Vm.T @ dp
            if off is not None:
                y += Vd * dd
            dp = dp.reshape(nf, 6)
            dl = -upper_mul_soa(Ui, y.reshape(3, m))  # (3, m)
            if not (np.all(np.isfinite(dx)) and np.all(np.isfinite(dl))):
                lam *= nu
                nu *= 2.0
                continue
            R_new, t_new = R_cw.copy(), t_cw.copy()
            if nf:
                R_new[prob.free], t_new[prob.free] = model._apply_pose_increment(
                    R_cw[prob.free], t_cw[prob.free], dp
                )
            pts_new = pts + dl.T
            delta_new = delta + dd
            cost_new = prob.cost(R_new, t_new, pts_new, use, delta_new)
            # decrease predicted by the damped quadratic model: 0.5 (-g.d + lam d^T D d)
            pred = 0.5 * (
                -(gp * dp).sum() - (gl * dl).sum() - gd * dd
                + lam * ((dpp * dp * dp).sum() + (dll * dl * dl).sum() + ddd * dd * dd)
            )
            accepted, rel, lam, nu = kernels.lm_verdict(cost, cost_new, float(pred), lam, nu)
            if accepted:
                R_cw, t_cw, pts, delta, cost = R_new, t_new, pts_new, delta_new, cost_new
                if rel < function_tolerance:
                    return R_cw, t_cw, pts, delta, iters, lam, True
                break
            if lam > 1e16:
                return R_cw, t_cw, pts, delta, iters, lam, True
    return R_cw, t_cw, pts, delta, iters, lam, False


def offset_newton(prob: WindowProblem, R_cw, t_cw, pts, use, delta) -> tuple[float, float]:
    """One Gauss-Newton step of the disparity offset at this state, and its standard deviation (px).

    The undamped reduced system of ``prob`` (free poses and the offset; landmarks eliminated) at
    ``(R_cw, t_cw, pts, delta)`` on the observations ``use`` gives the joint step ``-S^-1 b``: its
    offset entry moves ``delta`` to the optimum of the linearised window (every free pose and
    landmark moving with it), and ``(S^-1)_dd`` is the offset's Gauss-Newton marginal variance with
    the prior included (fixed keyframes held). At an optimum of the same problem the step is 0;
    at the optimum of a problem with more keyframes fixed, or with the offset held, it is the
    offset the window's own data (and the prior) say once those are freed.
    Returns ``(delta + step, sigma)``; the prior alone (``delta``, its sigma) when singular."""
    Hpp, gp, Hll, gl, B, off = linearize(prob, R_cw, t_cw, pts, use, delta)
    Hd = Hll.copy()
    Hd[[0, 4, 8]] *= 1.0 + 1e-9  # round-off only
    Ui = upper_cholesky_inverse_soa(Hd)
    # a landmark without a positive-definite block (mono rays of no parallax) tells nothing here
    Ui[:, ~np.all(np.isfinite(Ui), axis=0)] = 0.0
    z = lower_solve_soa(Ui, gl)
    S, b, _, _ = reduced_system(prob, Hpp, gp, B, off, Ui, z, 0.0, np.zeros((prob.n_free, 6)), 0.0)
    rhs = np.zeros((len(S), 2))
    rhs[:, 0] = b
    rhs[-1, 1] = 1.0
    prior_sigma = float(1.0 / np.sqrt(prob.offset_info))
    try:
        sol = np.linalg.solve(S, rhs)
    except np.linalg.LinAlgError:
        return float(delta), prior_sigma
    var = float(sol[-1, 1])
    if not (var > 0 and np.isfinite(sol[-1, 0])):
        return float(delta), prior_sigma
    return float(delta - sol[-1, 0]), float(np.sqrt(var))


def lm_pose(R, t, pts_T, meas_T, stereo, cam, k, use, max_iters, lam, function_tolerance, weight=None):
    """LM on one pose (6 parameters) against fixed landmarks ``pts_T`` (3, n), ``meas_T`` (3, n);
    ``weight`` (n,): each point's weight (None: 1); ``k`` the Huber scale, ``use`` (n,) the
    observations in the cost, ``lam`` the initial damping. Compiled whole (``kernels.lm_pose``,
    with the cost and normal equations of ``kernels.pose_cost`` / ``kernels.pose_normal_equations``):
    it runs on every frame, where a Python loop of small numpy calls cost more than the arithmetic.

    Returns R, t, iterations, damping, converged.
    """
    n = pts_T.shape[1]
    weight = np.ones(n) if weight is None else np.ascontiguousarray(weight, dtype=float)
    R, t, iters, lam, converged = kernels.lm_pose(
        np.ascontiguousarray(R, dtype=float), np.ascontiguousarray(t, dtype=float),
        np.ascontiguousarray(pts_T, dtype=float), np.ascontiguousarray(meas_T, dtype=float),
        np.ascontiguousarray(stereo, dtype=bool), np.ascontiguousarray(use, dtype=bool), weight,
        *kernel_args(cam, k), penalty_rho(k), int(max_iters), float(lam), float(function_tolerance),
    )
    return R, t, int(iters), float(lam), bool(converged)
