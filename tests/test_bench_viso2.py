"""benchmarks/bench_viso2.py's argument errors (libviso2 itself is not built in CI): a clear one-line
message and exit code 2, before any dataset is read."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_viso2.py"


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
def test_repeat_below_one_is_refused(tmp_path, repeat):
    lib = tmp_path / "libviso2_wrapper.so"
    lib.write_text("")
    p = run("--viso2-lib", str(lib), "--repeat", repeat)
    assert p.returncode == 2 and "--repeat" in p.stderr
