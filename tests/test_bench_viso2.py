"""benchmarks/bench_viso2.py's argument errors (libviso2 itself is not built in CI): a clear one-line
message and exit code 2, before any dataset is read."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_viso2.py"


@pytest.fixture
def lib(tmp_path) -> Path:
    """A file where the library should be: the argument checks come before it is loaded."""
    path = tmp_path / "libviso2_wrapper.so"
    path.write_text("")
    return path


def run(*args: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "SYNTHVO_VISO2_LIB"}
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True, env=env,
                          timeout=120)


def test_missing_library_option_says_how_to_build_it():
    p = run()
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "--viso2-lib" in lines[0] and "build_viso2.sh" in lines[0]


def test_library_path_that_does_not_exist_is_named(tmp_path):
    missing = tmp_path / "libviso2_wrapper.so"
    p = run("--viso2-lib", str(missing))
    assert p.returncode == 2
    assert str(missing) in p.stderr and "build_viso2.sh" in p.stderr


def test_file_that_is_not_a_shared_library_is_refused(tmp_path):
    fake = tmp_path / "libviso2_wrapper.so"
    fake.write_text("not a library\n")
    p = run("--viso2-lib", str(fake))
    assert p.returncode == 2
    assert len(p.stderr.strip().splitlines()) == 1 and str(fake) in p.stderr


@pytest.mark.parametrize("repeat", ["0", "-1"])
def test_repeat_below_one_is_refused(lib, repeat):
    p = run("--viso2-lib", str(lib), "--repeat", repeat)
    assert p.returncode == 2 and "--repeat" in p.stderr


@pytest.mark.parametrize("every", ["0", "-2"])
def test_every_below_one_is_refused(lib, every):
    p = run("--viso2-lib", str(lib), "--every", every)
    assert p.returncode == 2 and "--every" in p.stderr


def test_data_root_without_ground_truth_is_named(lib, tmp_path):
    root = tmp_path / "mine"
    (root / "sequences" / "00").mkdir(parents=True)
    p = run("--viso2-lib", str(lib), "--data", str(root))
    assert p.returncode == 2
    assert len(p.stderr.strip().splitlines()) == 1 and str(root) in p.stderr and "poses/00.txt" in p.stderr


@pytest.mark.parametrize("drop", ["1.0", "-0.1"])
def test_drop_outside_a_share_is_refused(lib, drop):
    p = run("--viso2-lib", str(lib), "--drop", drop)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "--drop" in p.stderr


@pytest.mark.parametrize("px", ["9", "nan"])
def test_a_right_column_shift_beyond_8_px_is_refused(lib, px):
    p = run("--viso2-lib", str(lib), "--right-col-shift", px)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "--right-col-shift" in p.stderr


def test_bad_configuration_of_our_side_is_named(lib):
    p = run("--viso2-lib", str(lib), "--set", "frontend.no_such_key=1")
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "frontend.no_such_key" in lines[0] and lines[0].startswith("bench_viso2.py:")
    p = run("--viso2-lib", str(lib), "--set", "frontend.corners_per_cell=zero")
    assert p.returncode == 2 and "frontend.corners_per_cell" in p.stderr


def test_a_rig_with_a_shifted_right_principal_point_is_refused(lib, tmp_path):
    """libviso2 has one principal point: VISO2-S on such a rig would measure the shift as disparity."""
    sys.path.insert(0, str(SCRIPT.parent.parent / "tests"))
    from dataclasses import replace

    from test_dataset_vo import make_sequence

    from vo.kitti_format import format_calib, read_calib

    root = make_sequence(tmp_path / "data")
    (root / "poses").mkdir()
    (root / "poses" / "00.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n" * 3)
    calib_path = root / "sequences" / "00" / "calib.txt"
    calib = read_calib(calib_path)
    P1 = calib.P1.copy()
    P1[0, 2] += 2.0
    calib_path.write_text(format_calib(replace(calib, P1=P1)))
    p = run("--viso2-lib", str(lib), "--data", str(root))
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and str(root) in lines[0] and "P1[0,2]" in lines[0]


def test_every_kth_frame_keeps_indices_times_and_frame_numbers():
    sys.path.insert(0, str(SCRIPT.parent))
    from bench_stability import EveryKth, FirstFrames

    from vo.dataset import StereoFrame

    class Base:
        times_s = np.arange(10) * 0.1
        calib = "calib of the base"

        def __len__(self):
            return 10

        def load(self, i):
            img = np.full((2, 3), i, np.uint8)
            return StereoFrame(index=i, t_s=float(self.times_s[i]), left=img, right=img)

    ds = EveryKth(Base(), 3)
    assert len(ds) == 4 and ds.indices.tolist() == [0, 3, 6, 9]
    np.testing.assert_allclose(ds.times_s, [0.0, 0.3, 0.6, 0.9], rtol=0, atol=1e-12)
    f = ds.load(2)
    assert f.index == 2 and f.t_s == pytest.approx(0.6) and int(f.left[0, 0]) == 6
    assert ds.calib == "calib of the base"
    assert len(FirstFrames(ds, 2)) == 2 and FirstFrames(ds, 2).load(1).left[0, 0] == 3
    with pytest.raises(ValueError, match="at least 1"):
        EveryKth(Base(), 0)
