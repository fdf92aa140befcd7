"""The stereo VO on a short rendered street at HALF KITTI resolution (620x188): the point budget and
the absolute thresholds of the back end must not depend on the image size (``grid_min_cells``), so
no frame is lost and the ATE is as at full resolution (tests/test_end_to_end.py)."""

from __future__ import annotations

import numpy as np
import pytest

from vo.config import VOConfig
from vo.dataset import open_sequence
from vo.eval.io import read_kitti_poses
from vo.eval.metrics import ate
from vo.frontend.detect import grid_geometry
from vo.pipeline import run_sequence


def test_stereo_vo_at_half_resolution_loses_no_frame(short_street_half):
    half_res = short_street_half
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
    # Bounds: the worst measured x 1.3, as in tests/test_end_to_end.py (and for its reasons). Measured
    # ATE 0.0456 m on this rendering and on a render under another PYTHONHASHSEED (0.039-0.047 m in
    # earlier builds; with 30 px cells: 8 frames lost, 1.2 m); end point 0.116 and 0.123 m of 37.6 m.
    assert e <= 1.3 * 0.0456, f"ATE {e:.4f} m"
    end = float(np.linalg.norm(res.T_c0_ci[-1, :3, 3] - gt[-1, :3, 3]))
    assert end <= 1.3 * 0.123, f"end-point error {end:.3f} m"
