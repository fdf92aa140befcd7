"""BA backend on pyceres 2.6 (Ceres Solver) with the cost function written in Python.

pyceres ships no reprojection factor (only ``factors.NormalPrior`` / ``NormalError``), so every
observation is a Python ``CostFunction`` whose ``Evaluate`` Ceres calls back through pybind11 once per
residual block and evaluation. Kept selectable (``backend="pyceres"``) for the measurements in
docs/optimiser.md; the callbacks make it far slower than the vectorised backends.
Pose blocks: 6 numbers ``(rotation vector, translation)`` of ``T_c_w``; Huber on the block's norm
(``pyceres.HuberLoss``) as in the default backend; Ceres' SPARSE_SCHUR linear solver.
"""

from __future__ import annotations

import numpy as np

from vo.backend.ba import pose_jacobian, project_residuals
from vo.geometry import so3_left_jacobian


def _make_cost_class():
    import pyceres

    class StereoReprojectionCost(pyceres.CostFunction):
        """Residual (u_l, v_l[, u_r]) of one observation; parameter blocks: pose (6), point (3)."""

        def __init__(self, meas, is_stereo, cam):
            super().__init__()
            self.meas = np.asarray(meas, dtype=float).reshape(1, 3)
            self.is_stereo = np.array([bool(is_stereo)])
            self.cam = cam
            self.n_res = 3 if is_stereo else 2
            self.set_num_residuals(self.n_res)
            self.set_parameter_block_sizes([6, 3])

        def Evaluate(self, parameters, residuals, jacobians):
            from vo.backend.ba import so3_exp_batch

            pose, point = parameters[0], parameters[1]
            R = so3_exp_batch(pose[None, :3])[0]
            p_rot = R @ point
            p_c = (p_rot + pose[3:])[None]
            r, valid, J = project_residuals(p_c, self.meas, self.is_stereo, self.cam, jacobians is not None)
            n = self.n_res
            residuals[:] = r[0, :n]
            if jacobians is not None:
                if jacobians[0] is not None:
                    Jw = pose_jacobian(p_rot[None], J)[0, :, 3:] @ so3_left_jacobian(pose[None, :3])[0]
                    jacobians[0][:] = np.concatenate([Jw, J[0]], axis=1)[:n].reshape(-1)
                if jacobians[1] is not None:
                    jacobians[1][:] = (J[0] @ R)[:n].reshape(-1)
            return True

    return StereoReprojectionCost


def solve_pyceres(R_cw, t_cw, pts, fixed, obs_kf, obs_pt, meas, stereo, cam, huber_px, use, max_iters):
    """One round of Ceres LM on observations ``use``; returns (R_cw, t_cw, pts, iterations)."""
    import pyceres
    from scipy.spatial.transform import Rotation

    Cost = _make_cost_class()
    poses = [np.concatenate([Rotation.from_matrix(R_cw[k]).as_rotvec(), t_cw[k]]) for k in range(len(R_cw))]
    points = [np.array(p, dtype=float) for p in pts]
    problem = pyceres.Problem()
    loss = pyceres.HuberLoss(huber_px)
    costs = []  # keep the Python objects alive while Ceres holds them
    sel = np.flatnonzero(use)
    for o in sel:
        c = Cost(meas[o], stereo[o], cam)
        costs.append(c)
        problem.add_residual_block(c, loss, [poses[obs_kf[o]], points[obs_pt[o]]])
    for k in np.unique(obs_kf[sel]):
        if fixed[k]:
            problem.set_parameter_block_constant(poses[k])
    options = pyceres.SolverOptions()
    options.linear_solver_type = pyceres.LinearSolverType.SPARSE_SCHUR
    options.max_num_iterations = max(1, max_iters)
    options.function_tolerance = 1e-6
    options.minimizer_progress_to_stdout = False
    options.logging_type = pyceres.LoggingType.SILENT
    options.num_threads = 1
    summary = pyceres.SolverSummary()
    pyceres.solve(options, problem, summary)
    R_out, t_out = R_cw.copy(), t_cw.copy()
    for k in np.unique(obs_kf[sel]):
        if not fixed[k]:
            R_out[k] = Rotation.from_rotvec(poses[k][:3]).as_matrix()
            t_out[k] = poses[k][3:]
    P = np.array(points).reshape(-1, 3)
    return R_out, t_out, P, int(summary.num_successful_steps + summary.num_unsuccessful_steps)
