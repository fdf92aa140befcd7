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


class FlatMono:
    """A mono + LIDAR sequence: constant images, a LIDAR at camera 0 (Tr = identity), fx = 400."""

    P0 = np.array([[400.0, 0, 99.5, 0], [0, 400.0, 59.5, 0], [0, 0, 1, 0]])
    T_c0_lidar = np.eye(4)

    def __len__(self) -> int:
        return 5

    def load(self, index: int):
        from vo.dataset import MonoLidarFrame

        scan = np.array([[0.0, 0.0, 30.0], [0.0, 0.0, 5.0], [40.0, 0.0, 20.0]], np.float32)
        return MonoLidarFrame(index, 0.1 * index, np.full((120, 200), 7, np.uint8), scan, None)


def test_mono_lidar_object_hides_the_lidar_points_behind_it():
    seq = bmo.MovingObject(FlatMono(), 0.3, 12.0, 1, 3)
    assert seq.mono and seq.disparity_px == 0.0
    x, y = seq.left_x(1), seq.y
    tw, th = seq.size
    assert x <= 99.5 < x + tw and y <= 59.5 < y + th  # the optical axis passes through the object
    f = seq.load(1)
    assert np.array_equal(f.image[y:y + th, x:x + tw], seq.texture)
    # behind it on the axis: moved onto its plane; in front of it, or outside its box: kept
    assert np.allclose(f.scan_xyz[0], [0.0, 0.0, 12.0], atol=1e-5)
    assert np.allclose(f.scan_xyz[1:], FlatMono().load(1).scan_xyz[1:])
    assert np.array_equal(seq.load(0).scan_xyz, FlatMono().load(0).scan_xyz)
