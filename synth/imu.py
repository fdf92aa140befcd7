"""The IMU: exact readings from the trajectory's analytic derivatives, optional seeded noise, and an
integrator that turns readings back into a trajectory (the check that they are exact).

Frames and signs (docs/export.md): the world W is z up with gravity ``g_W = (0, 0, -g)``; the IMU
frame S is mounted at ``T_body_imu`` in the body. The gyroscope reads the angular velocity of S in S
(``R_WS^T dR_WS/dt = hat(omega_S)``); the accelerometer reads the specific force in S,
``f_S = R_WS^T (a_W - g_W)``, so an IMU at rest with z up reads ``(0, 0, +g)``.

Noise (Kalibr's continuous-time model, every term off by default): each reading is
``true + bias + white``, the white noise drawn per sample with standard deviation
``noise_density / sqrt(dt)``, the bias starting at its configured value and walking by
``random_walk * sqrt(dt)`` per sample. One generator, ``default_rng([seed, STREAM_IMU])``, draws in a
fixed order (gyroscope white noise, gyroscope walk, accelerometer white noise, accelerometer walk),
so the same scene and seed give the same readings.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from synth.scene import ImuSpec
from synth.trajectory import Kinematics

STREAM_IMU = 4
"""Seed stream of the IMU noise (``default_rng([seed, STREAM_IMU])``)."""


def gravity_world(gravity_mps2: float) -> np.ndarray:
    """Gravity in the world frame: ``(0, 0, -g)`` (world z up)."""
    return np.array([0.0, 0.0, -float(gravity_mps2)])


def sample_times_s(start_s: float, end_s: float, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Sample indices ``k`` (int64) and times ``k / rate_hz`` covering [start_s, end_s]."""
    k0 = int(np.ceil(start_s * rate_hz - 1e-9))
    k1 = int(np.floor(end_s * rate_hz + 1e-9))
    k = np.arange(k0, k1 + 1, dtype=np.int64)
    return k, k / float(rate_hz)


def specific_force(kin: Kinematics, gravity_mps2: float) -> np.ndarray:
    """(n, 3) accelerometer reading ``R_WS^T (a_W - g_W)`` of a frame with kinematics ``kin``."""
    R = kin.T_world_frame[:, :3, :3]
    return np.einsum("nji,nj->ni", R, kin.accel_world_mps2 - gravity_world(gravity_mps2))


@dataclass(frozen=True)
class ImuReadings:
    """IMU samples at ``times_s`` (n,): ``gyro_rad_s`` and ``accel_mps2`` (n, 3) as the sensor reads
    them (bias and noise included), the biases ``gyro_bias_rad_s`` and ``accel_bias_mps2`` (n, 3) in
    them, and ``kinematics``, the exact motion of the IMU frame (its ground truth)."""

    times_s: np.ndarray
    gyro_rad_s: np.ndarray
    accel_mps2: np.ndarray
    gyro_bias_rad_s: np.ndarray
    accel_bias_mps2: np.ndarray
    kinematics: Kinematics


def simulate_imu(trajectory, spec: ImuSpec, times_s: np.ndarray, seed: int) -> ImuReadings:
    """Readings of the IMU ``spec`` carried along ``trajectory`` at ``times_s`` (uniform at
    ``spec.rate_hz`` for the noise to follow Kalibr's discretisation); noise seeded by ``seed``."""
    t = np.asarray(times_s, dtype=float)
    kin = trajectory.kinematics_at(t).at_mount(spec.T_body_imu)
    gyro = kin.omega_frame_rad_s.copy()
    accel = specific_force(kin, spec.gravity_mps2)
    n = len(t)
    b_g = np.tile(np.asarray(spec.gyroscope_bias_rad_s, dtype=float), (n, 1))
    b_a = np.tile(np.asarray(spec.accelerometer_bias_mps2, dtype=float), (n, 1))
    if spec.noisy:
        rng = np.random.default_rng([int(seed), STREAM_IMU])
        dt = 1.0 / spec.rate_hz
        white_g = rng.standard_normal((n, 3)) * (spec.gyroscope_noise_density / np.sqrt(dt))
        walk_g = rng.standard_normal((n - 1, 3)) * (spec.gyroscope_random_walk * np.sqrt(dt))
        white_a = rng.standard_normal((n, 3)) * (spec.accelerometer_noise_density / np.sqrt(dt))
        walk_a = rng.standard_normal((n - 1, 3)) * (spec.accelerometer_random_walk * np.sqrt(dt))
        b_g[1:] += np.cumsum(walk_g, axis=0)
        b_a[1:] += np.cumsum(walk_a, axis=0)
        gyro += b_g + white_g
        accel += b_a + white_a
    return ImuReadings(t, gyro, accel, b_g, b_a, kin)


# --------------------------------------------------------------------------------------------------
# Integration (dead reckoning from an initial state)


def _midpoints(times_s: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Values at the midpoints of consecutive samples by cubic Lagrange interpolation through the
    four nearest samples (one-sided at the ends): accurate to O(dt^4) on smooth signals."""
    t = np.asarray(times_s, dtype=float)
    n = len(t)
    tm = 0.5 * (t[:-1] + t[1:])
    if n < 4:
        return 0.5 * (values[:-1] + values[1:])
    j0 = np.clip(np.arange(n - 1) - 1, 0, n - 4)
    idx = j0[:, None] + np.arange(4)[None, :]  # (n-1, 4)
    nodes = t[idx]
    w = np.ones((n - 1, 4))
    for a in range(4):
        for b in range(4):
            if a != b:
                w[:, a] *= (tm - nodes[:, b]) / (nodes[:, a] - nodes[:, b])
    return np.einsum("ka,kad->kd", w, values[idx])


def _quat_mul(q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Hamilton product of quaternions (w, x, y, z)."""
    w0, x0, y0, z0 = q
    w1, x1, y1, z1 = r
    return np.array([
        w0 * w1 - x0 * x1 - y0 * y1 - z0 * z1,
        w0 * x1 + x0 * w1 + y0 * z1 - z0 * y1,
        w0 * y1 - x0 * z1 + y0 * w1 + z0 * x1,
        w0 * z1 + x0 * y1 - y0 * x1 + z0 * w1,
    ])


def _quat_to_R(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def integrate_imu(
    times_s: np.ndarray,
    gyro_rad_s: np.ndarray,
    accel_mps2: np.ndarray,
    R_W_S0: np.ndarray,
    p_W_S0: np.ndarray,
    v_W_S0: np.ndarray,
    gravity_mps2: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Dead-reckon IMU readings from an initial state: rotations (n, 3, 3) ``R_W_S``, positions and
    velocities (n, 3) at ``times_s``.

    Classic fourth-order Runge-Kutta on ``dq/dt = q * (0, omega) / 2``, ``dv/dt = R(q) f + g_W``,
    ``dp/dt = v``, with the readings at the half steps interpolated by cubics through the four
    nearest samples (``_midpoints``), so the whole scheme is O(dt^4) on smooth motion; the quaternion
    is renormalised after each step.
    """
    from vo.geometry import quat_xyzw_from_R

    t = np.asarray(times_s, dtype=float)
    w = np.asarray(gyro_rad_s, dtype=float)
    f = np.asarray(accel_mps2, dtype=float)
    w_mid, f_mid = _midpoints(t, w), _midpoints(t, f)
    g = gravity_world(gravity_mps2)
    q_xyzw = quat_xyzw_from_R(np.asarray(R_W_S0, dtype=float))
    q = np.array([q_xyzw[3], *q_xyzw[:3]])
    p = np.asarray(p_W_S0, dtype=float).copy()
    v = np.asarray(v_W_S0, dtype=float).copy()
    n = len(t)
    R_out = np.empty((n, 3, 3))
    p_out = np.empty((n, 3))
    v_out = np.empty((n, 3))
    R_out[0], p_out[0], v_out[0] = _quat_to_R(q), p, v

    def deriv(q, v, omega, force):
        dq = 0.5 * _quat_mul(q, np.array([0.0, *omega]))
        return dq, _quat_to_R(q) @ force + g, v

    for k in range(n - 1):
        h = t[k + 1] - t[k]
        k1 = deriv(q, v, w[k], f[k])
        q2, v2 = q + 0.5 * h * k1[0], v + 0.5 * h * k1[1]
        k2 = deriv(q2, v2, w_mid[k], f_mid[k])
        q3, v3 = q + 0.5 * h * k2[0], v + 0.5 * h * k2[1]
        k3 = deriv(q3, v3, w_mid[k], f_mid[k])
        q4, v4 = q + h * k3[0], v + h * k3[1]
        k4 = deriv(q4, v4, w[k + 1], f[k + 1])
        q = q + h / 6.0 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        v_next = v + h / 6.0 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        p = p + h / 6.0 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
        v = v_next
        q = q / np.linalg.norm(q)
        R_out[k + 1], p_out[k + 1], v_out[k + 1] = _quat_to_R(q), p, v
    return R_out, p_out, v_out
