"""benchmarks/bench_moving_object.py: where the pasted object lands in each image (its disparity, its
span of frames, its sideways motion), and its argument errors (one line, exit 2)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from vo.dataset import StereoFrame

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "benchmarks" / "bench_moving_object.py"
sys.path.insert(0, str(REPO / "benchmarks"))

import bench_moving_object as bmo  # noqa: E402


class Flat:
    """A stereo sequence of constant gray images; fx * baseline = 120 px m."""

    camera = SimpleNamespace(fx=400.0)
    calib = SimpleNamespace(baseline_m=0.3)

    def __len__(self) -> int:
        return 20

    def load(self, index: int) -> StereoFrame:
        gray = np.full((120, 200), 7, np.uint8)
        return StereoFrame(index, 0.1 * index, gray, gray.copy())


def test_object_sits_at_its_disparity_in_its_frames_only():
    seq = bmo.MovingObject(Flat(), 0.2, 12.0, 3, 6)  # disparity 400 * 0.3 / 12 = 10 px
    tw, th = seq.size
    assert abs(tw * th - 0.2 * 200 * 120) < 200 and seq.disparity_px == pytest.approx(10.0)
    for i in (0, 2, 6):
        f = seq.load(i)
        assert (f.left == 7).all() and (f.right == 7).all()
    for i in (3, 5):
        f = seq.load(i)
        x, y = seq.left_x(i), seq.y
        assert x == seq.x0
        assert np.array_equal(f.left[y:y + th, x:x + tw], seq.texture)
        assert np.array_equal(f.right[y:y + th, x - 10:x - 10 + tw], seq.texture)
        outside = np.ones(f.left.shape, bool)
        outside[y:y + th, x:x + tw] = False
        assert (f.left[outside] == 7).all()


def test_object_slides_and_wraps():
    seq = bmo.MovingObject(Flat(), 0.1, 12.0, 0, 20, vx_px=30.0)
    xs = [seq.left_x(i) for i in range(8)]
    assert xs[1] - xs[0] == 30
    assert all(0 <= x <= 200 - seq.size[0] for x in xs) and min(np.diff(xs)) < 0  # wrapped


@pytest.mark.parametrize("bad,word", [(["--cover", "1.0"], "--cover"), (["--span", "5:5"], "--span"),
                                      (["--span", "x"], "--span"), (["--depth-m", "0"], "--depth-m")])
def test_bad_arguments_are_one_line_and_exit_2(tmp_path, bad, word):
    p = subprocess.run([sys.executable, str(SCRIPT), str(tmp_path), *bad], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert word in p.stderr
