"""The IMU from the trajectory's analytic derivatives: the derivatives against finite differences of
the poses, the readings' signs at rest, dead reckoning that reproduces the trajectory, and the
seeded Kalibr noise model. No rendering: trajectories only."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from synth.imu import integrate_imu, sample_times_s, simulate_imu
from synth.scene import load_scene
from synth.trajectory import build_trajectory
from vo.errors import InputError
from vo.geometry import rotation_angle, so3_log

SCENES = Path(__file__).resolve().parents[1] / "scenes"

# a mount with a lever arm and a rotation about every axis, so that every term of at_mount counts
MOUNT = "imu.mount={xyz_m: [0.3, -0.2, 1.1], rpy_deg: [10, -20, 30]}"
URBAN = ["trajectory.pitch_per_accel_deg=0.5", MOUNT]  # speed ramps pitch the body
HANDHELD = ["imu.mount={xyz_m: [0.05, 0.02, -0.03], rpy_deg: [90, 0, 45]}"]


@pytest.fixture(scope="module", params=["urban", "handheld"])
def case(request):
    if request.param == "urban":
        scene = load_scene(SCENES / "kitti_urban.yaml", URBAN)
    else:
        scene = load_scene(SCENES / "indoor_handheld.yaml", HANDHELD)
    return request.param, scene, build_trajectory(scene)


def _pose_differences(trajectory, T_mount, t, h):
    """Central differences of the mounted sensor's poses: velocity, acceleration (world) and angular
    velocity (sensor frame)."""
    Tp, T0, Tn = (trajectory.poses_at(t + d) @ T_mount for d in (h, 0.0, -h))
    v = (Tp[:, :3, 3] - Tn[:, :3, 3]) / (2 * h)
    a = (Tp[:, :3, 3] - 2 * T0[:, :3, 3] + Tn[:, :3, 3]) / h**2
    w = np.array([so3_log(Tn[i, :3, :3].T @ Tp[i, :3, :3]) for i in range(len(t))]) / (2 * h)
    return v, a, w


def test_analytic_derivatives_agree_with_finite_differences(case):
    name, scene, traj = case
    # over the whole motion, including before the start and after the end (the poses exist there)
    t = np.linspace(-0.5, traj.duration_s + 0.5, 1500)
    kin = traj.kinematics_at(t).at_mount(scene.imu.T_body_imu)
    h = 1e-4
    v, a, w = _pose_differences(traj, scene.imu.T_body_imu, t, h)
    assert np.array_equal(kin.T_world_frame, traj.poses_at(t) @ scene.imu.T_body_imu)
    assert np.abs(kin.velocity_world_mps - v).max() < 1e-6
    assert np.abs(kin.omega_frame_rad_s - w).max() < 1e-7
    # second differences lose digits to rounding (positions of ~100 m, h^2 = 1e-8): 1e-3 m/s^2
    assert np.abs(kin.accel_world_mps2 - a).max() < 1e-3
    kp = traj.kinematics_at(t + h).at_mount(scene.imu.T_body_imu)
    kn = traj.kinematics_at(t - h).at_mount(scene.imu.T_body_imu)
    dw = (kp.omega_frame_rad_s - kn.omega_frame_rad_s) / (2 * h)
    err = np.abs(kin.omega_dot_frame_rad_s2 - dw).max(axis=1)
    # the vehicle's angular acceleration jumps at the spline knots and at the ends of speed ramps
    # (C2 path and speed): a difference straddling a jump is off there, nowhere else
    assert np.median(err) < 1e-7 and np.mean(err > 1e-4) < 0.01


def test_vehicle_derivatives_are_the_speed_profile_and_the_curvature():
    scene = load_scene(SCENES / "kitti_urban.yaml")
    traj = build_trajectory(scene)
    t = np.linspace(0.0, traj.duration_s, 400)
    kin = traj.kinematics_at(t)
    s, v, a = traj.distance_speed_accel(t)
    assert np.allclose(np.linalg.norm(kin.velocity_world_mps, axis=1), v, atol=1e-12)
    # heading rate = curvature * speed; on the straights exactly zero
    _, _, kappa, _ = traj.path.geometry_at(s)
    # omega_z = dyaw cos(pitch)
    yaw_rate = kin.omega_frame_rad_s[:, 2] / np.cos(-traj.pitch_per_accel_rad * a)
    assert np.allclose(yaw_rate, kappa * v, atol=1e-12)
    assert np.sum(kappa == 0.0) > 0 and np.abs(kappa).max() > 1.0 / 40.0
    # standing still: zero rates, zero acceleration
    a0, b0 = traj.stops[0]
    rest = traj.kinematics_at(np.linspace(a0 + 0.1, b0 - 0.1, 20))
    assert np.all(rest.omega_frame_rad_s == 0.0) and np.all(rest.accel_world_mps2 == 0.0)


def test_at_rest_the_accelerometer_reads_plus_g_up():
    scene = load_scene(SCENES / "kitti_urban.yaml", ["trajectory.start_standing_s=2.0"])
    traj = build_trajectory(scene)
    _, t = sample_times_s(0.0, 1.5, 200.0)
    r = simulate_imu(traj, scene.imu, t, scene.seed)
    assert np.allclose(r.accel_mps2, [0.0, 0.0, 9.81], atol=1e-12)
    assert np.all(r.gyro_rad_s == 0.0)
    # a mount rolled by 90 degrees about x: its y axis points up, so it reads +g along y
    tilted = load_scene(SCENES / "kitti_urban.yaml", ["trajectory.start_standing_s=2.0",
                                                      "imu.mount={xyz_m: [0, 0, 1], rpy_deg: [90, 0, 0]}"])
    r = simulate_imu(traj, tilted.imu, t, tilted.seed)
    assert np.allclose(r.accel_mps2, [0.0, 9.81, 0.0], atol=1e-12)


def _dead_reckoning_error(scene, traj, t0_s, duration_s, rate_hz):
    _, t = sample_times_s(t0_s, t0_s + duration_s, rate_hz)
    r = simulate_imu(traj, scene.imu, t, scene.seed)
    T = r.kinematics.T_world_frame
    R, p, _ = integrate_imu(t, r.gyro_rad_s, r.accel_mps2, T[0, :3, :3], T[0, :3, 3],
                            r.kinematics.velocity_world_mps[0], scene.imu.gravity_mps2)
    rot_err_deg = np.degrees(rotation_angle(R[-1].T @ T[-1, :3, :3]))
    return float(np.linalg.norm(p[-1] - T[-1, :3, 3])), float(rot_err_deg)


def test_integrating_the_readings_reproduces_the_trajectory(case):
    name, scene, traj = case
    t0 = 20.0 if name == "urban" else 5.0  # the urban window has a corner and speed ramps
    pos_err, rot_err = _dead_reckoning_error(scene, traj, t0, 10.0, 200.0)
    assert pos_err < 0.01 and rot_err < 0.01
    if name == "handheld":
        # infinitely smooth motion: only RK4's O(dt^4) and rounding remain (measured 1e-8 m)
        assert pos_err < 1e-5


def test_vehicle_residual_is_the_jumps_of_the_specific_force():
    """With a lever arm, the specific force jumps where the angular acceleration does (spline knots,
    ends of speed ramps): no integrator can place a jump inside a sample interval, so the error is
    first order in the sample interval (halves at twice the rate); without a lever arm only the
    kinks of the angular rate remain, a second-order error (measured after 10 s at 200 Hz through a
    corner: 1.4 mm with the lever arm, 2e-5 m without)."""
    with_arm = load_scene(SCENES / "kitti_urban.yaml", ["trajectory.pitch_per_accel_deg=0.0", MOUNT])
    without = load_scene(SCENES / "kitti_urban.yaml", ["trajectory.pitch_per_accel_deg=0.0"])
    traj = build_trajectory(with_arm)
    e200, _ = _dead_reckoning_error(with_arm, traj, 20.0, 10.0, 200.0)
    e400, _ = _dead_reckoning_error(with_arm, traj, 20.0, 10.0, 400.0)
    assert 0.4 < e400 / e200 < 0.6
    e_no_arm, _ = _dead_reckoning_error(without, traj, 20.0, 10.0, 200.0)
    assert e_no_arm < 1e-4 < e200


def test_noise_follows_the_kalibr_model_and_the_seed():
    noise = ["imu.gyroscope_noise_density=0.002", "imu.gyroscope_random_walk=0.0004",
             "imu.accelerometer_noise_density=0.02", "imu.accelerometer_random_walk=0.003",
             "imu.gyroscope_bias_rad_s=[0.01, -0.02, 0.005]"]
    scene = load_scene(SCENES / "indoor_handheld.yaml", noise)
    clean = load_scene(SCENES / "indoor_handheld.yaml")
    traj = build_trajectory(scene)
    _, t = sample_times_s(0.0, 30.0, 200.0)
    r = simulate_imu(traj, scene.imu, t, scene.seed)
    r0 = simulate_imu(traj, clean.imu, t, clean.seed)
    dt = 1.0 / 200.0
    white_g = r.gyro_rad_s - r0.gyro_rad_s - r.gyro_bias_rad_s
    white_a = r.accel_mps2 - r0.accel_mps2 - r.accel_bias_mps2
    assert white_g.std(axis=0) == pytest.approx([0.002 / np.sqrt(dt)] * 3, rel=0.05)
    assert white_a.std(axis=0) == pytest.approx([0.02 / np.sqrt(dt)] * 3, rel=0.05)
    steps = np.diff(r.gyro_bias_rad_s, axis=0)
    assert steps.std(axis=0) == pytest.approx([0.0004 * np.sqrt(dt)] * 3, rel=0.05)
    assert np.allclose(r.gyro_bias_rad_s[0], [0.01, -0.02, 0.005])
    assert np.allclose(np.diff(r.accel_bias_mps2, axis=0).std(axis=0), 0.003 * np.sqrt(dt), rtol=0.05)
    again = simulate_imu(traj, scene.imu, t, scene.seed)
    other = simulate_imu(traj, scene.imu, t, scene.seed + 1)
    assert np.array_equal(again.gyro_rad_s, r.gyro_rad_s) and not np.allclose(other.gyro_rad_s, r.gyro_rad_s)
    assert np.array_equal(r0.gyro_rad_s, r0.kinematics.omega_frame_rad_s)  # off by default: exact


@pytest.mark.parametrize("override, key", [
    ("imu.rate_hz=0", "imu.rate_hz"),
    ("imu.gyroscope_noise_density=-1", "imu.gyroscope_noise_density"),
    ("imu.accelerometer_bias_mps2=[0, 1]", "imu.accelerometer_bias_mps2"),
    ("imu.mount.xyz_m=[0, 0]", "imu.mount.xyz_m"),
    ("imu.rate_hz='200'", "imu.rate_hz"),
    ("imu.sample_rate=100", "imu.sample_rate"),
])
def test_bad_imu_keys_are_named(override, key):
    with pytest.raises(InputError, match=key.replace(".", r"\.")):
        load_scene(SCENES / "kitti_urban.yaml", [override])
