"""Smooth, exact body trajectories: a vehicle along a street path and a hand-held 6-DoF device.

Both give ``pose_at(t_s) -> (4, 4) T_world_body`` for any time, also sub-frame times, slightly before
t = 0 and after the end (motion blur renders poses around each frame time). Body frame: x forward,
y left, z up; world z up.

Vehicle: the waypoints are the corners of a polyline; the path is a cubic B-spline whose control
points lie evenly along that polyline (about 2.8 ``corner_radius_m`` apart), so straight streets stay
exactly straight and corners are rounded with continuous curvature (C2). The path is parametrised by
arc length, and the distance travelled ``s(t)`` follows the speed profile: constant speeds joined by
smootherstep ramps (6x^5 - 15x^4 + 10x^3 of time), so velocity, acceleration and jerk are continuous,
and a stop holds velocity at exactly zero (so does an optional standstill at the start). Heading
is the path tangent; optional pitch follows the longitudinal acceleration (a car's nose dives when
braking). Outside [0, length] the path continues straight along its end tangents.

Hand-held: every position axis and every roll/pitch/yaw angle is a sum of ``harmonics`` sines with
seeded phases and incommensurate frequencies, so the motion is infinitely smooth and never repeats
exactly within a sequence.

Derivatives: ``kinematics_at(times_s)`` gives, besides the poses, the body's velocity and
acceleration in the world and its angular velocity and angular acceleration in the body frame, all
analytic (no finite differences): the vehicle's from the spline's derivatives in its parameter
(curvature and its derivative along the arc length) and the speed profile's jerk and snap, the
hand-held's from the sines' derivatives. ``Kinematics.at_mount`` moves them to a rigidly mounted
sensor (the IMU, ``synth.imu``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from vo.errors import InputError

_SEED_STREAM_TRAJECTORY = 2


def _smootherstep(x: np.ndarray) -> np.ndarray:
    return x * x * x * (x * (6.0 * x - 15.0) + 10.0)


def _smootherstep_integral(x: np.ndarray) -> np.ndarray:
    return x**4 * (x * (x - 3.0) + 2.5)


def _smootherstep_derivative(x: np.ndarray) -> np.ndarray:
    return 30.0 * x * x * (x - 1.0) ** 2


def _smootherstep_second_derivative(x: np.ndarray) -> np.ndarray:
    return 60.0 * x * (x - 1.0) * (2.0 * x - 1.0)


def _smootherstep_third_derivative(x: np.ndarray) -> np.ndarray:
    return 60.0 * (6.0 * x * x - 6.0 * x + 1.0)


def _zyx_body_rates(
    angles: np.ndarray, rates: np.ndarray, accels: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Body-frame angular velocity and its time derivative of ``R = Rz(yaw) Ry(pitch) Rx(roll)``.

    ``angles``, ``rates``, ``accels``: (n, 3) roll, pitch, yaw and their first and second time
    derivatives. ``omega_body`` is defined by ``R^T dR/dt = hat(omega_body)``:
    ``(droll - dyaw sp, dpitch cr + dyaw sr cp, -dpitch sr + dyaw cr cp)``.
    """
    r, p = angles[:, 0], angles[:, 1]
    dr, dp, dy = rates[:, 0], rates[:, 1], rates[:, 2]
    ddr, ddp, ddy = accels[:, 0], accels[:, 1], accels[:, 2]
    cr, sr, cp, sp = np.cos(r), np.sin(r), np.cos(p), np.sin(p)
    omega = np.stack([dr - dy * sp, dp * cr + dy * sr * cp, -dp * sr + dy * cr * cp], axis=1)
    omega_dot = np.stack([
        ddr - ddy * sp - dy * cp * dp,
        ddp * cr - dp * sr * dr + ddy * sr * cp + dy * (cr * dr * cp - sr * sp * dp),
        -ddp * sr - dp * cr * dr + ddy * cr * cp - dy * (sr * dr * cp + cr * sp * dp),
    ], axis=1)
    return omega, omega_dot


@dataclass(frozen=True)
class Kinematics:
    """Pose and its analytic derivatives of a rigid frame at ``n`` times.

    ``T_world_frame`` (n, 4, 4); ``velocity_world_mps`` and ``accel_world_mps2`` (n, 3): the frame
    origin's velocity and acceleration in world axes; ``omega_frame_rad_s`` and
    ``omega_dot_frame_rad_s2`` (n, 3): angular velocity and its time derivative in the frame's own
    axes (``R^T dR/dt = hat(omega)``).
    """

    times_s: np.ndarray
    T_world_frame: np.ndarray
    velocity_world_mps: np.ndarray
    accel_world_mps2: np.ndarray
    omega_frame_rad_s: np.ndarray
    omega_dot_frame_rad_s2: np.ndarray

    def at_mount(self, T_frame_sensor: np.ndarray) -> Kinematics:
        """The kinematics of a sensor rigidly mounted at ``T_frame_sensor`` (4, 4) in this frame.

        With lever arm ``l`` (the sensor origin in this frame) and ``R = R_world_frame``:
        ``v_s = v + R (omega x l)``, ``a_s = a + R (omega_dot x l + omega x (omega x l))``,
        ``omega_s = R_frame_sensor^T omega`` (and the same for ``omega_dot``).
        """
        T_fs = np.asarray(T_frame_sensor, dtype=float)
        R_fs, lever = T_fs[:3, :3], T_fs[:3, 3]
        R_wf = self.T_world_frame[:, :3, :3]
        w, dw = self.omega_frame_rad_s, self.omega_dot_frame_rad_s2
        w_x_l = np.cross(w, lever)
        v = self.velocity_world_mps + np.einsum("nij,nj->ni", R_wf, w_x_l)
        a_rel = np.cross(dw, lever) + np.cross(w, w_x_l)
        a = self.accel_world_mps2 + np.einsum("nij,nj->ni", R_wf, a_rel)
        return Kinematics(self.times_s, self.T_world_frame @ T_fs, v, a, w @ R_fs, dw @ R_fs)


def _rot_zyx(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """(n, 3, 3) rotations Rz(yaw) @ Ry(pitch) @ Rx(roll), angles in radians."""
    cy, sy = np.cos(yaw), np.sin(yaw)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cr, sr = np.cos(roll), np.sin(roll)
    R = np.empty((len(yaw), 3, 3))
    R[:, 0, 0] = cy * cp
    R[:, 0, 1] = cy * sp * sr - sy * cr
    R[:, 0, 2] = cy * sp * cr + sy * sr
    R[:, 1, 0] = sy * cp
    R[:, 1, 1] = sy * sp * sr + cy * cr
    R[:, 1, 2] = sy * sp * cr - cy * sr
    R[:, 2, 0] = -sp
    R[:, 2, 1] = cp * sr
    R[:, 2, 2] = cp * cr
    return R


class Trajectory:
    """Base of the trajectories: ``duration_s`` and poses of the body in the world."""

    duration_s: float

    def poses_at(self, times_s: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def pose_at(self, t_s: float) -> np.ndarray:
        """(4, 4) ``T_world_body`` at time ``t_s`` (seconds from the first frame)."""
        return self.poses_at(np.array([float(t_s)]))[0]

    def positions_at(self, times_s: np.ndarray) -> np.ndarray:
        return self.poses_at(times_s)[:, :3, 3]

    def kinematics_at(self, times_s: np.ndarray) -> Kinematics:  # pragma: no cover - abstract
        """Poses of the body and their analytic derivatives at ``times_s`` (see ``Kinematics``)."""
        raise NotImplementedError(f"{type(self).__name__} has no analytic derivatives")


# --------------------------------------------------------------------------------------------------
# Vehicle


@dataclass(frozen=True)
class _Ramp:
    """One piece of the speed profile: speed goes from v0 to v1 over [t0, t0 + T] (v0 == v1: cruise)."""

    t0: float
    T: float
    s0: float
    v0: float
    v1: float


class StreetPath:
    """A C2 planar path through rounded polyline corners, parametrised by arc length (metres)."""

    def __init__(self, waypoints_m: np.ndarray, corner_radius_m: float):
        from scipy.interpolate import BSpline, CubicSpline

        wp = np.asarray(waypoints_m, dtype=float)
        self.waypoints_m = wp
        # With control points d apart, a cubic B-spline turns a 90 degree corner with a smallest
        # radius of curvature of d / (2 sqrt 2): space them so that radius is corner_radius_m.
        spacing = max(2.0 * math.sqrt(2.0) * float(corner_radius_m), 0.5)
        ctrl = [wp[0]]
        for a, b in zip(wp[:-1], wp[1:], strict=True):
            n = max(1, int(math.ceil(np.linalg.norm(b - a) / spacing)))
            ctrl.extend(a + (b - a) * (k / n) for k in range(1, n + 1))
        # Two extra collinear points at each end keep the clamped spline straight (zero curvature)
        # at its ends, so the straight continuation outside [0, length] stays C2.
        d0 = (wp[1] - wp[0]) / np.linalg.norm(wp[1] - wp[0])
        d1 = (wp[-1] - wp[-2]) / np.linalg.norm(wp[-1] - wp[-2])
        ctrl = np.array(ctrl)
        step = min(
            spacing,
            0.25 * float(np.linalg.norm(wp[1] - wp[0])),
            0.25 * float(np.linalg.norm(wp[-1] - wp[-2])),
        )
        ctrl = np.vstack([ctrl[:1], ctrl[:1] + d0 * step, ctrl[1:-1], ctrl[-1:] - d1 * step, ctrl[-1:]])
        n_ctrl = len(ctrl)
        k = 3
        inner = np.arange(1, n_ctrl - k, dtype=float)
        knots = np.concatenate([np.zeros(k + 1), inner, np.full(k + 1, float(n_ctrl - k))])
        self._spline = BSpline(knots, ctrl, k)
        u_max = float(n_ctrl - k)
        # Arc length s(u) by Gauss-Legendre quadrature on a fine grid, then its inverse u(s).
        u_grid = np.linspace(0.0, u_max, int(u_max * 40) + 1)
        xg, wg = np.polynomial.legendre.leggauss(5)
        a, b = u_grid[:-1], u_grid[1:]
        mid, half = 0.5 * (a + b), 0.5 * (b - a)
        uq = mid[:, None] + half[:, None] * xg[None, :]
        speed = np.linalg.norm(self._spline.derivative()(uq.ravel()), axis=1).reshape(uq.shape)
        seg = (speed * wg[None, :]).sum(axis=1) * half
        s_grid = np.concatenate([[0.0], np.cumsum(seg)])
        self.length_m = float(s_grid[-1])
        self._u_grid, self._s_grid = u_grid, s_grid
        self._gauss = (xg, wg)
        self._u_of_s = CubicSpline(s_grid, u_grid)
        self._d1 = self._spline.derivative(1)
        self._d2 = self._spline.derivative(2)
        self._d3 = self._spline.derivative(3)
        p0, p1 = self._spline(0.0), self._spline(u_max)
        self._start, self._end = np.asarray(p0), np.asarray(p1)
        t0, t1 = self._d1(0.0), self._d1(u_max)
        self._t_start = t0 / np.linalg.norm(t0)
        self._t_end = t1 / np.linalg.norm(t1)

    def _u_at(self, s: np.ndarray) -> np.ndarray:
        """Spline parameter at arc length ``s``: the interpolated inverse refined by Newton steps on
        the quadrature arc length, so the parametrisation is exact to rounding and stays C2 (an
        interpolated inverse alone bends the second derivative at the ends)."""
        u = np.clip(self._u_of_s(s), self._u_grid[0], self._u_grid[-1])
        xg, wg = self._gauss
        for _ in range(2):
            k = np.clip(np.searchsorted(self._u_grid, u, side="right") - 1, 0, len(self._u_grid) - 2)
            a = self._u_grid[k]
            half = 0.5 * (u - a)
            uq = (a + half)[:, None] + half[:, None] * xg[None, :]
            speed = np.linalg.norm(self._d1(uq.ravel()), axis=1).reshape(uq.shape)
            s_est = self._s_grid[k] + (speed * wg[None, :]).sum(axis=1) * half
            u = u - (s_est - s) / np.linalg.norm(self._d1(u), axis=1)
        return u

    def points_and_tangents(self, s_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(n, 2) positions and (n, 2) unit tangents at arc lengths ``s_m`` (straight beyond the ends)."""
        s = np.asarray(s_m, dtype=float)
        inside = np.clip(s, 0.0, self.length_m)
        u = self._u_at(inside)
        p = np.asarray(self._spline(u))
        d = np.asarray(self._d1(u))
        d = d / np.linalg.norm(d, axis=1, keepdims=True)
        before, after = s < 0.0, s > self.length_m
        p[before] = self._start + s[before, None] * self._t_start
        d[before] = self._t_start
        p[after] = self._end + (s[after, None] - self.length_m) * self._t_end
        d[after] = self._t_end
        return p, d

    def geometry_at(self, s_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(n, 2) positions, (n, 2) unit tangents, (n,) signed curvature (1/m, positive turning
        left) and (n,) its derivative along the arc length (1/m^2) at arc lengths ``s_m``; the
        straight continuations beyond the ends have zero curvature.

        From the spline's derivatives d1, d2, d3 in its parameter u:
        ``kappa = cross(d1, d2) / |d1|^3`` and ``dkappa/ds = (dkappa/du) / |d1|``, exact because
        u(s) inverts the arc length to rounding (``_u_at``). d3 is constant within a knot span, so
        ``dkappa/ds`` jumps at the knots while ``kappa`` is continuous (C2 path).
        """
        s = np.atleast_1d(np.asarray(s_m, dtype=float))
        p, d = self.points_and_tangents(s)
        u = self._u_at(np.clip(s, 0.0, self.length_m))
        c1, c2, c3 = (np.asarray(f(u)) for f in (self._d1, self._d2, self._d3))
        speed = np.linalg.norm(c1, axis=1)
        cross12 = c1[:, 0] * c2[:, 1] - c1[:, 1] * c2[:, 0]
        cross13 = c1[:, 0] * c3[:, 1] - c1[:, 1] * c3[:, 0]
        kappa = cross12 / speed**3
        dkappa_du = cross13 / speed**3 - 3.0 * cross12 * np.einsum("ij,ij->i", c1, c2) / speed**5
        dkappa_ds = dkappa_du / speed
        outside = (s < 0.0) | (s > self.length_m)
        kappa[outside] = 0.0
        dkappa_ds[outside] = 0.0
        return p, d, kappa, dkappa_ds


class VehicleTrajectory(Trajectory):
    """A ground vehicle along a ``StreetPath`` with a speed profile (see the module docstring)."""

    def __init__(self, spec: Mapping[str, Any], source: str = "scene"):
        self.spec = spec
        self.path = StreetPath(np.array(spec["waypoints_m"]), spec["corner_radius_m"])
        self.pitch_per_accel_rad = math.radians(spec["pitch_per_accel_deg"])
        self._ramps = _speed_schedule(spec, self.path.length_m, source)
        self._t0 = np.array([r.t0 for r in self._ramps])
        last = self._ramps[-1]
        self.duration_s = last.t0 + last.T
        self.length_m = self.path.length_m

    @property
    def stops(self) -> list[tuple[float, float]]:
        """(start_s, end_s) of every interval where the vehicle stands still."""
        return [(r.t0, r.t0 + r.T) for r in self._ramps if r.v0 == 0.0 and r.v1 == 0.0]

    def distance_speed_accel(self, times_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Distance along the path (m), speed (m/s) and longitudinal acceleration (m/s^2) at ``times_s``."""
        return self.distance_derivatives(times_s)[:3]

    def distance_derivatives(self, times_s: np.ndarray) -> tuple[np.ndarray, ...]:
        """Distance along the path (m) and its first four time derivatives: speed (m/s),
        acceleration (m/s^2), jerk (m/s^3) and snap (m/s^4, which jumps at the ends of a ramp)."""
        t = np.asarray(times_s, dtype=float)
        idx = np.clip(np.searchsorted(self._t0, t, side="right") - 1, 0, len(self._ramps) - 1)
        t0 = self._t0[idx]
        T = np.array([r.T for r in self._ramps])[idx]
        s0 = np.array([r.s0 for r in self._ramps])[idx]
        v0 = np.array([r.v0 for r in self._ramps])[idx]
        v1 = np.array([r.v1 for r in self._ramps])[idx]
        x = (t - t0) / T
        xc = np.clip(x, 0.0, 1.0)
        # Inside a piece: the smootherstep ramp; outside the whole schedule: constant end speeds.
        s = s0 + v0 * (t - t0) + (v1 - v0) * T * _smootherstep_integral(xc)
        s = np.where(x > 1.0, s0 + v0 * T + (v1 - v0) * T * 0.5 + v1 * (t - t0 - T), s)
        v = v0 + (v1 - v0) * _smootherstep(xc)
        a = (v1 - v0) / T * _smootherstep_derivative(xc)
        jerk = (v1 - v0) / T**2 * _smootherstep_second_derivative(xc)
        inside = (x > 0.0) & (x < 1.0)
        snap = np.where(inside, (v1 - v0) / T**3 * _smootherstep_third_derivative(xc), 0.0)
        return s, v, a, jerk, snap

    def poses_at(self, times_s: np.ndarray) -> np.ndarray:
        t = np.atleast_1d(np.asarray(times_s, dtype=float))
        s, _, a = self.distance_speed_accel(t)
        p, d = self.path.points_and_tangents(s)
        yaw = np.arctan2(d[:, 1], d[:, 0])
        pitch = -self.pitch_per_accel_rad * a
        T = np.tile(np.eye(4), (len(t), 1, 1))
        T[:, :3, :3] = _rot_zyx(yaw, pitch, np.zeros_like(yaw))
        T[:, 0, 3] = p[:, 0]
        T[:, 1, 3] = p[:, 1]
        return T

    def kinematics_at(self, times_s: np.ndarray) -> Kinematics:
        """Analytic kinematics: heading rate ``kappa v`` and its derivative ``kappa' v^2 + kappa a``,
        pitch ``-k a`` with rate ``-k jerk`` and acceleration ``-k snap``; the body origin moves with
        ``v`` along the tangent and accelerates by ``a`` along it and ``kappa v^2`` to its left."""
        t = np.atleast_1d(np.asarray(times_s, dtype=float))
        s, v, a, jerk, snap = self.distance_derivatives(t)
        _, d, kappa, dkappa = self.path.geometry_at(s)
        k = self.pitch_per_accel_rad
        zero = np.zeros_like(t)
        angles = np.stack([zero, -k * a, np.arctan2(d[:, 1], d[:, 0])], axis=1)
        rates = np.stack([zero, -k * jerk, kappa * v], axis=1)
        accels = np.stack([zero, -k * snap, dkappa * v * v + kappa * a], axis=1)
        omega, omega_dot = _zyx_body_rates(angles, rates, accels)
        tangent = np.column_stack([d, zero])
        normal = np.column_stack([-d[:, 1], d[:, 0], zero])
        vel = v[:, None] * tangent
        acc = a[:, None] * tangent + (kappa * v * v)[:, None] * normal
        return Kinematics(t, self.poses_at(t), vel, acc, omega, omega_dot)


def _ramp_length(v0: float, v1: float, accel: float) -> tuple[float, float]:
    """Duration and distance of a smootherstep speed change at mean acceleration ``accel``."""
    T = abs(v1 - v0) / accel
    return T, 0.5 * (v0 + v1) * T


def _speed_schedule(spec: Mapping[str, Any], length_m: float, source: str) -> list[_Ramp]:
    accel = float(spec["accel_mps2"])
    profile = spec["speed_profile"]
    events: list[tuple[float, str, int]] = [(p["from_m"], "speed", i) for i, p in enumerate(profile) if i > 0]
    events += [(st["at_m"], "stop", i) for i, st in enumerate(spec["stops"])]
    events.sort(key=lambda e: (e[0], e[1] == "speed"))
    ramps: list[_Ramp] = []
    t, s, v = 0.0, 0.0, float(profile[0]["speed_mps"])
    target = v
    stand = float(spec.get("start_standing_s", 0.0))

    def cruise_to(s_end: float, key: str) -> None:
        nonlocal t, s
        if s_end < s - 1e-9:
            raise InputError(
                f"{source}: {key}: starts at {s_end:.1f} m, before the previous speed change or stop "
                f"ends ({s:.1f} m); move it or raise trajectory.accel_mps2"
            )
        if s_end > s:
            T = (s_end - s) / v
            ramps.append(_Ramp(t, T, s, v, v))
            t, s = t + T, s_end

    def ramp_to(v_new: float) -> None:
        nonlocal t, s, v
        T, d = _ramp_length(v, v_new, accel)
        if T > 0:
            ramps.append(_Ramp(t, T, s, v, v_new))
            t, s, v = t + T, s + d, v_new

    if stand > 0.0:  # stand still first, then pull away to the first speed
        ramps.append(_Ramp(0.0, stand, 0.0, 0.0, 0.0))
        t, v = stand, 0.0
        ramp_to(target)
    for anchor, kind, i in events:
        if kind == "speed":
            key = f"trajectory.speed_profile[{i}].from_m"
            target = float(profile[i]["speed_mps"])
            cruise_to(anchor, key)
            ramp_to(target)
        else:
            key = f"trajectory.stops[{i}].at_m"
            _, d_dec = _ramp_length(v, 0.0, accel)
            cruise_to(anchor - d_dec, key)
            ramp_to(0.0)
            hold = float(spec["stops"][i]["duration_s"])
            ramps.append(_Ramp(t, hold, s, 0.0, 0.0))
            t += hold
            ramp_to(target)
        if s > length_m:
            raise InputError(
                f"{source}: {key}: {anchor:.1f} m (with its speed ramp, {s:.1f} m) is beyond the end of "
                f"the path ({length_m:.1f} m)"
            )
    cruise_to(length_m, "trajectory.waypoints_m")
    return ramps


# --------------------------------------------------------------------------------------------------
# Hand-held

_HARMONIC_RATIOS = np.array([1.0, 2.17, 3.71, 5.23, 7.11, 9.37, 11.93, 14.71])


class HandheldTrajectory(Trajectory):
    """Smooth 6-DoF motion: sums of sines for x, y, z, roll, pitch and yaw (see the module docstring)."""

    def __init__(self, spec: Mapping[str, Any], seed: int):
        rng = np.random.default_rng([int(seed), _SEED_STREAM_TRAJECTORY])
        self.spec = spec
        self.duration_s = float(spec["duration_s"])
        h = int(spec["harmonics"])
        weights = 1.0 / np.arange(1, h + 1)
        weights /= weights.sum()  # so that each axis stays within its amplitude
        amps = np.concatenate([spec["position_amplitude_m"], np.radians(spec["rotation_amplitude_deg"])])
        periods = np.concatenate([spec["position_period_s"], spec["rotation_period_s"]])
        jitter = rng.uniform(0.93, 1.07, size=(6, h))
        self._freq_hz = (_HARMONIC_RATIOS[:h][None, :] * jitter) / periods[:, None]
        self._amp = amps[:, None] * weights[None, :]
        self._phase = rng.uniform(0.0, 2.0 * np.pi, size=(6, h))
        self._center = np.asarray(spec["center_m"], dtype=float)
        self._yaw0 = math.radians(spec["yaw_offset_deg"])
        self._pitch0 = math.radians(spec.get("pitch_offset_deg", 0.0))

    def _channels(self, t: np.ndarray, order: int = 0) -> np.ndarray:
        """(n, 6) x, y, z, roll, pitch, yaw offsets (order 0), or their time derivatives (order 1, 2)."""
        w = 2.0 * np.pi * self._freq_hz  # (6, h)
        arg = w[None] * t[:, None, None] + self._phase[None]
        if order == 0:
            val = np.sin(arg)
        elif order == 1:
            val = w[None] * np.cos(arg)
        else:
            val = -(w[None] ** 2) * np.sin(arg)
        return (self._amp[None] * val).sum(axis=2)

    def poses_at(self, times_s: np.ndarray) -> np.ndarray:
        t = np.atleast_1d(np.asarray(times_s, dtype=float))
        c = self._channels(t)
        T = np.tile(np.eye(4), (len(t), 1, 1))
        T[:, :3, :3] = _rot_zyx(self._yaw0 + c[:, 5], self._pitch0 + c[:, 4], c[:, 3])
        T[:, :3, 3] = self._center + c[:, :3]
        return T

    def velocities_at(self, times_s: np.ndarray) -> np.ndarray:
        """(n, 3) linear velocity in the world frame, m/s (analytic)."""
        return self._channels(np.atleast_1d(np.asarray(times_s, dtype=float)), 1)[:, :3]

    def kinematics_at(self, times_s: np.ndarray) -> Kinematics:
        """Analytic kinematics from the sines' first and second derivatives."""
        t = np.atleast_1d(np.asarray(times_s, dtype=float))
        c0, c1, c2 = (self._channels(t, order) for order in (0, 1, 2))
        angles = c0[:, 3:] + np.array([0.0, self._pitch0, self._yaw0])
        omega, omega_dot = _zyx_body_rates(angles, c1[:, 3:], c2[:, 3:])
        return Kinematics(t, self.poses_at(t), c1[:, :3], c2[:, :3], omega, omega_dot)


# --------------------------------------------------------------------------------------------------


def build_trajectory_from_spec(spec: Mapping[str, Any], seed: int, source: str = "scene") -> Trajectory:
    """The trajectory of a validated ``trajectory`` section (as in ``Scene.trajectory``)."""
    if spec["type"] == "vehicle":
        return VehicleTrajectory(spec, source)
    if spec["type"] == "handheld":
        return HandheldTrajectory(spec, seed)
    raise InputError(f"{source}: trajectory.type: unknown type {spec['type']!r}")


def build_trajectory(scene) -> Trajectory:
    """The body trajectory of a ``synth.scene.Scene``: ``pose_at(t_s)``/``poses_at(times_s)`` give
    ``T_world_body``; frame i is at ``t = i / scene.rate_hz``."""
    return build_trajectory_from_spec(scene.trajectory, scene.seed, scene.source)
