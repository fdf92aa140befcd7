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
a spread, not the estimator's figure: before the rig's disparity offset became an unknown of the BA
(stereo to 10 m until an online estimate had 100 samples) this street's stereo ATE was 0.015-0.063 m
over VO seeds 0..9; now 0.015-0.028 m over seeds 0..2 and four inputs. Three seeds, bounded on their
median and on their worst, say what a user gets and how far it can fall."""

MEASURED = {
    "stereo": {"median": {"ate_m": 0.0187, "end_m": 0.068}, "max": {"ate_m": 0.0282, "end_m": 0.093}},
    "descriptor": {"median": {"ate_m": 0.0786, "end_m": 0.132}, "max": {"ate_m": 0.0789, "end_m": 0.137}},
}
"""The worst median and the worst maximum over seeds 0, 1, 2 of the ATE (SE(3)-aligned RMSE) and of
the end-point error, measured over equally valid inputs: this rendering (seed 7, 37.6 m, 48 frames)
clean and with +-1 gray level of seeded noise in every pixel (``vo.faults`` noise seeds, as
``benchmarks/bench_stability.py --kind noise``). Stereo (the disparity offset estimated from each
window with its oldest keyframe held, ``stereo.disparity_offset_gauge_keyframes=1``, and averaged
over windows; stereo to 60 m from frame 0), ATE per input as (seeds 0, 1, 2): clean
0.0186/0.0155/0.0265 m (end 0.068/0.032/0.093 m); noise 1: 0.0146/0.0166/0.0282 (end
0.054/0.063/0.072); noise 2: 0.0164/0.0161/0.0252 (0.062/0.061/0.059); noise 3: 0.0165/0.0187/0.0232
(0.054/0.066/0.078). The version before (the offset the window's own, with both held keyframes):
clean 0.0171/0.0142/0.0307 m (end 0.040/0.043/0.115 m); noise 1: 0.0203/0.0161/0.0357 (end up to
0.091); noise 2: 0.0295/0.0202/0.0265 (0.062); noise 3: 0.0195/0.0204/0.0209 (0.068), worst median
and maximum 0.0265 / 0.0357 m (end 0.074 / 0.115 m); before that (offset estimated online, stereo to 10 m
until then) the worst median and maximum were 0.0585 / 0.0631 m (end 0.207 / 0.215 m), with two
clusters (~0.015-0.02 and ~0.04-0.06 m) from the fragile two-keyframe decision of
docs/vo_config.md's stability section. Descriptor (stereo observations to 10 m,
``descriptor.max_stereo_depth_m``; clean and noise 1, 2, 3): 0.0437/0.0493/0.0557,
0.0579/0.0560/0.0650, 0.0786/0.0789/0.0786, 0.0295/0.0295/0.0341 m (end 0.028-0.137 m); before:
worst median / maximum 0.0757 / 0.0767 m (end 0.134 / 0.140 m)."""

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
