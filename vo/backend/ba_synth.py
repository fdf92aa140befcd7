"""Synthetic bundle-adjustment windows with known answers, for tests and ``benchmarks/bench_ba.py``.

A KITTI-like rectified stereo rig drives forward along its z axis with a slow yaw; landmarks are
drawn in the view of one keyframe (depth 3..40 m by default) and observed by a run of 2..6 consecutive
keyframes that see them inside the image. Observations get Gaussian pixel noise, a fraction become
gross outliers, a fraction lose their right-image measurement (mono), and the initial guess is the
ground truth perturbed by given amounts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vo.backend.ba import StereoCamera
from vo.geometry import inv_T, make_T, so3_exp

KITTI_LIKE_CAMERA = StereoCamera(fx=718.856, fy=718.856, cx=607.19, cy=185.22, baseline_m=0.537)
KITTI_LIKE_SIZE_PX = (1241, 376)


@dataclass(frozen=True)
class SyntheticWindow:
    """Ground truth, measurements and a perturbed initial guess of one BA window."""

    cam: StereoCamera
    T_w_c_true: np.ndarray  # (k, 4, 4)
    points_w_true: np.ndarray  # (m, 3)
    T_w_c_init: np.ndarray  # (k, 4, 4); fixed keyframes equal the truth
    points_w_init: np.ndarray  # (m, 3)
    fixed: np.ndarray  # (k,) bool
    obs_kf: np.ndarray  # (o,) int
    obs_pt: np.ndarray  # (o,) int
    obs_uv: np.ndarray  # (o, 2)
    obs_u_right: np.ndarray  # (o,), NaN for mono
    outlier: np.ndarray  # (o,) bool, the observations made gross outliers


def perturb_pose(T: np.ndarray, rng: np.random.Generator, sigma_m: float, sigma_rad: float) -> np.ndarray:
    """``T`` (4, 4) composed with a random rotation (sigma_rad per axis) and translation (sigma_m)."""
    dT = make_T(so3_exp(rng.normal(0.0, sigma_rad, 3)), rng.normal(0.0, sigma_m, 3))
    return T @ dT


def make_window(
    rng: np.random.Generator,
    n_kf: int = 7,
    n_points: int = 1000,
    max_obs_per_point: int = 6,
    noise_px: float = 0.5,
    outlier_frac: float = 0.05,
    outlier_px: tuple[float, float] = (8.0, 40.0),
    mono_frac: float = 0.1,
    n_fixed: int = 2,
    pose_sigma_m: float = 0.05,
    pose_sigma_deg: float = 0.5,
    point_sigma_m: float = 0.1,
    kf_spacing_m: float = 1.0,
    cam: StereoCamera = KITTI_LIKE_CAMERA,
    size_px: tuple[int, int] = KITTI_LIKE_SIZE_PX,
    disparity_offset_px: float = 0.0,
    depth_range_m: tuple[float, float] = (3.0, 40.0),
) -> SyntheticWindow:
    """Draw one window; every landmark has at least two observations.

    ``disparity_offset_px``: the rig's disparity offset, added to every measured right-image u (so
    every measured disparity is that much too small, as ``vo.backend.ba`` models it)."""
    w_px, h_px = size_px
    T_true = np.empty((n_kf, 4, 4))
    for i in range(n_kf):
        yaw = 0.02 * i + rng.normal(0.0, 0.003)
        R = so3_exp([rng.normal(0.0, 0.003), yaw, rng.normal(0.0, 0.003)])
        T_true[i] = make_T(R, [0.3 * np.sin(0.2 * i), rng.normal(0.0, 0.02), kf_spacing_m * i])
    T_c_w = inv_T(T_true)
    pts, kfs, ptids, uvr = [], [], [], []
    j = 0
    while j < n_points:
        first = int(rng.integers(0, n_kf - 1))
        n_obs = int(rng.integers(2, max_obs_per_point + 1))
        last = min(n_kf, first + n_obs)
        anchor = int(rng.integers(first, last))
        z = rng.uniform(*depth_range_m)
        u, v = rng.uniform(20, w_px - 20), rng.uniform(20, h_px - 20)
        p_c = np.array([(u - cam.cx) * z / cam.fx, (v - cam.cy) * z / cam.fy, z])
        p_w = T_true[anchor, :3, :3] @ p_c + T_true[anchor, :3, 3]
        seen = []
        for k in range(first, last):
            q = T_c_w[k, :3, :3] @ p_w + T_c_w[k, :3, 3]
            if q[2] < 1.0:
                continue
            proj = cam.project(q[None])[0]
            if 0 <= proj[0] < w_px and 0 <= proj[1] < h_px and 0 <= proj[2] < w_px:
                seen.append((k, proj))
        if len(seen) < 2:
            continue
        pts.append(p_w)
        for k, proj in seen:
            kfs.append(k)
            ptids.append(j)
            uvr.append(proj)
        j += 1
    uvr = np.array(uvr) + rng.normal(0.0, noise_px, (len(uvr), 3))
    n_o = len(uvr)
    outlier = rng.random(n_o) < outlier_frac
    n_out = int(outlier.sum())
    mag = rng.uniform(*outlier_px, n_out)
    ang = rng.uniform(0.0, 2 * np.pi, n_out)
    shift = np.column_stack([mag * np.cos(ang), mag * np.sin(ang)])
    uvr[outlier, :2] += shift
    uvr[outlier, 2] += shift[:, 0] + rng.normal(0.0, 2.0, n_out)
    u_right = uvr[:, 2] + disparity_offset_px
    u_right[rng.random(n_o) < mono_frac] = np.nan
    fixed = np.zeros(n_kf, dtype=bool)
    fixed[:n_fixed] = True
    T_init = T_true.copy()
    for i in np.flatnonzero(~fixed):
        T_init[i] = perturb_pose(T_true[i], rng, pose_sigma_m, np.deg2rad(pose_sigma_deg))
    pts = np.array(pts)
    return SyntheticWindow(
        cam=cam,
        T_w_c_true=T_true,
        points_w_true=pts,
        T_w_c_init=T_init,
        points_w_init=pts + rng.normal(0.0, point_sigma_m, pts.shape),
        fixed=fixed,
        obs_kf=np.array(kfs, dtype=np.intp),
        obs_pt=np.array(ptids, dtype=np.intp),
        obs_uv=uvr[:, :2].copy(),
        obs_u_right=u_right,
        outlier=outlier,
    )


def pose_errors(T_est: np.ndarray, T_true: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-pose translation error (m) and rotation error (rad) between two stacks (k, 4, 4)."""
    E = inv_T(T_true) @ T_est
    t_err = np.linalg.norm(E[:, :3, 3], axis=1)
    c = (np.einsum("kii->k", E[:, :3, :3]) - 1.0) / 2.0
    return t_err, np.arccos(np.clip(c, -1.0, 1.0))


def dense_normal_equations(w: SyntheticWindow, R_cw, t_cw, pts, meas, stereo, huber_px=1.0, offset=None):
    """``J^T W J`` and ``J^T W r`` of window ``w``'s observations at ``(R_cw, t_cw, pts)``, dense, from
    the analytic Jacobians of ``vo.backend.ba.stereo_residuals`` (checked against finite differences
    in tests/test_ba.py), with the IRLS Huber weights: parameters are the free poses (6 each, left
    increments), then the landmarks (3 each), then, with ``offset = (delta, J_delta, info)``, the
    disparity offset: ``delta`` added to every stereo residual's third row, ``J_delta`` (o, 3) its
    column (the caller's derivative) and a prior row ``sqrt(info) * delta``. For tests of the
    optimiser's sparse blocks; O(params^2) memory."""
    from vo.backend.ba import huber_weight, stereo_residuals

    r, valid, Jp, Jl = stereo_residuals(
        R_cw[w.obs_kf], t_cw[w.obs_kf], pts[w.obs_pt], meas, stereo, w.cam, True
    )
    if offset is not None:
        r[:, 2] += offset[0] * (stereo & valid)
    sw = np.sqrt(huber_weight(np.einsum("oi,oi->o", r, r), huber_px))
    free = np.flatnonzero(~w.fixed)
    nf, m = len(free), len(pts)
    n_par = 6 * nf + 3 * m + (offset is not None)
    J = np.zeros((3 * len(r) + (offset is not None), n_par))
    for o in range(len(r)):
        rows = slice(3 * o, 3 * o + 3)
        f = np.flatnonzero(free == w.obs_kf[o])
        if f.size:
            J[rows, 6 * f[0] : 6 * f[0] + 6] = Jp[o] * sw[o]
        J[rows, 6 * nf + 3 * w.obs_pt[o] : 6 * nf + 3 * w.obs_pt[o] + 3] = Jl[o] * sw[o]
        if offset is not None:
            J[rows, -1] = offset[1][o] * sw[o]
    rw = (r * sw[:, None]).reshape(-1)
    if offset is not None:
        rw = np.append(rw, np.sqrt(offset[2]) * offset[0])
        J[-1, -1] = np.sqrt(offset[2])  # the prior's row
    return J.T @ J, J.T @ rw
