"""benchmarks/bench_dropped_frames.py: which frames a seeded camera keeps, and its argument errors
(one line, exit 2, before any dataset is read)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "benchmarks" / "bench_dropped_frames.py"
sys.path.insert(0, str(REPO / "benchmarks"))

import bench_dropped_frames as bdf  # noqa: E402


def test_kept_frames_are_seeded_and_keep_the_first_two():
    a = bdf.kept_frames(400, 0.25, 3)
    assert np.array_equal(a, bdf.kept_frames(400, 0.25, 3))
    assert not np.array_equal(a, bdf.kept_frames(400, 0.25, 4))
    assert a[0] == 0 and a[1] == 1 and np.all(np.diff(a) > 0)
    assert 0.68 < len(a) / 400 < 0.82
    assert np.array_equal(bdf.kept_frames(50, 0.0, 1), np.arange(50))


@pytest.mark.parametrize("bad,word", [(["--drop", "1.0"], "--drop"), (["--drop", "-0.1"], "--drop"),
                                      (["--frames", "2"], "--frames")])
def test_bad_arguments_are_one_line_and_exit_2(tmp_path, bad, word):
    p = subprocess.run([sys.executable, str(SCRIPT), str(tmp_path), *bad], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert word in p.stderr
