"""Rigid-body maths used everywhere: SE(3) as 4x4 matrices, SO(3) exp/log, quaternions.

Conventions (CONTRACT.md): ``T_a_b`` maps points from frame b into frame a, ``p_a = T_a_b @ p_b``.
Quaternions are ``quat_xyzw`` (TUM order) unless a name says otherwise.
"""

from __future__ import annotations

import numpy as np


def make_T(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """4x4 transform from a 3x3 rotation and a 3-vector translation."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(t, dtype=float).reshape(3)
    return T


def inv_T(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform (or a stack of them, shape (..., 4, 4)) without a general inverse."""
    T = np.asarray(T, dtype=float)
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    out = np.zeros_like(T)
    Rt = np.swapaxes(R, -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, t)
    out[..., 3, 3] = 1.0
    return out


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply ``T`` (4x4) to ``points`` of shape (n, 3)."""
    points = np.asarray(points, dtype=float)
    return points @ T[:3, :3].T + T[:3, 3]


def hat(w: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrix of a 3-vector: ``hat(w) @ v == cross(w, v)``."""
    wx, wy, wz = np.asarray(w, dtype=float).reshape(3)
    return np.array([[0.0, -wz, wy], [wz, 0.0, -wx], [-wy, wx, 0.0]])


def so3_exp(rotvec: np.ndarray) -> np.ndarray:
    """Rotation matrix of a rotation vector (axis * angle, radians), Rodrigues' formula."""
    w = np.asarray(rotvec, dtype=float).reshape(3)
    theta = float(np.linalg.norm(w))
    K = hat(w)
    if theta < 1e-8:
        return np.eye(3) + K + 0.5 * K @ K
    return np.eye(3) + np.sin(theta) / theta * K + (1.0 - np.cos(theta)) / theta**2 * K @ K


def so3_log(R: np.ndarray) -> np.ndarray:
    """Rotation vector (axis * angle) of a rotation matrix; robust near 0 and pi."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(np.asarray(R, dtype=float)).as_rotvec()


def so3_left_jacobian(w: np.ndarray) -> np.ndarray:
    """Left Jacobians (n, 3, 3) of SO(3) at rotation vectors ``w`` (n, 3): the translation of ``exp``
    of a twist ``(w, rho)`` is ``J(w) rho``, and a rotation vector's increment moves the rotation by
    ``J(w)`` times it (the BA backends' pose Jacobians)."""
    theta2 = np.einsum("ni,ni->n", w, w)
    theta = np.sqrt(theta2)
    small = theta < 1e-5
    ts = np.where(small, 1.0, theta)
    a = np.where(small, 0.5 - theta2 / 24.0, (1.0 - np.cos(ts)) / (ts * ts))
    b = np.where(small, 1.0 / 6.0 - theta2 / 120.0, (ts - np.sin(ts)) / (ts**3))
    K = np.zeros((len(w), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = w[:, 2], -w[:, 1], w[:, 0]
    return np.eye(3) + a[:, None, None] * K + b[:, None, None] * (K @ K)


def se3_power(T: np.ndarray, r: float) -> np.ndarray:
    """``T^r`` of a rigid transform (4, 4): ``exp(r log T)``, the same screw motion scaled by ``r``
    (``r = 2``: ``T @ T``; ``r = 0.5``: the transform that applied twice gives ``T``). Rotations below
    pi."""
    T = np.asarray(T, dtype=float)
    w = so3_log(T[:3, :3])
    rho = np.linalg.solve(so3_left_jacobian(w[None])[0], T[:3, 3])
    out = np.eye(4)
    out[:3, :3] = so3_exp(r * w)
    out[:3, 3] = so3_left_jacobian(r * w[None])[0] @ (r * rho)
    return out


def rotation_angle(R: np.ndarray) -> float:
    """Angle in radians of a rotation matrix, as evo computes it (arccos of (trace - 1) / 2, clipped)."""
    c = (np.trace(R) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


def quat_xyzw_from_R(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) of a rotation matrix, with w >= 0."""
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(np.asarray(R, dtype=float)).as_quat()  # scipy order: x, y, z, w
    return -q if q[3] < 0 else q


def R_from_quat_xyzw(q_xyzw: np.ndarray) -> np.ndarray:
    """Rotation matrix of a quaternion (x, y, z, w); the quaternion is normalised first."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(np.asarray(q_xyzw, dtype=float)).as_matrix()


def is_rotation(R: np.ndarray, tol: float = 1e-6) -> bool:
    """True when ``R`` is orthonormal with determinant +1 to within ``tol``."""
    R = np.asarray(R, dtype=float)
    return bool(
        R.shape == (3, 3)
        and np.all(np.isfinite(R))
        and np.abs(R @ R.T - np.eye(3)).max() <= tol
        and abs(np.linalg.det(R) - 1.0) <= tol
    )


def nearest_rigid(T: np.ndarray) -> np.ndarray:
    """``T`` with its rotation block projected onto SO(3) (SVD), so that round-off from repeated
    composition and from the optimiser cannot accumulate into a scale (which ``inv_T`` would hide)."""
    U, _, Vt = np.linalg.svd(T[:3, :3])
    R = U @ Vt
    if np.linalg.det(R) < 0:
        R = U @ np.diag([1.0, 1.0, -1.0]) @ Vt
    out = np.array(T, dtype=float, copy=True)
    out[:3, :3] = R
    out[3] = (0.0, 0.0, 0.0, 1.0)
    return out
