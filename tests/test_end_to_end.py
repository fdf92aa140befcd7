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


SEEDS = (0, 1, 2)
"""The VO seeds each mode runs with (``VOConfig.seed``: RANSAC's samples). One seed is one sample of
a spread, not the estimator's figure: on this street the stereo VO's ATE is 0.015-0.063 m over VO
seeds 0..9 (seed 0: 0.062 m), so a bound on one seed's run is either loose or flaky. Three seeds,
bounded on their median and on their worst, say what a user gets and how far it can fall."""

MEASURED = {
    "stereo": {"median": {"ate_m": 0.0585, "end_m": 0.207}, "max": {"ate_m": 0.0631, "end_m": 0.215}},
    "descriptor": {"median": {"ate_m": 0.0757, "end_m": 0.134}, "max": {"ate_m": 0.0767, "end_m": 0.140}},
}
"""The worst median and the worst maximum over seeds 0, 1, 2 of the ATE (SE(3)-aligned RMSE) and of
the end-point error, measured over equally valid inputs: this rendering (seed 7, 37.6 m, 48 frames)
clean and with +-1 gray level of seeded noise in every pixel (noise seeds 1..5 of
``benchmarks/bench_stability.py``'s ``PerturbedSequence``; the renders of one scene differ from
process to process by single pixels, which moves the figures as much). Stereo, ATE per input as
(seeds 0, 1, 2): clean 0.062, 0.020, 0.017 m (end 0.20, 0.07, 0.06 m); noise 1..5: 0.042/0.039/0.042,
0.014/0.015/0.014, 0.020/0.019/0.021, 0.034/0.041/0.041, 0.017/0.061/0.059 m (end up to 0.215 m);
clean, seeds 3..9: 0.0555, 0.0631, 0.0175, 0.0147, 0.0152, 0.0184, 0.0555 m (end up to 0.204 m).
The two clusters (~0.015-0.02 and ~0.04-0.06 m) are the fragile two-keyframe decision of
docs/vo_config.md's stability section. Descriptor (clean and noise 1, 2): 0.030/0.031/0.031,
0.038/0.049/0.057, 0.071/0.076/0.077 m (end 0.043-0.140 m)."""

MARGIN = 1.3
"""Bound = the worst measured x 1.3: room for estimator changes that move the figures without being
regressions (a trade of a little here for more elsewhere, another OpenCV or BLAS build). A change
that costs more than that shows here. Re-measure when the estimator changes."""


def _run_and_score(rendered, out, mode: str, seed: int) -> tuple[float, float]:
    """(ATE m through ``vo eval --align se3``, end-point error m without alignment) of one run."""
    gt = read_kitti_poses(rendered / "poses" / "00.txt")
    assert vo_main(["run", str(rendered), "--mode", mode, "--out", str(out), "--quiet",
                    "--set", f"seed={seed}"]) == 0
    est = read_kitti_poses(out / "00.txt")
    assert est.shape == gt.shape and len(gt) > 40
    stats = json.loads((out / "00_stats.json").read_text())
    assert stats["totals"]["lost_frames"] == 0
    assert stats["config"]["seed"] == seed  # the seed is recorded with the run
    report = out / "eval.json"
    rc = vo_main(["eval", "--gt", str(rendered / "poses" / "00.txt"), "--est", str(out / "00.txt"),
                  "--align", "se3", "--json", str(report)])
    assert rc == 0
    metrics = json.loads(report.read_text())
    assert metrics["n_poses"] == len(gt)
    # The estimate is metric (stereo): the end point, without any alignment.
    return float(metrics["ate"]["rmse"]), float(np.linalg.norm(est[-1, :3, 3] - gt[-1, :3, 3]))


@pytest.mark.parametrize("mode", sorted(MEASURED))
def test_vo_on_rendered_sequence_meets_ate_bound(short_street, tmp_path, mode):
    scores = np.array([_run_and_score(short_street, tmp_path / f"{mode}_{s}", mode, s) for s in SEEDS])
    measured = MEASURED[mode]
    for stat, value in (("median", np.median(scores, axis=0)), ("max", scores.max(axis=0))):
        ate_m, end_m = value
        bound = measured[stat]
        assert ate_m <= MARGIN * bound["ate_m"], (stat, "ATE", scores[:, 0].tolist(), bound)
        assert end_m <= MARGIN * bound["end_m"], (stat, "end point", scores[:, 1].tolist(), bound)
