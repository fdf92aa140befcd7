"""The whole product on a short rendered sequence: ``synth render`` -> ``synth check`` -> ``vo run``
-> ``vo eval``, through the command lines, with an ATE bound measured against the exact ground truth.

kitti_urban at its KITTI resolution, shortened to about 38 m of street with one turn (48 frames,
the ``short_street`` fixture of conftest.py), so that the SE(3) alignment of the ATE is well posed
and the test stays short.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from synth.cli import main as synth_main
from vo.cli import main as vo_main
from vo.eval.io import read_kitti_poses


def test_rendered_sequence_passes_its_self_check(short_street):
    assert synth_main(["check", str(short_street)]) == 0


@pytest.mark.parametrize("mode, ate_bound_m", [("stereo", 0.05), ("descriptor", 0.20)])
def test_vo_on_rendered_sequence_meets_ate_bound(short_street, tmp_path, mode, ate_bound_m):
    rendered = short_street
    gt = read_kitti_poses(rendered / "poses" / "00.txt")
    out = tmp_path / mode
    assert vo_main(["run", str(rendered), "--mode", mode, "--out", str(out), "--quiet"]) == 0
    est = read_kitti_poses(out / "00.txt")
    assert est.shape == gt.shape and len(gt) > 40
    stats = json.loads((out / "00_stats.json").read_text())
    assert stats["totals"]["lost_frames"] == 0

    report = tmp_path / "eval.json"
    rc = vo_main(["eval", "--gt", str(rendered / "poses" / "00.txt"), "--est", str(out / "00.txt"),
                  "--align", "se3", "--json", str(report)])
    assert rc == 0
    metrics = json.loads(report.read_text())
    assert metrics["n_poses"] == len(gt)
    assert metrics["ate"]["rmse"] <= ate_bound_m, metrics["ate"]
    # The estimate is metric (stereo): the end point is within 1 % of the path length.
    end_err = float(np.linalg.norm(est[-1, :3, 3] - gt[-1, :3, 3]))
    assert end_err <= 0.01 * metrics["length_m"], (end_err, metrics["length_m"])
