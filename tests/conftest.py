"""Shared test fixtures.

Real reference data (../shared/data) is found through SYNTHVO_REFDATA; tests that need it skip with a
reason when it is absent, so a fresh clone without it still passes.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")  # before anything imports pyrender / OpenGL

REPO = Path(__file__).resolve().parents[1]
SCENES = REPO / "scenes"


def _refdata() -> Path | None:
    value = os.environ.get("SYNTHVO_REFDATA")
    if not value:
        return None
    path = Path(value)
    return path if path.is_dir() else None


@pytest.fixture(scope="session")
def refdata() -> Path:
    """The reference data folder (SYNTHVO_REFDATA), or skip."""
    path = _refdata()
    if path is None:
        pytest.skip("SYNTHVO_REFDATA is not set to the reference data folder (../shared/data)")
    return path


@pytest.fixture(scope="session")
def kitti_snippet(refdata: Path) -> Path:
    """Root of the real 51-frame KITTI stereo snippet (KITTI odometry layout)."""
    path = refdata / "kitti-snippet"
    if not (path / "sequences" / "00" / "calib.txt").is_file():
        pytest.skip(f"{path}: KITTI snippet not found in SYNTHVO_REFDATA")
    return path


@pytest.fixture(scope="session")
def trajectories(refdata: Path) -> Path:
    """evo's real test trajectories (KITTI, TUM, EuRoC)."""
    path = refdata / "trajectories"
    if not path.is_dir():
        pytest.skip(f"{path}: trajectories not found in SYNTHVO_REFDATA")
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
