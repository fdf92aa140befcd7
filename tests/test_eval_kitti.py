"""The KITTI devkit protocol (vo.eval.kitti) on constructed cases with known answers, and against a
line-by-line transcription of evaluate_odometry.cpp."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vo.eval.kitti import KITTI_LENGTHS_M, kitti_metrics, rel_metrics, segment_errors, trajectory_distances_m

STEP_M = 0.1  # small steps: a segment overshoots its nominal length by at most 0.1 m


def straight(n: int, step_m: float = STEP_M) -> np.ndarray:
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, 2, 3] = step_m * np.arange(n)  # forward along camera z
    return T


def integrate(steps: np.ndarray) -> np.ndarray:
    """Compose relative motions (n-1, 4, 4) into poses (n, 4, 4) starting at the identity."""
    T = [np.eye(4)]
    for S in steps:
        T.append(T[-1] @ S)
    return np.array(T)


def devkit_reference(T_gt, T_est, lengths=KITTI_LENGTHS_M, step_size=10):
    """calcSequenceErrors of evaluate_odometry.cpp, transcribed loop for loop (slow, obvious)."""
    dist = [0.0]
    for i in range(1, len(T_gt)):
        d = T_gt[i - 1][:3, 3] - T_gt[i][:3, 3]
        dist.append(dist[i - 1] + math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]))
    errs = []
    for first in range(0, len(T_gt), step_size):
        for L in lengths:
            last = next((i for i in range(first, len(dist)) if dist[i] > dist[first] + L), -1)
            if last == -1:
                continue
            delta_gt = np.linalg.inv(T_gt[first]) @ T_gt[last]
            delta_est = np.linalg.inv(T_est[first]) @ T_est[last]
            E = np.linalg.inv(delta_est) @ delta_gt
            d = 0.5 * (E[0, 0] + E[1, 1] + E[2, 2] - 1.0)
            r = math.acos(max(min(d, 1.0), -1.0))
            t = math.sqrt(E[0, 3] ** 2 + E[1, 3] ** 2 + E[2, 3] ** 2)
            errs.append((first, r / L, t / L, L))
    return errs


def test_perfect_estimate_gives_zero():
    gt = straight(3000)
    k = kitti_metrics(gt, gt.copy())
    assert k["t_err_pct"] == 0.0 and k["r_err_deg_per_100m"] == 0.0
    assert k["segments"] == sum(p["segments"] for p in k["per_length"]) > 0


def test_constant_one_percent_scale_error_gives_one_percent():
    gt = straight(3000)  # 299.9 m: 100 m and 200 m segments
    est = gt.copy()
    est[:, :3, 3] *= 1.01
    k = kitti_metrics(gt, est)
    # |t(E)| = 1 % of the segment's true length, which exceeds L by less than one step.
    assert k["t_err_pct"] == pytest.approx(1.0, rel=STEP_M / 100.0)
    assert k["t_err_pct"] >= 1.0
    assert k["r_err_deg_per_100m"] == pytest.approx(0.0, abs=1e-9)
    by_length = {p["length_m"]: p for p in k["per_length"]}
    assert by_length[100.0]["segments"] > 0 and by_length[200.0]["segments"] > 0
    assert by_length[300.0]["segments"] == 0 and by_length[300.0]["t_err_pct"] is None


def test_constant_yaw_rate_error_gives_expected_deg_per_100m():
    # Ground truth straight; the estimate turns about camera y (yaw) by w per frame while moving the
    # same 0.1 m per frame: over a segment of k frames the error is k*w for k*0.1 m ~ L metres.
    expected_deg_per_100m = 2.0
    w_rad = np.deg2rad(expected_deg_per_100m / 100.0 * STEP_M)
    n = 3000
    step = np.eye(4)
    step[:3, :3] = Rotation.from_rotvec([0.0, w_rad, 0.0]).as_matrix()
    step[2, 3] = STEP_M
    est = integrate(np.repeat(step[None], n - 1, axis=0))
    k = kitti_metrics(straight(n), est)
    assert k["r_err_deg_per_100m"] == pytest.approx(expected_deg_per_100m, rel=STEP_M / 100.0)


def test_matches_devkit_transcription_on_a_random_walk():
    rng = np.random.default_rng(5)
    n = 2600
    steps_gt = np.tile(np.eye(4), (n - 1, 1, 1))
    steps_gt[:, :3, :3] = Rotation.from_rotvec(
        rng.normal(scale=[0.002, 0.02, 0.002], size=(n - 1, 3))
    ).as_matrix()
    steps_gt[:, :3, 3] = np.column_stack(
        [rng.normal(0, 0.02, n - 1), rng.normal(0, 0.01, n - 1), rng.uniform(0.8, 1.2, n - 1)]
    )
    noise = np.tile(np.eye(4), (n - 1, 1, 1))
    noise[:, :3, :3] = Rotation.from_rotvec(rng.normal(scale=0.001, size=(n - 1, 3))).as_matrix()
    noise[:, :3, 3] = rng.normal(scale=0.01, size=(n - 1, 3))
    gt = integrate(steps_gt)
    est = integrate(steps_gt @ noise)
    _compare_with_devkit(gt, est)


def test_matches_devkit_transcription_on_kitti_00(trajectories):
    from vo.eval.io import read_kitti_poses

    gt = read_kitti_poses(trajectories / "KITTI_00_gt.txt")
    est = read_kitti_poses(trajectories / "KITTI_00_ORB.txt")
    k = _compare_with_devkit(gt, est)
    # The published ORB-SLAM2 stereo figures for sequence 00: 0.70 %, 0.25 deg/100 m.
    assert round(k["t_err_pct"], 2) == 0.70 and round(k["r_err_deg_per_100m"], 2) == 0.25


def _compare_with_devkit(gt, est):
    ref = devkit_reference(gt, est)
    seg = segment_errors(gt, est)
    assert seg.count == len(ref) > 100
    np.testing.assert_array_equal(seg.first, [e[0] for e in ref])
    np.testing.assert_array_equal(seg.length_m, [e[3] for e in ref])
    np.testing.assert_allclose(seg.r_err_rad_per_m, [e[1] for e in ref], rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(seg.t_err, [e[2] for e in ref], rtol=1e-9, atol=1e-15)
    k = kitti_metrics(gt, est)
    assert k["segments"] == len(ref)
    assert k["t_err_pct"] == pytest.approx(100.0 * np.mean([e[2] for e in ref]), rel=1e-12)
    assert k["r_err_deg_per_100m"] == pytest.approx(
        np.rad2deg(1.0) * 100.0 * np.mean([e[1] for e in ref]), rel=1e-12
    )
    return k


def test_short_path_gives_null_kitti_and_valid_rel():
    gt = straight(500)  # 49.9 m
    est = gt.copy()
    est[:, :3, 3] *= 1.02
    k = kitti_metrics(gt, est)
    assert k["t_err_pct"] is None and k["r_err_deg_per_100m"] is None and k["segments"] == 0
    rel = rel_metrics(gt, est)
    total = trajectory_distances_m(gt)[-1]
    np.testing.assert_allclose(
        rel["lengths_m"], [0.1 * total, 0.2 * total, 0.3 * total, 0.4 * total, 0.5 * total]
    )
    for t, r, c in zip(rel["t_err_pct"], rel["r_err_deg_per_m"], rel["segments"], strict=True):
        assert c > 0 and t == pytest.approx(2.0, rel=0.01) and r == pytest.approx(0.0, abs=1e-9)
    assert rel["mean"]["t_err_pct"] == pytest.approx(2.0, rel=0.01)


def test_rel_on_a_standing_still_path_is_null():
    gt = np.tile(np.eye(4), (20, 1, 1))
    rel = rel_metrics(gt, gt)
    assert rel["t_err_pct"] == [None] * 5 and rel["mean"]["t_err_pct"] is None
