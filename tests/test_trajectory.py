"""Trajectories: smoothness (continuous velocity and acceleration, checked numerically), the speed
profile (exact stop of >= 2 s), path length and turns, hand-held speeds, determinism."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from synth.scene import load_scene
from synth.trajectory import build_trajectory
from vo.geometry import is_rotation, so3_log

SCENES = Path(__file__).resolve().parents[1] / "scenes"


@pytest.fixture(scope="module")
def urban():
    scene = load_scene(SCENES / "kitti_urban.yaml")
    return scene, build_trajectory(scene)


@pytest.fixture(scope="module")
def handheld():
    scene = load_scene(SCENES / "indoor_handheld.yaml")
    return scene, build_trajectory(scene)


def _derivatives(traj, t0: float, t1: float, dt: float):
    t = np.arange(t0, t1, dt)
    p = traj.poses_at(t)[:, :3, 3]
    v = np.diff(p, axis=0) / dt
    a = np.diff(v, axis=0) / dt
    return t, p, v, a


def _assert_c2(traj, t0, t1, *, dt=1e-3, max_dv=None, max_da=None):
    """No jump in velocity or acceleration: consecutive finite differences change by at most
    what a bounded jerk allows (a jump of the size of the accelerations involved would show)."""
    _, _, v, a = _derivatives(traj, t0, t1, dt)
    dv = np.linalg.norm(np.diff(v, axis=0), axis=1).max()
    da = np.linalg.norm(np.diff(a, axis=0), axis=1).max()
    assert dv < max_dv * dt / 1e-3, f"velocity jumps by {dv}"
    assert da < max_da, f"acceleration jumps by {da}"
    return v, a


def test_urban_path_length_turns_and_stop(urban):
    scene, traj = urban
    assert traj.length_m >= 500.0
    # signed heading change: at least one left and one right turn of about 90 degrees
    s = np.linspace(0, traj.length_m, 5000)
    _, d = traj.path.points_and_tangents(s)
    heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    dh = np.diff(heading)
    assert np.degrees(dh[dh > 0].sum()) > 80.0
    assert np.degrees(-dh[dh < 0].sum()) > 80.0
    # a full stop of >= 2 s with exactly zero motion
    stops = traj.stops
    assert stops and max(b - a for a, b in stops) >= 2.0
    a, b = stops[0]
    p = traj.poses_at(np.linspace(a, b, 50))
    assert np.array_equal(p[0], p[-1]) and np.all(p == p[0])
    _, v, acc = traj.distance_speed_accel(np.linspace(a, b, 50))
    assert np.all(v == 0.0) and np.all(acc == 0.0)
    # the stop lies within the rendered frames, and the speed changes (several distinct cruise speeds)
    assert b < (scene.frames - 1) / scene.rate_hz
    _, speed, _ = traj.distance_speed_accel(scene.frame_times_s())
    assert speed.max() - speed[speed > 0.5].min() > 3.0


def test_urban_velocity_and_acceleration_are_continuous(urban):
    _, traj = urban
    # over the whole drive, including the ramps into and out of the stop and every corner
    v, a = _assert_c2(traj, -1.0, traj.duration_s + 1.0, dt=2e-3, max_dv=0.005, max_da=0.05)
    assert np.linalg.norm(a, axis=1).max() < 3.5  # a car, not a rocket: lateral + longitudinal


def test_urban_heading_follows_the_path_and_stays_upright(urban):
    scene, traj = urban
    t = np.linspace(0, traj.duration_s, 2000)
    T = traj.poses_at(t)
    _, speed, _ = traj.distance_speed_accel(t)
    vel = np.gradient(T[:, :3, 3], t, axis=0)
    moving = speed > 1.0
    fwd = T[moving, :3, 0]
    vdir = vel[moving] / np.linalg.norm(vel[moving], axis=1, keepdims=True)
    assert np.einsum("ij,ij->i", fwd, vdir).min() > 0.999
    assert np.all(T[:, 2, 3] == 0.0)  # body origin on the road
    assert np.abs(np.degrees(np.arcsin(T[:, 2, 0]))).max() < 2.0  # small pitch only
    assert all(is_rotation(R) for R in T[::50, :3, :3])


def test_poses_before_start_and_after_end_continue_smoothly(urban):
    _, traj = urban
    for t_edge in (0.0, traj.duration_s):
        _assert_c2(traj, t_edge - 0.2, t_edge + 0.2, dt=1e-3, max_dv=0.01, max_da=0.05)
    T = traj.pose_at(-0.05)
    assert T.shape == (4, 4) and T[0, 3] < 0.0  # slightly behind the start, on the straight approach


def test_pose_at_matches_poses_at(urban):
    _, traj = urban
    t = np.array([0.0, 1.234, 33.3])
    assert np.array_equal(traj.poses_at(t)[1], traj.pose_at(1.234))


def test_handheld_is_smooth_with_euroc_like_rates(handheld):
    scene, traj = handheld
    v, a = _assert_c2(traj, -0.5, traj.duration_s + 0.5, dt=1e-3, max_dv=0.01, max_da=0.05)
    speed = np.linalg.norm(v, axis=1)
    assert 0.3 < speed.mean() < 1.2 and speed.max() < 2.0
    T = traj.poses_at(scene.frame_times_s())
    rates = np.array([np.linalg.norm(so3_log(T[i, :3, :3].T @ T[i + 1, :3, :3])) for i in range(len(T) - 1)])
    rates *= scene.rate_hz
    assert 0.5 < rates.max() < 1.5 and rates.mean() > 0.15
    # analytic velocity agrees with the finite differences
    t = np.linspace(1, 20, 50)
    num = (traj.positions_at(t + 1e-5) - traj.positions_at(t - 1e-5)) / 2e-5
    assert np.allclose(traj.velocities_at(t), num, atol=1e-6)


def test_handheld_depends_on_the_seed_only():
    a = build_trajectory(load_scene(SCENES / "indoor_handheld.yaml"))
    b = build_trajectory(load_scene(SCENES / "indoor_handheld.yaml"))
    c = build_trajectory(load_scene(SCENES / "indoor_handheld.yaml", seed=12345))
    t = np.linspace(0, 10, 30)
    assert np.array_equal(a.poses_at(t), b.poses_at(t))
    assert not np.allclose(a.poses_at(t), c.poses_at(t))


def test_straight_path_is_exactly_straight_and_speed_profile_distance(tmp_path):
    import yaml

    doc = {
        "trajectory": {
            "waypoints_m": [[0, 0], [300, 0]],
            "speed_profile": [{"from_m": 0, "speed_mps": 10.0}, {"from_m": 100, "speed_mps": 5.0}],
            "accel_mps2": 1.0,
        }
    }
    path = tmp_path / "straight.yaml"
    path.write_text(yaml.safe_dump(doc))
    scene = load_scene(path)
    traj = build_trajectory(scene)
    assert traj.length_m == pytest.approx(300.0, abs=1e-6)
    T = traj.poses_at(np.linspace(-1, traj.duration_s + 1, 500))
    assert np.abs(T[:, 1, 3]).max() < 1e-9
    # 100 m at 10 m/s, a 5 s ramp covering 37.5 m, then 162.5 m at 5 m/s
    assert traj.duration_s == pytest.approx(10.0 + 5.0 + 162.5 / 5.0, abs=1e-9)
    s, v, _ = traj.distance_speed_accel(np.array([10.0, 15.0]))
    assert s.tolist() == pytest.approx([100.0, 137.5]) and v.tolist() == pytest.approx([10.0, 5.0])


def test_nose_dips_when_braking(urban):
    scene, traj = urban
    assert scene.trajectory["pitch_per_accel_deg"] > 0
    a, _ = traj.stops[0]
    t = np.linspace(a - 4.0, a, 50)  # braking into the stop
    _, _, acc = traj.distance_speed_accel(t)
    T = traj.poses_at(t)
    braking = acc < -0.5
    assert braking.any()
    assert np.all(T[braking, 2, 0] < 0)  # forward axis tipped down
    pitch_deg = np.degrees(-np.arcsin(T[braking, 2, 0]))
    assert np.allclose(pitch_deg, -scene.trajectory["pitch_per_accel_deg"] * acc[braking], atol=1e-9)


def test_urban_yaw_rate_is_continuous(urban):
    _, traj = urban
    dt = 2e-3
    t = np.arange(0.0, traj.duration_s, dt)
    T = traj.poses_at(t)
    yaw = np.unwrap(np.arctan2(T[:, 1, 0], T[:, 0, 0]))
    rate = np.diff(yaw) / dt
    assert np.abs(rate).max() < 1.0  # rad/s: 6 m/s through a 15 m corner is 0.4 rad/s
    assert np.abs(np.diff(rate)).max() < 0.005  # no jump in the turning rate (curvature is continuous)


def test_start_standing_then_pulling_away_smoothly():
    scene = load_scene(SCENES / "kitti_urban.yaml", ["trajectory.start_standing_s=2.5"])
    traj = build_trajectory(scene)
    assert traj.stops[0] == (0.0, 2.5)
    T = traj.poses_at(np.linspace(-0.5, 2.5, 40))
    assert np.all(T == T[0]) and np.allclose(T[0], np.eye(4))
    _, v, _ = traj.distance_speed_accel(np.array([2.5, 2.5 + 8.0 / 1.5]))
    assert v.tolist() == pytest.approx([0.0, 8.0])
    _assert_c2(traj, 0.0, 10.0, dt=1e-3, max_dv=0.01, max_da=0.05)
    base = build_trajectory(load_scene(SCENES / "kitti_urban.yaml"))
    # the same route, later: 2.5 s standing plus the extra time of the 0 -> 8 m/s ramp
    assert traj.duration_s == pytest.approx(base.duration_s + 2.5 + 0.5 * (8.0 / 1.5), abs=1e-6)
