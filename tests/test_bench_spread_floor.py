"""benchmarks/bench_spread_floor.py: its simulated odometry is exact without noise and its position
errors linear in a translation noise, unbiased noise spreads beyond 1.3, and its argument errors are
one line, exit 2."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "benchmarks" / "bench_spread_floor.py"
sys.path.insert(0, str(REPO / "benchmarks"))

import bench_spread_floor as bsf  # noqa: E402

from vo.backend.ba import so3_exp_batch  # noqa: E402
from vo.eval.io import write_kitti_poses  # noqa: E402


def curved_path(n: int = 40) -> np.ndarray:
    """A drive along a curve that climbs a little: poses (n, 4, 4), camera z forward."""
    T = np.tile(np.eye(4), (n, 1, 1))
    yaw = np.linspace(0.0, 0.8, n)
    T[:, :3, :3] = so3_exp_batch(np.stack([np.zeros(n), yaw, np.zeros(n)], axis=1))
    T[:, 0, 3] = 10.0 * np.sin(yaw)
    T[:, 1, 3] = np.linspace(0.0, -0.5, n)
    T[:, 2, 3] = 12.0 * yaw
    return T


def test_odometry_is_exact_without_noise_and_linear_in_translation_noise():
    T = curved_path()
    exact = bsf.noisy_odometry(T, 0.0, 0.0, 2, np.random.default_rng(0))
    assert np.allclose(exact, T[None], atol=1e-12)
    one = bsf.noisy_odometry(T, 0.0, 0.01, 5, np.random.default_rng(3))
    two = bsf.noisy_odometry(T, 0.0, 0.02, 5, np.random.default_rng(3))
    assert np.allclose(two[..., :3, :3], T[None, :, :3, :3], atol=1e-12)
    assert np.allclose(two[..., :3, 3] - T[None, :, :3, 3], 2.0 * (one[..., :3, 3] - T[None, :, :3, 3]),
                       rtol=0, atol=1e-12)


def test_unbiased_noise_spreads_far_beyond_the_target():
    """The point of the benchmark: 10 runs of noise-only odometry spread far more than 1.3."""
    s = bsf.spread(curved_path(), np.deg2rad(0.01), 0.002, 10, 20, np.random.default_rng(0))
    assert s["max_min_median"] > 1.5 and s["share_within_target"] < 0.2


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("bad", [["--runs", "1"], ["--trials", "0"], ["--trans-sigma-m", "0"]])
def test_bad_arguments_are_one_line_and_exit_2(tmp_path, bad):
    poses = tmp_path / "00.txt"
    write_kitti_poses(poses, curved_path(5))
    p = run(str(poses), *bad)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert bad[0] in p.stderr


def test_missing_poses_name_the_file(tmp_path):
    p = run(str(tmp_path / "nowhere.txt"))
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1
    assert "nowhere.txt" in p.stderr


def test_prints_a_row_per_noise_kind(tmp_path):
    poses = tmp_path / "00.txt"
    write_kitti_poses(poses, curved_path(12))
    p = run(str(poses), "--trials", "3", "--json", str(tmp_path / "out.json"))
    assert p.returncode == 0, p.stderr
    rows = [line.split() for line in p.stdout.splitlines() if line.startswith("00.txt")]
    assert [r[2] for r in rows] == ["rotation", "translation", "both"]
    import json

    assert len(json.loads((tmp_path / "out.json").read_text())["rows"]) == 3
