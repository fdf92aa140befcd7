"""Shared test fixtures, and what a CI run must have.

Real reference data (../shared/data) is found through SYNTHVO_REFDATA. On a developer's machine,
tests that need something absent (the reference data, a test extra such as evo, gtsam or pyceres,
a shipped scene file) skip with a reason, so a partial set-up still runs the rest. Under CI
(``CI=true``, set by .ci/run) nothing may be absent: the run stops before the first test with one
line per missing piece, and a skip that happens anyway fails the run (no green by skipping).
"""

from __future__ import annotations

import importlib
import os
from pathlib import Path

import pytest

os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")  # before anything imports pyrender / OpenGL

REPO = Path(__file__).resolve().parents[1]
SCENES = REPO / "scenes"

SHIPPED_SCENES = ("kitti_urban", "indoor_handheld", "low_texture", "exposure_change", "fast_rotation_blur")
"""The scene files scenes/README.md lists as shipped (tests/test_vo_scenes.py checks the two agree)."""

TEST_EXTRAS = ("evo", "gtsam", "pyceres")
"""The packages of pyproject's ``[test]`` extra that tests import (the references they compare with)."""

KITTI_SNIPPET_CALIB = Path("kitti-snippet", "sequences", "00", "calib.txt")


def in_ci() -> bool:
    """True under CI (``CI=true``, as .ci/run and most CI services set it)."""
    return os.environ.get("CI", "").strip().lower() in {"1", "true", "yes"}


def absent(reason: str) -> None:
    """Skip the test for ``reason`` on a developer's machine; fail it under CI."""
    if in_ci():
        pytest.fail(f"CI=true: {reason}", pytrace=False)
    pytest.skip(reason)


def _refdata() -> tuple[Path | None, str]:
    """The reference data folder, or None and why not."""
    value = os.environ.get("SYNTHVO_REFDATA")
    if not value:
        return None, "SYNTHVO_REFDATA is not set (scripts/test.sh sets it to ../shared/data when that exists)"
    path = Path(value)
    if not path.is_dir():
        return None, f"SYNTHVO_REFDATA={value}: no such folder (the reference data, ../shared/data)"
    return path, ""


def missing_for_ci() -> list[str]:
    """One line per piece a full run needs and does not find: reference data, test extras, scenes."""
    missing = []
    path, why = _refdata()
    if path is None:
        missing.append(why)
    else:
        if not (path / KITTI_SNIPPET_CALIB).is_file():
            missing.append(f"{path / KITTI_SNIPPET_CALIB}: the KITTI snippet is not in SYNTHVO_REFDATA")
        if not (path / "trajectories").is_dir():
            missing.append(f"{path / 'trajectories'}: evo's test trajectories are not in SYNTHVO_REFDATA")
    for name in TEST_EXTRAS:
        try:
            importlib.import_module(name)
        except ImportError as e:
            missing.append(f"test extra {name!r} cannot be imported ({e}): pip install -e '.[test]'")
    for name in SHIPPED_SCENES:
        if not (SCENES / f"{name}.yaml").is_file():
            missing.append(f"{SCENES / name}.yaml: shipped scene file missing")
    return missing


def pytest_configure(config: pytest.Config) -> None:
    if in_ci():
        missing = missing_for_ci()
        if missing:
            raise pytest.UsageError("\n".join(f"CI=true, missing: {m}" for m in missing))


_skipped: list[str] = []


def _note_skip(report) -> None:
    if report.skipped and not hasattr(report, "wasxfail"):
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
        _skipped.append(f"{report.nodeid}: {reason}")


def pytest_runtest_logreport(report) -> None:
    _note_skip(report)


def pytest_collectreport(report) -> None:
    _note_skip(report)


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    if in_ci() and _skipped and exitstatus == pytest.ExitCode.OK:
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


def pytest_terminal_summary(terminalreporter, exitstatus: int, config: pytest.Config) -> None:
    if in_ci() and _skipped:
        n = len(_skipped)
        terminalreporter.write_line(f"CI=true: {n} skipped, and under CI a skip fails the run:", red=True)
        for line in _skipped:
            terminalreporter.write_line(f"  {line}", red=True)


@pytest.fixture(scope="session")
def refdata() -> Path:
    """The reference data folder (SYNTHVO_REFDATA), or skip (fail under CI)."""
    path, why = _refdata()
    if path is None:
        absent(why)
    return path


@pytest.fixture(scope="session")
def kitti_snippet(refdata: Path) -> Path:
    """Root of the real 51-frame KITTI stereo snippet (KITTI odometry layout)."""
    if not (refdata / KITTI_SNIPPET_CALIB).is_file():
        absent(f"{refdata / KITTI_SNIPPET_CALIB}: KITTI snippet not found in SYNTHVO_REFDATA")
    return refdata / "kitti-snippet"


@pytest.fixture(scope="session")
def trajectories(refdata: Path) -> Path:
    """evo's real test trajectories (KITTI, TUM, EuRoC)."""
    path = refdata / "trajectories"
    if not path.is_dir():
        absent(f"{path}: trajectories not found in SYNTHVO_REFDATA")
    return path


# kitti_urban shortened to about 38 m of street with one turn (48 frames at 10 Hz): long enough for a
# well-posed SE(3) alignment of the ATE, short enough for the test suite.
SHORT_STREET = [
    "lidar.azimuth_steps=500",
    "trajectory.waypoints_m=[[0, 0], [25, 0], [25, 20]]",
    "trajectory.stops=[]",
    "trajectory.speed_profile=[{from_m: 0, speed_mps: 8.0}]",
]

# Half of KITTI's resolution; pixel centres stay put, so c' = (c + 0.5) / 2 - 0.5.
HALF_KITTI = [
    "rig.resolution_px=[620, 188]",
    "rig.fx_px=359.428",
    "rig.fy_px=359.428",
    f"rig.cx_px={(607.19 + 0.5) / 2 - 0.5}",
    f"rig.cy_px={(185.22 + 0.5) / 2 - 0.5}",
]


def _render_short_street(tmp_path_factory, name: str, extra: list[str]) -> Path:
    from synth.cli import main as synth_main

    root = tmp_path_factory.mktemp(name) / "data"
    argv = ["render", str(SCENES / "kitti_urban.yaml"), "--out", str(root), "--seed", "7", "--quiet"]
    for s in extra + SHORT_STREET:
        argv += ["--set", s]
    assert synth_main(argv) == 0
    return root


@pytest.fixture(scope="session")
def short_street(tmp_path_factory) -> Path:
    """Dataset root of the short kitti_urban street rendered at KITTI resolution (1241x376)."""
    return _render_short_street(tmp_path_factory, "short_street", [])


@pytest.fixture(scope="session")
def short_street_half(tmp_path_factory) -> Path:
    """The same street rendered at half KITTI resolution (620x188), intrinsics scaled with it."""
    return _render_short_street(tmp_path_factory, "short_street_half", HALF_KITTI)


def copy_layout(src_root: Path, dst_root: Path, folders: dict[str, str]) -> tuple[Path, Path]:
    """Sequence 00 of ``src_root`` copied to ``dst_root`` with its folders renamed as ``folders``
    says (``{"image_0": "image_2"}``) and its times.txt: (source, destination) sequence folders. The
    caller writes the calib.txt it needs."""
    import shutil

    src, dst = src_root / "sequences" / "00", dst_root / "sequences" / "00"
    dst.mkdir(parents=True)
    for a, b in folders.items():
        shutil.copytree(src / a, dst / b)
    shutil.copy(src / "times.txt", dst / "times.txt")
    return src, dst

