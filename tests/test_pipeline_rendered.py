"""The stereo VO on a short rendered street at HALF KITTI resolution (620x188): the point budget and
the absolute thresholds of the back end must not depend on the image size (``grid_min_cells``), so
no frame is lost and the ATE is as at full resolution (tests/test_end_to_end.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from synth.cli import main as synth_main
from vo.config import VOConfig
from vo.dataset import open_sequence
from vo.eval.io import read_kitti_poses
from vo.eval.metrics import ate
from vo.frontend.detect import grid_geometry
from vo.pipeline import run_sequence

SCENES = Path(__file__).resolve().parents[1] / "scenes"

# Half resolution: pixel centres stay put, so c' = (c + 0.5) / 2 - 0.5.
HALF_KITTI_SHORT_STREET = [
    "rig.resolution_px=[620, 188]",
    "rig.fx_px=359.428",
    "rig.fy_px=359.428",
    f"rig.cx_px={(607.19 + 0.5) / 2 - 0.5}",
    f"rig.cy_px={(185.22 + 0.5) / 2 - 0.5}",
    "lidar.azimuth_steps=500",
    "trajectory.waypoints_m=[[0, 0], [25, 0], [25, 20]]",
    "trajectory.stops=[]",
    "trajectory.speed_profile=[{from_m: 0, speed_mps: 8.0}]",
]


@pytest.fixture(scope="module")
def half_res(tmp_path_factory):
    root = tmp_path_factory.mktemp("half") / "data"
    argv = ["render", str(SCENES / "kitti_urban.yaml"), "--out", str(root), "--seed", "7", "--quiet"]
    for s in HALF_KITTI_SHORT_STREET:
        argv += ["--set", s]
    assert synth_main(argv) == 0
    return root


def test_stereo_vo_at_half_resolution_loses_no_frame(half_res):
    ds = open_sequence(half_res, "00")
    assert ds.camera.fx == pytest.approx(359.428)
    cfg = VOConfig()
    assert grid_geometry(620, 188, cfg.frontend)[0] < cfg.frontend.grid_cell_px  # the finer grid is used
    res = run_sequence(ds, cfg, "stereo")
    gt = read_kitti_poses(half_res / "poses" / "00.txt")
    assert res.T_c0_ci.shape == gt.shape and len(gt) > 40
    assert not res.lost.any(), [f.index for f in res.frames if f.lost]
    assert min(f.inliers for f in res.frames[1:]) >= 50
    e = ate(gt, res.T_c0_ci, align="se3").rmse
    assert e <= 0.06, f"ATE {e:.3f} m"  # measured 0.039-0.047 m; with 30 px cells: 8 frames lost, 1.2 m
    end = float(np.linalg.norm(res.T_c0_ci[-1, :3, 3] - gt[-1, :3, 3]))
    assert end <= 0.01 * 37.6, f"end-point error {end:.3f} m"  # 1 % of the 37.6 m path
