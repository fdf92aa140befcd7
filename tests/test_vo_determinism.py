"""The estimator's result does not depend on what ran before it in the same process.

``vo ablate``'s workers, the benchmarks and library users call ``run_sequence`` many times in one
process. The first call used to load scipy's OpenBLAS in its middle, after ``blas_threads`` had
limited the threads of the libraries loaded so far, so that the first run's linear algebra ran on
OpenBLAS's default threads and every later one on one thread: poses 4e-14 apart from frame 4 of the
KITTI snippet on, which the discrete decisions of a long run (RANSAC's inlier set, a keyframe one
frame later) can turn into another trajectory. Each run here is in a fresh interpreter that has not
imported scipy, as a worker's first job."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

SCRIPT = r"""
import json, sys
assert "scipy" not in sys.modules
from vo.config import load_config
from vo.dataset import open_mono_lidar, open_sequence
from vo.estimators.mono_lidar import run_mono_lidar
from vo.pipeline import run_sequence
root, mode = sys.argv[1], sys.argv[2]
cfg = load_config(None)
def run():
    if mode == "mono_lidar":
        return run_mono_lidar(open_mono_lidar(root, "00"), cfg, prefetch=False).T_c0_ci
    return run_sequence(open_sequence(root, "00"), cfg, mode, prefetch=False).T_c0_ci
runs = [run() for _ in range(2)]
print(json.dumps({"same": bool((runs[0] == runs[1]).all()), "diff": float(abs(runs[0] - runs[1]).max()),
                  "frames": int(len(runs[0]))}))
"""


@pytest.mark.parametrize("mode", ["stereo", "descriptor", "mono_lidar"])
def test_the_first_run_of_a_process_gives_the_poses_of_the_next(short_street_half: Path, mode: str) -> None:
    proc = subprocess.run([sys.executable, "-c", SCRIPT, str(short_street_half), mode], capture_output=True,
                          text=True, cwd=REPO, timeout=600)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["frames"] > 20
    assert out["same"], f"{mode}: the first and second run in one process differ by up to {out['diff']:.3g}"
