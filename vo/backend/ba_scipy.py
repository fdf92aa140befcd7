"""BA backend on ``scipy.optimize.least_squares`` (method 'trf', sparse Jacobian, Huber loss).

Kept selectable (``bundle_adjust(..., backend="scipy")``) as a reference implementation and for the
measurements in docs/optimiser.md. Same residuals and analytic Jacobians as the default backend; a
pose is parametrised by the rotation vector and translation of ``T_c_w``. Difference in the loss:
scipy applies Huber to each residual component (u_l, v_l, u_r separately), not to the observation's
residual norm.
"""

from __future__ import annotations

import numpy as np

from vo.backend.ba import pose_jacobian, project_residuals, so3_exp_batch
from vo.geometry import so3_left_jacobian


def _huber_irls(z: np.ndarray) -> np.ndarray:
    """Huber on squared residuals ``z`` with ``rho'' = 0`` (plain IRLS, as Ceres/g2o/the default backend).

    scipy's built-in 'huber' keeps the second-order (Triggs) term, which zeroes the Jacobian rows
    of every residual in the linear zone: with a 1 px scale and a 5 cm start, nearly all rows, so TRF
    rejected step after step (measured: no progress in 100 evaluations on a noise-free window).
    """
    out = np.empty((3, len(z)))
    inside = z <= 1.0
    sq = np.sqrt(np.maximum(z, 1.0))
    out[0] = np.where(inside, z, 2.0 * sq - 1.0)
    out[1] = np.where(inside, 1.0, 1.0 / sq)
    out[2] = 0.0
    return out


def solve_scipy(
    R_cw, t_cw, pts, fixed, obs_kf, obs_pt, meas, stereo, cam, huber_px, use, max_iters, offset=None
):
    """One round of robust least squares on observations ``use``; returns (R_cw, t_cw, pts, delta, nfev).

    ``offset``: None, or ``(delta, sigma_px)``: the disparity offset's correction ``delta`` (px, added
    to every right-image residual; ``meas`` is already corrected by the offset's prior mean) is one
    more unknown, starting at ``delta``, with one more residual row ``delta / sigma_px`` (its prior;
    under the Huber loss like every row, which is quadratic for |delta| < sigma_px * huber_px).
    ``delta`` is returned 0.0 without ``offset``.
    """
    import scipy.sparse as sp
    from scipy.optimize import least_squares
    from scipy.spatial.transform import Rotation

    n_kf, m = len(R_cw), len(pts)
    free = np.flatnonzero(~fixed)
    nf = len(free)
    free_of_kf = np.full(n_kf, -1, dtype=np.intp)
    free_of_kf[free] = np.arange(nf)
    sel = np.flatnonzero(use)
    kf, pt, mz, st = obs_kf[sel], obs_pt[sel], meas[sel], stereo[sel]
    fo = free_of_kf[kf]
    n = len(sel)
    # residual rows: u_l, v_l of every observation, then u_r of the stereo ones
    st_idx = np.flatnonzero(st)
    row_obs = np.concatenate([np.arange(n), np.arange(n), st_idx])
    row_comp = np.concatenate([np.zeros(n, int), np.ones(n, int), np.full(len(st_idx), 2)])
    n_rows = len(row_obs)
    # Jacobian structure: each row has 6 pose columns (free keyframes only) and 3 point columns.
    on_free = fo[row_obs] >= 0
    pose_cols = 6 * fo[row_obs][:, None] + np.arange(6)
    pt_cols = 6 * nf + 3 * pt[row_obs][:, None] + np.arange(3)
    rows_p = np.repeat(np.flatnonzero(on_free), 6)
    cols_p = pose_cols[on_free].reshape(-1)
    rows_l = np.repeat(np.arange(n_rows), 3)
    cols_l = pt_cols.reshape(-1)
    n_par = 6 * nf + 3 * m
    free_offset = offset is not None
    delta0, info_sqrt = (float(offset[0]), 1.0 / float(offset[1])) if free_offset else (0.0, 0.0)
    rows = [rows_p, rows_l]
    cols = [cols_p, cols_l]
    if free_offset:
        # the offset's column: 1 in every u_r row, and its prior row (the last)
        rows += [np.arange(2 * n, n_rows), [n_rows]]
        cols += [np.full(n_rows - 2 * n, n_par), [n_par]]
    rows = np.concatenate(rows)
    cols = np.concatenate(cols)
    shape = (n_rows + (1 if free_offset else 0), n_par + (1 if free_offset else 0))

    R_all = R_cw.copy()
    t_all = t_cw.copy()
    x0 = np.concatenate(
        [
            np.column_stack([Rotation.from_matrix(R_cw[free]).as_rotvec(), t_cw[free]]).reshape(-1),
            pts.reshape(-1),
        ]
        if nf
        else [pts.reshape(-1)]
    )
    if free_offset:
        x0 = np.append(x0, delta0)

    # The variables are offsets from the initial guess: TRF's initial trust radius is |x0| in scaled
    # units (1 when x0 = 0), and with absolute coordinates (tens of metres) it would start far too
    # large and waste its first ~15 evaluations on rejected steps.
    def unpack(dx):
        x = x0 + dx
        R = R_all.copy()
        t = t_all.copy()
        if nf:
            pose = x[: 6 * nf].reshape(nf, 6)
            R[free] = so3_exp_batch(pose[:, :3])
            t[free] = pose[:, 3:]
        return R, t, x[6 * nf : n_par].reshape(m, 3)

    def model(dx, jac):
        x = x0 + dx
        R, t, P = unpack(dx)
        p_rot = np.einsum("oij,oj->oi", R[kf], P[pt])
        p_c = p_rot + t[kf]
        r, _, J = project_residuals(p_c, mz, st, cam, jac)
        return R, x, r, J, p_rot

    def fun(x):
        _, xx, r, _, _ = model(x, False)
        if not free_offset:
            return r[row_obs, row_comp]
        delta = xx[n_par]
        out = r[row_obs, row_comp]
        out[2 * n :] += delta
        return np.append(out, info_sqrt * delta)

    def jac(x):
        R, x, _, J, p_rot = model(x, True)
        Jl = (J @ R[kf])[row_obs, row_comp]  # (rows, 3)
        vals = [Jl.reshape(-1)]
        if nf:
            # d p_c / d w = -[R p_w]_x J_l(w); d p_c / d t = I
            Jrot = pose_jacobian(p_rot, J)[:, :, 3:]  # J_proj (-[R p_w]_x)
            Jleft = so3_left_jacobian(x[: 6 * nf].reshape(nf, 6)[:, :3])
            fk = np.maximum(fo, 0)
            Jw = Jrot @ Jleft[fk]
            Jpose = np.concatenate([Jw, J], axis=2)[row_obs, row_comp]  # (rows, 6): w then t
            vals.insert(0, Jpose[on_free].reshape(-1))
        if free_offset:
            vals += [np.ones(n_rows - 2 * n), [info_sqrt]]
        return sp.csr_matrix((np.concatenate(vals), (rows, cols)), shape=shape)

    res = least_squares(
        fun,
        np.zeros_like(x0),
        jac=jac,  # analytic and sparse, so no jac_sparsity (that only serves finite differences)
        method="trf",
        loss=_huber_irls,
        f_scale=huber_px,
        max_nfev=max(1, max_iters),
        # x_scale "jac" shrinks the first trust region to ~1e-3 m here (column norms ~1e3 px/m), so
        # most of a 10-evaluation budget is spent growing it; metres and radians are the right scale.
        x_scale=1.0,
        tr_solver="lsmr",
        ftol=1e-6,
        xtol=1e-10,
        gtol=1e-10,
    )
    R, t, P = unpack(res.x)
    delta = float(x0[n_par] + res.x[n_par]) if free_offset else 0.0
    return R, t, P, delta, int(res.nfev)
