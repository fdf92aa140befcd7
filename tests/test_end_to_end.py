"""The whole product on a short rendered sequence: ``synth render`` -> ``synth check`` -> ``vo run``
-> ``vo eval``, through the command lines, with ATE and end-point bounds (measured value + a stated
margin) against the exact ground truth.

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


MEASURED = {"stereo": {"ate_m": 0.0268, "end_m": 0.0903}, "descriptor": {"ate_m": 0.0367, "end_m": 0.0620}}
"""The worst ATE (SE(3)-aligned RMSE) and end-point error measured over equally valid inputs: this
rendering (seed 7, 37.6 m: stereo 0.0173 / 0.068 m, descriptor 0.0359 / 0.060 m), six copies with one
pixel changed by 48 DN in 15 % of the images (stereo 0.015-0.023 / 0.057-0.081 m, descriptor
0.034-0.037 / 0.056-0.062 m) and a render under another PYTHONHASHSEED (stereo 0.0268 / 0.090 m).
The last two are what different runs of the same render give: synth's output depends on the hash
seed by single pixels (13 of these 96 images), and the stereo VO's figures move that much with them.
Render seeds 8 and 9 (other streets): stereo 0.016-0.019 / 0.058-0.068 m, descriptor 0.015-0.016 /
0.026-0.045 m."""

MARGIN = 1.3
"""Bound = the worst measured x 1.3: room for estimator changes that move the figures without being
regressions (a trade of a little here for more elsewhere, another OpenCV or BLAS build). A change
that costs more than that shows here. Re-measure when the estimator changes."""


@pytest.mark.parametrize("mode", sorted(MEASURED))
def test_vo_on_rendered_sequence_meets_ate_bound(short_street, tmp_path, mode):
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
    measured = MEASURED[mode]
    assert metrics["ate"]["rmse"] <= MARGIN * measured["ate_m"], (metrics["ate"], measured)
    # The estimate is metric (stereo): the end point, without any alignment.
    end_err = float(np.linalg.norm(est[-1, :3, 3] - gt[-1, :3, 3]))
    assert end_err <= MARGIN * measured["end_m"], (end_err, measured)
