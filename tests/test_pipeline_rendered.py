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
    assert grid_geometry(620, 188, cfg.frontend)[0] < 30  # the finer grid is used
    res = run_sequence(ds, cfg, "stereo")
    grid = res.stats_dict()["effective"]["frontend"]  # and recorded as what ran
    assert grid["grid_cell_px"] == 12 and grid["grid_cells"] >= 800 and grid["grid_cell_px_auto"]
    gt = read_kitti_poses(half_res / "poses" / "00.txt")
    assert res.T_c0_ci.shape == gt.shape and len(gt) > 40
    assert not res.lost.any(), [f.index for f in res.frames if f.lost]
    assert min(f.inliers for f in res.frames[1:]) >= 50
    e = ate(gt, res.T_c0_ci, align="se3").rmse
    # Bounds: the worst measured x 1.3, as in tests/test_end_to_end.py (and for its reasons). Measured
    # with the disparity offset estimated from each window with its oldest keyframe held and averaged
    # over windows (stereo.disparity_offset_gauge_keyframes=1, disparity_offset_fusion=average), on
    # this rendering clean and under +-1 gray level of seeded noise (vo.faults seeds 1..3): ATE
    # 0.0319, 0.0308, 0.0224, 0.0678 m, end point 0.134, 0.126, 0.063, 0.237 m of 37.6 m (the
    # estimate +0.05..+0.09 px over the first windows, within 0.03 px of 0 at the end). The version
    # before (the window's own estimate with both held keyframes): 0.0525, 0.0557, 0.0318, 0.0942 m,
    # end 0.197, 0.190, 0.111, 0.319 m, the estimate +0.06..+0.13 px; with the offset held at its
    # true 0 and stereo to 60 m: 0.016-0.033 m, end 0.039-0.082 m (docs/vo_config.md, "One
    # configuration"). With 30 px cells: 8 frames lost, 1.2 m.
    assert e <= 1.3 * 0.0678, f"ATE {e:.4f} m"
    end = float(np.linalg.norm(res.T_c0_ci[-1, :3, 3] - gt[-1, :3, 3]))
    assert end <= 1.3 * 0.237, f"end-point error {end:.3f} m"


def test_the_vo_seed_draws_ransac_and_the_same_seed_gives_the_same_bytes(short_street_half):
    from dataclasses import replace

    from vo.eval.io import format_kitti_poses

    ds = open_sequence(short_street_half, "00")
    gt = read_kitti_poses(short_street_half / "poses" / "00.txt")
    runs = {s: run_sequence(ds, replace(VOConfig(), seed=s), "stereo") for s in (0, 1)}
    again = run_sequence(ds, replace(VOConfig(), seed=1), "stereo")
    assert format_kitti_poses(again.T_c0_ci) == format_kitti_poses(runs[1].T_c0_ci)
    # Another seed: other RANSAC samples, so another (valid) run; repeats of ``vo ablate`` rely on it.
    assert np.abs(runs[0].T_c0_ci - runs[1].T_c0_ci).max() > 1e-6
    for res in runs.values():
        assert not res.lost.any() and ate(gt, res.T_c0_ci, align="se3").rmse <= 0.06
