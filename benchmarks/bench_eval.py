"""Benchmark: every ``vo eval`` metric on KITTI 00 (4541 poses) in one call, next to evo on the same files.

Two comparisons, each the median of ``--repeats`` runs in this same benchmark run:

1. command lines, as a user runs them: one ``vo eval --json`` (ATE, rotation ATE, RPE, KITTI drift,
   rel drift) against ``evo_ape kitti GT EST -a`` plus ``evo_rpe kitti GT EST`` (ATE and RPE only);
2. in-process Python: ``load_pair`` + ``evaluate`` against evo's readers + ``main_ape.ape`` +
   ``main_rpe.rpe`` (translation ATE with SE(3) alignment and 1-frame RPE).

Usage: ``SYNTHVO_REFDATA=../shared/data .venv/bin/python benchmarks/bench_eval.py [--repeats 5]``
"""

from __future__ import annotations

import argparse
import copy
import json
import logging
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BIN = Path(sys.executable).parent


def _median_s(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _run(cmd: list[str]) -> None:
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--data", default=os.path.join(os.environ.get("SYNTHVO_REFDATA", "../shared/data"), "trajectories")
    )
    p.add_argument("--est", default="KITTI_00_ORB.txt")
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args()
    gt = Path(args.data) / "KITTI_00_gt.txt"
    est = Path(args.data) / args.est
    if not gt.is_file() or not est.is_file():
        print(f"bench_eval: {gt} or {est} not found (set SYNTHVO_REFDATA)", file=sys.stderr)
        return 2
    logging.getLogger("evo").setLevel(logging.ERROR)

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "m.json"
        ours_cli = _median_s(
            lambda: _run(
                [str(BIN / "vo"), "eval", "--gt", str(gt), "--est", str(est), "--json", str(out), "--quiet"]
            ),
            args.repeats,
        )
        d = json.loads(out.read_text())

        def evo_cli():
            _run([str(BIN / "evo_ape"), "kitti", str(gt), str(est), "-a", "--no_warnings"])
            _run([str(BIN / "evo_rpe"), "kitti", str(gt), str(est), "--no_warnings"])

        evo_cli_s = _median_s(evo_cli, args.repeats)

    from evo import main_ape, main_rpe
    from evo.core import metrics
    from evo.tools import file_interface as fi

    from vo.eval.evaluate import evaluate, load_pair

    def ours_api():
        pair = load_pair(gt, est, "kitti")
        return evaluate(pair.T_ref, pair.T_est, "se3")

    def evo_api():
        ref, e = fi.read_kitti_poses_file(gt), fi.read_kitti_poses_file(est)
        a = main_ape.ape(
            copy.deepcopy(ref), copy.deepcopy(e), metrics.PoseRelation.translation_part, align=True
        )
        r = main_rpe.rpe(
            ref, e, metrics.PoseRelation.translation_part, delta=1, delta_unit=metrics.Unit.frames
        )
        return a, r

    ours_api_s = _median_s(ours_api, args.repeats)
    evo_api_s = _median_s(evo_api, args.repeats)
    a, r = evo_api()
    print(f"KITTI 00, {d['n_poses']} poses, {est.name}; median of {args.repeats} runs")
    print(f"  ATE se3 rmse   ours {d['ate']['rmse']:.9f} m   evo {a.stats['rmse']:.9f} m")
    print(f"  RPE 1 f rmse   ours {d['rpe']['trans']['rmse']:.9f} m   evo {r.stats['rmse']:.9f} m")
    print(
        f"  KITTI          t_err {d['kitti']['t_err_pct']:.4f} %"
        f"  r_err {d['kitti']['r_err_deg_per_100m']:.4f} deg/100m"
    )
    print(
        f"  command line:  vo eval (all metrics) {ours_cli:.3f} s   evo_ape -a + evo_rpe {evo_cli_s:.3f} s"
        f"   ratio {evo_cli_s / ours_cli:.1f}x"
    )
    print(
        f"  Python API:    evaluate (all metrics) {ours_api_s:.3f} s   evo ape + rpe {evo_api_s:.3f} s"
        f"   ratio {evo_api_s / ours_api_s:.1f}x"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
