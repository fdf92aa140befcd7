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
