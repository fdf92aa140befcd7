"""Windowed stereo bundle adjustment and motion-only pose refinement.

The error model (shared by every backend):

* A landmark ``p_w`` seen from keyframe ``T_w_c`` is moved into the camera, ``p_c = T_c_w @ p_w``
  (OpenCV axes: x right, y down, z forward), and projected into the left image and, for a stereo
  observation, into the right image of the rectified pair, whose centre sits ``baseline_m`` along +x
  of the left one::

      u_l = fx * x / z + cx,   v_l = fy * y / z + cy,   u_r = fx * (x - b) / z + cx

  A stereo observation has the residual ``(u_l, v_l, u_r) - measured`` (3 rows), a mono one
  (``u_right`` NaN) only ``(u_l, v_l) - measured`` (2 rows).
* The rig's disparity offset ``delta`` (px, one scalar per rig: a rectification or calibration
  error that makes every measured disparity ``delta`` too small) is subtracted from every measured
  right-image u, so the right-image residual is ``u_r - (u_r_measured - delta)``. It is given
  (``disparity_offset_px``) or, with ``disparity_offset_sigma_px``, one more unknown of the window
  with the Gaussian prior ``N(disparity_offset_px, sigma^2)``: the cost gets
  ``0.5 ((delta - disparity_offset_px) / sigma)^2``, in the units of the reprojection residuals
  (unit weight per pixel; ``sigma_px`` only scales the chi-square test). It is observable from
  points whose depth the window also knows from motion parallax (far points: their disparity
  against their parallax); the near points' stereo fixes the scale. With few far points the
  prior holds it. With more than one keyframe held, the held poses fix the window's scale and
  rotation too, and the offset trades with their errors; ``disparity_offset_gauge_keyframes``
  estimates it with only the oldest held (a Gauss-Newton step at the solution).
* Each observation's squared residual norm ``s = |r|^2`` (pixels^2) goes through a Huber kernel with
  scale ``k = huber_px`` (Ceres ``HuberLoss``, g2o ``RobustKernelHuber``): ``rho(s) = s`` for
  ``s <= k^2``, else ``2 k sqrt(s) - k^2``; the cost is ``0.5 * sum rho(s)``.
* An observation whose point lies closer than ``MIN_DEPTH_M`` in front of the camera (or behind it)
  has no defined projection: it contributes no gradient and a constant penalty
  ``0.5 * rho(BEHIND_PENALTY_PX^2)``, so that a step which would move a point behind a camera that
  sees it raises the cost and is rejected, and an observation that starts behind the camera neither
  pulls nor blocks the solution. It is never an inlier.
* After optimisation an observation is an inlier when it is in front of the camera and
  ``s / sigma_px^2`` is below the 95 % quantile of chi-square with 3 (stereo) or 2 (mono) degrees of
  freedom: 7.815 and 5.991, as ORB-SLAM does.

Landmarks seen once carry no information on the poses; by default they are left out of the joint
solve and placed in closed form afterwards (see ``bundle_adjust``).

Optimisation is in two rounds, as in ORB-SLAM's local BA: Levenberg-Marquardt on every observation
with the Huber kernel; then the observations that fail the chi-square test are dropped and LM goes
on with the rest (Huber still on), so that gross outliers do not keep their bounded but non-zero pull.

The default backend (``"schur"``, in ``ba_schur.py``) is a Levenberg-Marquardt with analytic
Jacobians written out per observation, linearised by compiled kernels (``kernels.py``, numba; the
numpy reference stays for the tests); the 3x3 landmark blocks of the normal equations are
eliminated (Schur complement), leaving a dense 6k x 6k system in the free poses.
``docs/optimiser.md`` gives the measurements (``benchmarks/bench_ba.py``) that made it the default
over ``scipy`` (sparse ``least_squares``, ``ba_scipy.py``), ``gtsam`` (stereo factors and its
``LevenbergMarquardtOptimizer``, ``ba_gtsam.py``) and ``pyceres`` (Ceres with Python cost
functions, ``ba_pyceres.py``), which stay selectable through ``backend=``.

Pose increments are ``delta = (rho, phi)`` applied on the left of ``T_c_w``:
``R_c_w <- Exp(phi) R_c_w``, ``t_c_w <- Exp(phi) t_c_w + rho``, so that
``d p_c / d delta = [I, -[p_c]_x]``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from vo.errors import InputError
from vo.geometry import inv_T

log = logging.getLogger(__name__)

MIN_DEPTH_M = 1e-3
"""Observations of points nearer than this in front of the camera (or behind it) are invalid."""

BEHIND_PENALTY_PX = 100.0
"""Residual norm (px) whose Huber cost an invalid (behind-camera) observation is charged."""

CHI2_95_MONO = 5.991
CHI2_95_STEREO = 7.815

FUNCTION_TOLERANCE = 1e-5
"""An LM round stops when an accepted step lowers the cost by less than this fraction.

Chosen on the 17 real BA windows `vo run` builds on the KITTI snippet (7 keyframes, ~950 landmarks,
~80 % mono observations), against each window solved to convergence: the largest pose gap is 33 mm
at 1e-2, 12.5 mm at 1e-3, 2.5 mm at 1e-4, 0.34 mm at 1e-5 and 0.07 mm at 1e-6, for 4.3, 5.1, 6.2,
7.1 and 9.3 ms CPU (median). The weak depth of mono landmarks makes LM creep, so a loose tolerance
stops far from the optimum although the cost is within 0.01 % of it. docs/optimiser.md."""

REFINE_FUNCTION_TOLERANCE = 1e-3
"""The same for :func:`refine_pose`, which runs on every frame: 6 well-constrained parameters.

On 10 synthetic frames (400 landmarks, 0.5 px noise, 5 % outliers, 5 cm / 0.5 deg start) the pose
ended within 0.057 mm of the converged one at 1e-3 (0.86 ms CPU), 0.007 mm at 1e-5 (1.12 ms)."""

INITIAL_DAMPING = 1e-4
"""Initial LM damping, relative to the diagonal of J^T J: the initial guess is close (tracking)."""

BACKENDS = ("schur", "scipy", "gtsam", "pyceres")


@dataclass(frozen=True)
class StereoCamera:
    """Rectified stereo pair: pinhole intrinsics of the left camera (px) and the baseline (m).

    The right camera is at ``+baseline_m`` along x of the left one (KITTI: ``P1[0, 3] = -fx * b``).
    ``right_cx_shift_px``: the right camera's principal point minus the left one's along u
    (``P1[0, 2] - P0[0, 2]``; 0 in KITTI, non-zero in a pair rectified without zero disparity at
    infinity or rendered with off-axis frusta). The front end measures right-image u in the right
    image and hands it on minus this shift, so that everything after it (triangulation, PnP, the
    window BA, ``project``) sees a disparity of ``fx * baseline_m / z``.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    baseline_m: float
    right_cx_shift_px: float = 0.0

    def __post_init__(self) -> None:
        for name in ("fx", "fy", "cx", "cy", "baseline_m", "right_cx_shift_px"):
            if not np.isfinite(getattr(self, name)):
                raise InputError(f"StereoCamera.{name} must be finite, got {getattr(self, name)!r}")
        if self.fx <= 0 or self.fy <= 0:
            raise InputError(f"StereoCamera focal lengths must be positive, got fx={self.fx}, fy={self.fy}")
        if self.baseline_m <= 0:
            raise InputError(f"StereoCamera.baseline_m must be positive, got {self.baseline_m}")

    def project(self, points_c: np.ndarray) -> np.ndarray:
        """(n, 3) points in the left camera frame -> (n, 3) columns ``u_l, v_l, u_r`` in pixels."""
        p = np.asarray(points_c, dtype=float).reshape(-1, 3)
        iz = 1.0 / p[:, 2]
        u = self.fx * p[:, 0] * iz + self.cx
        v = self.fy * p[:, 1] * iz + self.cy
        return np.stack([u, v, u - self.fx * self.baseline_m * iz], axis=1)


@dataclass(frozen=True)
class BAResult:
    """Outcome of :func:`bundle_adjust`.

    T_w_c : (k, 4, 4) optimised keyframe poses (fixed ones returned unchanged).
    points_w : (m, 3) optimised landmarks.
    inlier : (o,) bool, per observation, chi-square test at the solution (see module docstring).
    cost_initial, cost_final : the robust cost ``0.5 * sum rho(|r|^2)`` over all observations
        (plus the disparity offset's prior when it is estimated), at the input and at the output.
    iterations : Levenberg-Marquardt iterations done (accepted and rejected steps, both rounds).
    disparity_offset_px : the rig's disparity offset at the solution (the input one when held fixed).
    disparity_offset_sigma_px : its standard deviation at the solution (Gauss-Newton marginal, prior
        included; poses and landmarks marginalised), or None when it was held fixed.
    """

    T_w_c: np.ndarray
    points_w: np.ndarray
    inlier: np.ndarray
    cost_initial: float
    cost_final: float
    iterations: int
    disparity_offset_px: float = 0.0
    disparity_offset_sigma_px: float | None = None


# ----------------------------------------------------------------------------------------------
# Error model, shared by every backend
# ----------------------------------------------------------------------------------------------


def huber_rho(s: np.ndarray, k: float) -> np.ndarray:
    """Huber kernel on a squared norm ``s``: ``s`` for ``s <= k^2``, else ``2 k sqrt(s) - k^2``."""
    s = np.asarray(s, dtype=float)
    return np.where(s <= k * k, s, 2.0 * k * np.sqrt(np.maximum(s, k * k)) - k * k)


def huber_weight(s: np.ndarray, k: float) -> np.ndarray:
    """IRLS weight ``rho'(s)``: 1 inside the kernel, ``k / sqrt(s)`` outside."""
    s = np.asarray(s, dtype=float)
    return np.where(s <= k * k, 1.0, k / np.sqrt(np.maximum(s, k * k)))


def residuals_soa(p_c: np.ndarray, meas: np.ndarray, stereo: np.ndarray, cam: StereoCamera):
    """The error model on columns: points ``p_c`` (3, o) in their observing camera, ``meas`` (3, o).

    Returns ``r`` (3, o) (row 2 is 0 where not ``stereo``) and ``valid`` (o,) bool (depth at least
    MIN_DEPTH_M); columns of invalid observations are zero.
    """
    z = p_c[2]
    valid = z >= MIN_DEPTH_M
    iz = 1.0 / np.where(valid, z, 1.0)
    u = cam.fx * p_c[0] * iz + cam.cx
    r = np.empty((3, p_c.shape[1]))
    r[0] = u - meas[0]
    r[1] = cam.fy * p_c[1] * iz + cam.cy - meas[1]
    r[2] = np.where(stereo, u - cam.fx * cam.baseline_m * iz - meas[2], 0.0)
    r[:, ~valid] = 0.0
    return r, valid


def jacobian_terms(p_c: np.ndarray, valid: np.ndarray, stereo: np.ndarray, cam: StereoCamera):
    """The non-zero entries of ``d r / d p_c``, per observation, for ``p_c`` (3, o).

    The Jacobian's rows are ``(a, 0, c0)``, ``(0, d, c1)`` and ``(a s, 0, c2)`` with ``a = fx / z``,
    ``d = fy / z``, ``c0 = -fx x / z^2``, ``c1 = -fy y / z^2``, ``c2 = -fx (x - b) / z^2 * s`` and
    ``s`` = 1.0 for stereo, 0.0 for mono observations. Returns ``(a, d, c0, c1, c2, s)``, zero where
    not ``valid``.
    """
    s = (stereo & valid).astype(float)
    iz = np.where(valid, 1.0 / np.where(valid, p_c[2], 1.0), 0.0)
    a = cam.fx * iz
    d = cam.fy * iz
    c0 = -a * p_c[0] * iz
    c1 = -d * p_c[1] * iz
    c2 = -a * (p_c[0] - cam.baseline_m) * iz * s
    return a, d, c0, c1, c2, s


def project_residuals(
    p_c: np.ndarray, meas: np.ndarray, stereo: np.ndarray, cam: StereoCamera, jacobian: bool
):
    """Residuals of points ``p_c`` (o, 3) in their observing camera against ``meas`` (o, 3).

    Returns ``r`` (o, 3) (third column 0 where not ``stereo``), ``valid`` (o,) bool (depth at least
    MIN_DEPTH_M) and, with ``jacobian``, ``J_proj`` (o, 3, 3) = d r / d p_c, or None. Rows of invalid
    observations are zero. (Row-per-observation form of :func:`residuals_soa`.)
    """
    p_c_T = np.ascontiguousarray(np.asarray(p_c, dtype=float).T)
    r_T, valid = residuals_soa(p_c_T, np.asarray(meas, dtype=float).T, stereo, cam)
    if not jacobian:
        return r_T.T.copy(), valid, None
    a, d, c0, c1, c2, s = jacobian_terms(p_c_T, valid, stereo, cam)
    J = np.zeros((len(valid), 3, 3))
    J[:, 0, 0], J[:, 0, 2] = a, c0
    J[:, 1, 1], J[:, 1, 2] = d, c1
    J[:, 2, 0], J[:, 2, 2] = a * s, c2
    return r_T.T.copy(), valid, J


def pose_jacobian(p_c: np.ndarray, J_proj: np.ndarray) -> np.ndarray:
    """(o, 3, 6) Jacobian w.r.t. the left increment ``(rho, phi)`` of ``T_c_w``: ``J_proj [I, -[p_c]_x]``."""
    J_pose = np.empty((len(p_c), J_proj.shape[1], 6))
    J_pose[:, :, :3] = J_proj
    # a^T (-[p]_x) = (p x a)^T for each row a of J_proj
    J_pose[:, :, 3:] = np.cross(p_c[:, None, :], J_proj)
    return J_pose


def stereo_residuals(
    R_c_w: np.ndarray,
    t_c_w: np.ndarray,
    points_w: np.ndarray,
    meas: np.ndarray,
    stereo: np.ndarray,
    cam: StereoCamera,
    jacobians: bool = False,
):
    """Residuals of observations, one row each, and optionally their analytic Jacobians.

    R_c_w : (o, 3, 3), t_c_w : (o, 3): the pose of the observing camera, per observation.
    points_w : (o, 3) the observed landmark, per observation.
    meas : (o, 3) measured ``u_l, v_l, u_r`` (``u_r`` ignored where ``stereo`` is False).
    stereo : (o,) bool.

    Returns ``r`` (o, 3) (third column 0 for mono), ``valid`` (o,) bool (depth >= MIN_DEPTH_M) and,
    with ``jacobians``, ``J_pose`` (o, 3, 6) w.r.t. the left increment ``(rho, phi)`` of ``T_c_w`` and
    ``J_point`` (o, 3, 3) w.r.t. ``p_w``. Rows of invalid observations are zero.
    """
    p_c = np.einsum("oij,oj->oi", R_c_w, points_w) + t_c_w
    r, valid, J_proj = project_residuals(p_c, meas, stereo, cam, jacobians)
    if not jacobians:
        return r, valid
    return r, valid, pose_jacobian(p_c, J_proj), J_proj @ R_c_w


def robust_cost_sq(s: np.ndarray, valid: np.ndarray, k: float, use: np.ndarray | None = None,
                   weight: np.ndarray | None = None) -> float:
    """``0.5 * sum w rho(s)`` over squared residual norms ``s`` (o,) with observation weights ``w``
    (``weight``, None: 1); invalid ones pay the penalty."""
    rho = np.where(valid, huber_rho(s, k), huber_rho(BEHIND_PENALTY_PX**2, k))
    if weight is not None:
        rho = rho * weight
    if use is not None:
        rho = rho[use]
    return 0.5 * float(rho.sum())


def _observation_cost(r: np.ndarray, valid: np.ndarray, k: float, use: np.ndarray | None = None) -> float:
    return robust_cost_sq(np.einsum("oi,oi->o", r, r), valid, k, use)


def chi2_inliers(r: np.ndarray, valid: np.ndarray, stereo: np.ndarray, sigma_px: float) -> np.ndarray:
    """Chi-square (95 %) test of residual rows ``r`` (o, 3) with noise ``sigma_px`` per coordinate."""
    s = np.einsum("oi,oi->o", r, r) / (sigma_px * sigma_px)
    return valid & (s <= np.where(stereo, CHI2_95_STEREO, CHI2_95_MONO))


def so3_exp_batch(phi: np.ndarray) -> np.ndarray:
    """Rotation matrices (n, 3, 3) of rotation vectors (n, 3), Rodrigues' formula."""
    phi = np.asarray(phi, dtype=float).reshape(-1, 3)
    theta2 = np.einsum("ni,ni->n", phi, phi)
    theta = np.sqrt(theta2)
    small = theta < 1e-6
    ts = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta2 / 6.0, np.sin(ts) / ts)
    b = np.where(small, 0.5 - theta2 / 24.0, (1.0 - np.cos(ts)) / (ts * ts))
    K = np.zeros((len(phi), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -phi[:, 2], phi[:, 1], -phi[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = phi[:, 2], -phi[:, 1], phi[:, 0]
    return np.eye(3) + a[:, None, None] * K + b[:, None, None] * (K @ K)


def _apply_pose_increment(R: np.ndarray, t: np.ndarray, delta: np.ndarray):
    """``T_c_w <- Exp(delta) T_c_w`` with the decoupled increment ``(rho, phi)``; stacks (n, ...)."""
    dR = so3_exp_batch(delta[:, 3:])
    return dR @ R, np.einsum("nij,nj->ni", dR, t) + delta[:, :3]


# ----------------------------------------------------------------------------------------------
# Input checks
# ----------------------------------------------------------------------------------------------


def _as_array(name: str, a, shape_tail: tuple, dtype=float, finite: bool = True) -> np.ndarray:
    try:
        arr = np.asarray(a, dtype=dtype)
    except (TypeError, ValueError) as e:
        raise InputError(f"bundle adjustment: {name} is not a numeric array ({e})") from None
    if arr.ndim != 1 + len(shape_tail) or tuple(arr.shape[1:]) != shape_tail:
        want = "(n" + "".join(f", {d}" for d in shape_tail) + ")"
        raise InputError(f"bundle adjustment: {name} must have shape {want}, got {arr.shape}")
    if finite and not np.all(np.isfinite(arr)):
        raise InputError(f"bundle adjustment: {name} holds non-finite values")
    return arr


def _check_index(name: str, a, n_obs: int, upper: int, what: str) -> np.ndarray:
    arr = np.asarray(a)
    if arr.shape != (n_obs,) or (arr.size and not np.issubdtype(arr.dtype, np.integer)):
        raise InputError(
            f"bundle adjustment: {name} must be ({n_obs},) integers, got {arr.shape} {arr.dtype}"
        )
    arr = arr.astype(np.intp)
    if arr.size and (arr.min() < 0 or arr.max() >= upper):
        raise InputError(f"bundle adjustment: {name} holds indices outside 0..{upper - 1} ({what})")
    return arr


def _check_weights(where: str, name: str, weight, n: int) -> np.ndarray | None:
    """``weight`` as a float array of ``n`` finite positive weights, or None (all 1);
    ``InputError`` naming ``where`` and ``name`` otherwise."""
    if weight is None:
        return None
    weight = np.asarray(weight, dtype=float)
    if weight.shape != (n,) or not np.all(np.isfinite(weight) & (weight > 0)):
        raise InputError(f"{where}: {name} must be ({n},) positive, got {weight.shape}")
    return weight


def _check_positive(name: str, value: float) -> float:
    value = float(value)
    if not (np.isfinite(value) and value > 0):
        raise InputError(f"bundle adjustment: {name} must be a positive number, got {value!r}")
    return value


# ----------------------------------------------------------------------------------------------
# Drivers: two rounds (all observations; chi-square inliers), each solved by a backend
# ----------------------------------------------------------------------------------------------


def _split_iters(max_iters: int) -> tuple[int, int]:
    """Iteration budget of the two rounds (all observations; chi-square inliers only): half each.

    Measured (benchmarks/bench_ba.py, 7 keyframes, 1000 landmarks): a first round of a third of the
    budget classifies too early (0.3 % more good observations dropped, cost +6 %), two thirds spends
    the iterations where Huber IRLS converges slowly (outliers in its linear zone); pose errors
    were within 0.1 mm of each other. On real windows (warm started) it made no difference.
    """
    first = max_iters if max_iters <= 2 else max_iters // 2
    return first, max_iters - first


def _bundle_adjust_schur(
    R_cw, t_cw, pts, fixed, obs_kf, obs_pt, meas, stereo, cam, huber_px, sigma_px, max_iters, offset_sigma,
    offset_obs=None, offset_fixed=None, obs_weight=None,
):
    """Both rounds in the default backend; returns the state, the offset's correction in it, the
    offset's estimate and sigma (both None when it is held fixed) and the iterations.

    ``offset_fixed``: the keyframes held for the offset's estimate (None: ``fixed``, and the estimate
    is the solution's). With fewer held than ``fixed``, the estimate is one Gauss-Newton step of the
    offset at the solution on the problem with only these held (``ba_schur.offset_newton``)."""
    from vo.backend import ba_schur

    prob = ba_schur.WindowProblem(
        len(R_cw), fixed, len(pts), obs_kf, obs_pt, meas, stereo, cam, huber_px, offset_sigma, offset_obs,
        obs_weight,
    )
    _, use, _ = prob.residuals(R_cw, t_cw, pts)
    it1, _ = _split_iters(max_iters)
    R_cw, t_cw, pts, delta, n1, lam, converged = ba_schur.lm_window(
        prob, R_cw, t_cw, pts, use, it1, INITIAL_DAMPING, FUNCTION_TOLERANCE
    )
    r, valid, _ = prob.residuals(R_cw, t_cw, pts, delta)
    inl = chi2_inliers(r.T, valid, prob.stereo, sigma_px)
    n2 = 0
    if max_iters - n1 > 0 and (np.any(use & ~inl) or not converged):
        R_cw, t_cw, pts, delta, n2, _, _ = ba_schur.lm_window(
            prob, R_cw, t_cw, pts, inl, max_iters - n1, lam, FUNCTION_TOLERANCE, delta
        )
    if offset_sigma is None:
        return R_cw, t_cw, pts, delta, None, None, n1 + n2
    if offset_fixed is None:
        return R_cw, t_cw, pts, delta, delta, _offset_sigma(prob, R_cw, t_cw, pts, delta, sigma_px), n1 + n2
    step = ba_schur.WindowProblem(
        len(R_cw), offset_fixed, len(pts), obs_kf, obs_pt, meas, stereo, cam, huber_px, offset_sigma,
        offset_obs, obs_weight,
    )
    est, sigma = _offset_newton(step, R_cw, t_cw, pts, delta, sigma_px)
    return R_cw, t_cw, pts, delta, est, sigma, n1 + n2


def _offset_newton(prob, R_cw, t_cw, pts, delta, sigma_px):
    """``ba_schur.offset_newton`` (the offset's Gauss-Newton step and sigma) at a solution, on its
    chi-square inliers."""
    from vo.backend import ba_schur

    r, valid, _ = prob.residuals(R_cw, t_cw, pts, delta)
    inl = chi2_inliers(r.T, valid, prob.stereo, sigma_px)
    return ba_schur.offset_newton(prob, R_cw, t_cw, pts, inl, delta)


def _offset_sigma(prob, R_cw, t_cw, pts, delta, sigma_px):
    """The disparity offset's sigma at a solution, on its chi-square inliers (None when fixed)."""
    return _offset_newton(prob, R_cw, t_cw, pts, delta, sigma_px)[1] if prob.offset_free else None


def _bundle_adjust_external(
    backend, R_cw, t_cw, pts, fixed, obs_kf, obs_pt, meas, stereo, cam, huber_px, sigma_px, max_iters,
    offset_sigma,
):
    """The same two rounds as the default backend, each solved by another library. ``scipy`` also
    estimates the disparity offset (its sigma then comes from the default backend's normal
    equations at scipy's solution); ``gtsam`` and ``pyceres`` take it as given only."""
    if offset_sigma is not None and backend != "scipy":
        raise InputError(
            f"bundle adjustment: backend {backend!r} holds the disparity offset fixed; estimate it "
            "with backend 'schur' or 'scipy' (or give disparity_offset_sigma_px=None)"
        )
    if backend == "scipy":
        from vo.backend.ba_scipy import solve_scipy

        def solve(R, t, p, *a, delta):
            return solve_scipy(R, t, p, *a, offset=None if offset_sigma is None else (delta, offset_sigma))
    else:
        if backend == "gtsam":
            from vo.backend.ba_gtsam import solve_gtsam as solve_fixed
        else:
            from vo.backend.ba_pyceres import solve_pyceres as solve_fixed

        def solve(R, t, p, *a, delta):
            R, t, p, n = solve_fixed(R, t, p, *a)
            return R, t, p, 0.0, n

    def residuals(R, t, p, delta):
        r, valid = stereo_residuals(R[obs_kf], t[obs_kf], p[obs_pt], meas, stereo, cam)
        r[:, 2] += delta * (stereo & valid)
        return r, valid

    _, valid = residuals(R_cw, t_cw, pts, 0.0)
    it1, _ = _split_iters(max_iters)
    args = (fixed, obs_kf, obs_pt, meas, stereo, cam, huber_px)
    R_cw, t_cw, pts, delta, n1 = solve(R_cw, t_cw, pts, *args, valid, it1, delta=0.0)
    r, valid = residuals(R_cw, t_cw, pts, delta)
    inl = chi2_inliers(r, valid, stereo, sigma_px)
    n2 = 0
    if max_iters - n1 > 0 and inl.any():
        R_cw, t_cw, pts, delta, n2 = solve(R_cw, t_cw, pts, *args, inl, max_iters - n1, delta=delta)
    sigma = None
    if offset_sigma is not None:
        from vo.backend import ba_schur

        prob = ba_schur.WindowProblem(
            len(R_cw), fixed, len(pts), obs_kf, obs_pt, meas, stereo, cam, huber_px, offset_sigma
        )
        sigma = _offset_sigma(prob, R_cw, t_cw, pts, delta, sigma_px)
    return R_cw, t_cw, pts, delta, sigma, n1 + n2


def _place_single_view(R_cw, t_cw, p_w, meas, stereo, cam):
    """Closed-form optimum of landmarks seen once: (o, ...) per observation; returns new ``p_w``.

    A stereo observation with positive disparity fixes the point (zero residual); a mono one (or a
    stereo one with no positive disparity) fixes its ray, and the point moves onto it at its current
    depth (the smallest change with zero residual). Points at or behind the camera stay put.
    """
    p_c = np.einsum("oij,oj->oi", R_cw, p_w) + t_cw
    z = p_c[:, 2].copy()
    disparity = meas[:, 0] - meas[:, 2]
    tri = stereo & (disparity > 0)
    z[tri] = cam.fx * cam.baseline_m / disparity[tri]
    ok = z >= MIN_DEPTH_M
    q = np.column_stack([(meas[:, 0] - cam.cx) * z / cam.fx, (meas[:, 1] - cam.cy) * z / cam.fy, z])
    out = p_w.copy()
    out[ok] = np.einsum("oji,oj->oi", R_cw[ok], q[ok] - t_cw[ok])  # R^T (p_c - t)
    return out


# ----------------------------------------------------------------------------------------------
# Public API
# ----------------------------------------------------------------------------------------------


def bundle_adjust(
    T_w_c: np.ndarray,
    fixed: np.ndarray,
    points_w: np.ndarray,
    obs_kf: np.ndarray,
    obs_pt: np.ndarray,
    obs_uv: np.ndarray,
    obs_u_right: np.ndarray,
    cam: StereoCamera,
    huber_px: float = 1.0,
    max_iters: int = 10,
    *,
    sigma_px: float = 1.0,
    backend: str = "schur",
    single_view_closed_form: bool = True,
    disparity_offset_px: float = 0.0,
    disparity_offset_sigma_px: float | None = None,
    disparity_offset_max_disparity_px: float | None = None,
    disparity_offset_gauge_keyframes: int | None = None,
    obs_weight: np.ndarray | None = None,
) -> BAResult:
    """Jointly refine keyframe poses and landmarks by minimising the robust stereo reprojection error.

    Parameters
    ----------
    T_w_c : (k, 4, 4) keyframe poses, camera -> world.
    fixed : (k,) bool, keyframes held constant (at least one: it fixes the gauge).
    points_w : (m, 3) landmarks in the world frame.
    obs_kf, obs_pt : (o,) int, keyframe and landmark index of each observation.
    obs_uv : (o, 2) measured left-image pixel.
    obs_u_right : (o,) measured right-image u, NaN for a mono (left-only) observation.
    cam : the rectified stereo pair.
    huber_px : Huber kernel scale on the observation's residual norm, pixels.
    max_iters : Levenberg-Marquardt iteration budget over both rounds.
    sigma_px : per-coordinate noise used by the chi-square inlier test.
    backend : "schur" (default), "scipy", "gtsam" or "pyceres"; see docs/optimiser.md.
    single_view_closed_form : landmarks with a single observation are left out of the joint solve
        (they carry no information on the poses) and placed afterwards in closed form: triangulated
        from a stereo observation with positive disparity, else moved onto the observed ray at
        their current depth. False optimises them jointly like the others (same optimum, slower).
    disparity_offset_px : the rig's disparity offset (px), subtracted from every ``obs_u_right``;
        with ``disparity_offset_sigma_px`` the start and prior mean of its estimate.
    disparity_offset_sigma_px : None holds the offset fixed; a positive number (px) estimates it
        jointly with the window under the prior ``N(disparity_offset_px, sigma^2)`` (backends
        ``schur`` and ``scipy``; the others refuse). The result holds the estimate and its sigma.
    disparity_offset_max_disparity_px : with an estimated offset, only stereo observations of a
        smaller measured disparity (far points) inform it (backend ``schur`` only); the others are
        corrected by ``disparity_offset_px`` alone. None: every stereo observation.
    disparity_offset_gauge_keyframes : with an estimated offset (backend ``schur``), the keyframes
        held for its estimate. None: the estimate is the solution's, with ``fixed`` held. N >= 1:
        the estimate and its sigma are one Gauss-Newton step of the offset at the solution on the
        same problem with only the oldest N of the fixed keyframes held
        (``ba_schur.offset_newton``), so that the errors of the other fixed poses (earlier windows'
        estimates, made with an earlier offset) do not pull it: it is what the window's own data
        say. The returned poses and landmarks are the solution's; the step moves the estimate only.
    obs_weight : (o,) positive weight of each observation's robust cost (its information relative
        to a unit-weight one), or None (all 1; backend ``schur`` only otherwise). The chi-square
        test stays on the unweighted residuals.

    Landmarks without observations are returned unchanged. Raises InputError on malformed input.
    """
    T_w_c = np.asarray(T_w_c, dtype=float)
    if T_w_c.ndim != 3 or T_w_c.shape[1:] != (4, 4) or not np.all(np.isfinite(T_w_c)):
        raise InputError(f"bundle adjustment: T_w_c must be finite (k, 4, 4), got shape {T_w_c.shape}")
    n_kf = len(T_w_c)
    fixed = np.asarray(fixed)
    if fixed.shape != (n_kf,) or fixed.dtype != bool:
        raise InputError(f"bundle adjustment: fixed must be ({n_kf},) bool, got {fixed.shape} {fixed.dtype}")
    if not fixed.any():
        raise InputError("bundle adjustment: at least one keyframe must be fixed (gauge)")
    points_w = _as_array("points_w", points_w, (3,))
    obs_uv = _as_array("obs_uv", obs_uv, (2,))
    n_obs = len(obs_uv)
    obs_u_right = np.asarray(obs_u_right, dtype=float)
    if obs_u_right.shape != (n_obs,) or np.any(np.isinf(obs_u_right)):
        raise InputError(
            f"bundle adjustment: obs_u_right must be ({n_obs},) finite or NaN, got {obs_u_right.shape}"
        )
    obs_kf = _check_index("obs_kf", obs_kf, n_obs, n_kf, "keyframes")
    obs_pt = _check_index("obs_pt", obs_pt, n_obs, len(points_w), "landmarks")
    huber_px = _check_positive("huber_px", huber_px)
    sigma_px = _check_positive("sigma_px", sigma_px)
    obs_weight = _check_weights("bundle adjustment", "obs_weight", obs_weight, n_obs)
    if obs_weight is not None and backend != "schur":
        raise InputError("bundle adjustment: obs_weight needs backend 'schur'")
    if int(max_iters) < 0:
        raise InputError(f"bundle adjustment: max_iters must be >= 0, got {max_iters}")
    max_iters = int(max_iters)
    if backend not in BACKENDS:
        raise InputError(
            f"bundle adjustment: unknown backend {backend!r}; choose one of {', '.join(BACKENDS)}"
        )
    offset0 = float(disparity_offset_px)
    if not np.isfinite(offset0):
        raise InputError(
            f"bundle adjustment: disparity_offset_px must be finite, got {disparity_offset_px!r}"
        )
    offset_sigma = (
        None if disparity_offset_sigma_px is None
        else _check_positive("disparity_offset_sigma_px", disparity_offset_sigma_px)
    )

    stereo = np.isfinite(obs_u_right)
    offset_obs = stereo.copy()
    if disparity_offset_max_disparity_px is not None and offset_sigma is not None:
        if backend != "schur":
            raise InputError("bundle adjustment: disparity_offset_max_disparity_px needs backend 'schur'")
        with np.errstate(invalid="ignore"):
            offset_obs &= obs_uv[:, 0] - obs_u_right < float(disparity_offset_max_disparity_px)
    # the measurements corrected by the given offset; an estimated one adds its correction ``delta``
    meas = np.column_stack([obs_uv, np.where(stereo, obs_u_right - offset0, 0.0)])
    T_c_w = inv_T(T_w_c)
    R_cw, t_cw = T_c_w[:, :3, :3].copy(), T_c_w[:, :3, 3].copy()
    pts = points_w.copy()

    meas_T = meas.T
    prior_info = 0.0 if offset_sigma is None else 1.0 / offset_sigma**2

    def total_cost(R, t, p, delta):
        # every landmark in every keyframe (k * m columns; k <= ~10 here), then the observed pairs
        p_c = (np.matmul(R, p.T) + t[:, :, None])[obs_kf, :, obs_pt].T
        r, valid = residuals_soa(p_c, meas_T, stereo, cam)
        r[2] += delta * (offset_obs & valid)
        s = (r * r).sum(axis=0)
        cost = robust_cost_sq(s, valid, huber_px, None, obs_weight)
        return cost + 0.5 * prior_info * delta * delta, r.T, valid

    offset_fixed = None
    if offset_sigma is not None and disparity_offset_gauge_keyframes is not None:
        if backend != "schur":
            raise InputError("bundle adjustment: disparity_offset_gauge_keyframes needs backend 'schur'")
        g = int(disparity_offset_gauge_keyframes)
        if g < 1:
            raise InputError(f"bundle adjustment: disparity_offset_gauge_keyframes must be >= 1, got {g}")
        offset_fixed = fixed & (np.arange(n_kf) < g) if fixed[:g].all() else fixed
    cost0, _, _ = total_cost(R_cw, t_cw, pts, 0.0)
    delta, sigma = 0.0, offset_sigma
    estimate = 0.0
    # A landmark with a single observation carries no information on the poses (its residual can be
    # zeroed whatever the pose, so its Schur complement term vanishes); it is left out of the joint
    # problem and placed in closed form afterwards, which is the joint optimum for it.
    n_per_pt = np.bincount(obs_pt, minlength=len(pts))
    single = n_per_pt[obs_pt] == 1 if single_view_closed_form else np.zeros(n_obs, dtype=bool)
    core = ~single
    core_pts = np.flatnonzero(n_per_pt >= (2 if single_view_closed_form else 1))
    if n_obs == 0 or max_iters == 0:
        iters = 0
    elif core.any():
        remap = np.full(len(pts), -1, dtype=np.intp)
        remap[core_pts] = np.arange(len(core_pts))
        args = (fixed, obs_kf[core], remap[obs_pt[core]], meas[core], stereo[core], cam, huber_px, sigma_px)
        if backend == "schur":
            R_cw, t_cw, p_core, delta, est, sig, iters = _bundle_adjust_schur(
                R_cw, t_cw, pts[core_pts], *args, max_iters, offset_sigma, offset_obs[core], offset_fixed,
                None if obs_weight is None else obs_weight[core],
            )
        else:
            R_cw, t_cw, p_core, delta, sig, iters = _bundle_adjust_external(
                backend, R_cw, t_cw, pts[core_pts], *args, max_iters, offset_sigma
            )
            est = delta
        pts[core_pts] = p_core
        sigma = sig if sig is not None else sigma
        estimate = est if est is not None else estimate
    else:
        iters = 0
    if max_iters and single.any():
        o = np.flatnonzero(single)
        meas_o = meas[o].copy()
        meas_o[:, 2] -= delta * offset_obs[o]  # the estimated offset's correction (0 when held fixed)
        pts[obs_pt[o]] = _place_single_view(
            R_cw[obs_kf[o]], t_cw[obs_kf[o]], pts[obs_pt[o]], meas_o, stereo[o], cam
        )
    cost1, r, valid = total_cost(R_cw, t_cw, pts, delta)
    T_c_w = np.tile(np.eye(4), (n_kf, 1, 1))
    T_c_w[:, :3, :3], T_c_w[:, :3, 3] = R_cw, t_cw
    T_out = inv_T(T_c_w) if iters else T_w_c.copy()
    T_out[fixed] = T_w_c[fixed]  # bit-exact
    log.debug(
        "BA %s: %d kf, %d pts, %d obs, cost %.4g -> %.4g in %d it",
        backend,
        n_kf,
        len(pts),
        n_obs,
        cost0,
        cost1,
        iters,
    )
    return BAResult(
        T_w_c=T_out,
        points_w=pts,
        inlier=chi2_inliers(r, valid, stereo, sigma_px),
        cost_initial=cost0,
        cost_final=cost1,
        iterations=int(iters),
        disparity_offset_px=offset0 + float(estimate),  # 0 when held fixed
        disparity_offset_sigma_px=None if offset_sigma is None else float(sigma),
    )


def refine_pose(
    T_w_c: np.ndarray,
    points_w: np.ndarray,
    uv: np.ndarray,
    u_right: np.ndarray | None,
    cam: StereoCamera,
    huber_px: float = 1.0,
    max_iters: int = 10,
    *,
    sigma_px: float = 1.0,
    weight: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Motion-only refinement of one camera pose against fixed landmarks (same error model as BA).

    T_w_c : (4, 4) initial pose, camera -> world. points_w : (n, 3). uv : (n, 2) left pixels.
    u_right : (n,) right-image u (NaN for mono rows) or None (all mono).
    Returns the refined ``T_w_c`` (4, 4) and ``inlier`` (n,) bool (chi-square test at the solution).
    Two rounds: Huber LM on all points, then on the chi-square inliers of the first round.
    ``weight`` (n,): positive weight of each point's robust cost, or None (all 1); the chi-square
    test stays on the unweighted residuals.
    """
    T_w_c = np.asarray(T_w_c, dtype=float)
    if T_w_c.shape != (4, 4) or not np.all(np.isfinite(T_w_c)):
        raise InputError(f"pose refinement: T_w_c must be a finite (4, 4) matrix, got shape {T_w_c.shape}")
    points_w = _as_array("points_w", points_w, (3,))
    uv = _as_array("uv", uv, (2,))
    n = len(uv)
    if len(points_w) != n:
        raise InputError(f"pose refinement: points_w has {len(points_w)} rows but uv has {n}")
    if u_right is None:
        u_right = np.full(n, np.nan)
    u_right = np.asarray(u_right, dtype=float)
    if u_right.shape != (n,) or np.any(np.isinf(u_right)):
        raise InputError(f"pose refinement: u_right must be ({n},) finite or NaN, got {u_right.shape}")
    huber_px = _check_positive("huber_px", huber_px)
    sigma_px = _check_positive("sigma_px", sigma_px)
    weight = _check_weights("pose refinement", "weight", weight, n)
    stereo = np.isfinite(u_right)
    meas = np.column_stack([uv, np.where(stereo, u_right, 0.0)])
    T_c_w = inv_T(T_w_c[None])[0]
    R, t = T_c_w[:3, :3].copy(), T_c_w[:3, 3].copy()
    from vo.backend.ba_schur import lm_pose

    max_iters = int(max_iters)
    it1, _ = _split_iters(max_iters)
    pts_T = np.ascontiguousarray(points_w.T)
    meas_T = np.ascontiguousarray(meas.T)
    args = (pts_T, meas_T, stereo, cam, huber_px)

    def inliers(R, t):
        r, valid = residuals_soa(R @ pts_T + t[:, None], meas_T, stereo, cam)
        return chi2_inliers(r.T, valid, stereo, sigma_px), valid

    _, use = inliers(R, t)
    tol = REFINE_FUNCTION_TOLERANCE
    R, t, n1, lam, converged = lm_pose(R, t, *args, use, it1, INITIAL_DAMPING, tol, weight)
    inl, _ = inliers(R, t)
    if max_iters - n1 > 0 and (np.any(use & ~inl) or not converged) and inl.sum() >= 3:
        R, t, _, _, _ = lm_pose(R, t, *args, inl, max_iters - n1, lam, tol, weight)
        inl, _ = inliers(R, t)
    T_c_w = np.eye(4)
    T_c_w[:3, :3], T_c_w[:3, 3] = R, t
    return inv_T(T_c_w[None])[0], inl
