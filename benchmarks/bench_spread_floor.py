"""The ATE spread an ideal VO would show under noise: how far apart 10 runs of an unbiased estimator
land on a given path, the floor under ``bench_stability.py``'s max/min (issue 7).

    .venv/bin/python benchmarks/bench_spread_floor.py POSES [POSES ...] [--runs 10] [--trials 200]
        [--rot-sigma-deg 0.01] [--trans-sigma-m 0.002] [--seed 0] [--json FILE]

``POSES``: a ground-truth trajectory (KITTI poses file, or a dataset root whose poses/00.txt is
read). The simulated VO gets every frame-to-frame motion right up to a zero-mean Gaussian error of
its own (a rotation vector of ``--rot-sigma-deg`` per axis, a translation of ``--trans-sigma-m`` per
axis, drawn independently per frame), integrates them as odometry does, and is scored as ``vo eval``
scores (ATE RMSE after an SE3 alignment over every frame, ``vo.eval.metrics.ate``). Each trial is
``--runs`` such runs; printed per noise kind (rotation only, translation only, both at the given
sigmas): the mean ATE, the median over trials of the runs' coefficient of variation (std / mean)
and of their max/min, its 5-95 % range, and the share of trials whose max/min is at most 1.3.

Without a bias the ratio does not depend on the sigmas' scale (the ATE scales with them), only on
the path and on the mix of rotation and translation. An estimator whose errors are mostly this kind
of noise cannot have a smaller spread; one whose max/min is smaller is dominated by an error that
does not change from run to run (a bias). docs/vo_config.md, "Stability under noise", has what it
showed on the demo and kitti_urban.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from vo.backend.ba import so3_exp_batch  # noqa: E402
from vo.errors import InputError  # noqa: E402

TARGET = 1.3
"""Issue 7's max/min bound over 10 perturbations."""


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("poses", nargs="+", type=Path, help="KITTI poses files or dataset roots (poses/00.txt)")
    ap.add_argument("--runs", type=int, default=10, help="runs per trial (issue 7: 10)")
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--rot-sigma-deg", type=float, default=0.01, help="per axis and frame")
    ap.add_argument("--trans-sigma-m", type=float, default=0.002, help="per axis and frame")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    if args.runs < 2:
        fail("--runs must be >= 2")
    if args.trials < 1:
        fail("--trials must be >= 1")
    if not (args.rot_sigma_deg > 0 and args.trans_sigma_m > 0):
        fail("--rot-sigma-deg and --trans-sigma-m must be > 0")
    return args


def fail(message: str) -> None:
    """One line on stderr, exit code 2."""
    print(f"bench_spread_floor: {message}", file=sys.stderr)
    raise SystemExit(2)


def read_path(path: Path) -> np.ndarray:
    from vo.eval.io import read_kitti_poses

    file = path / "poses" / "00.txt" if path.is_dir() else path
    T = read_kitti_poses(file)
    if len(T) < 3:
        raise InputError(f"{file}: {len(T)} poses; the spread needs at least 3")
    return T


def noisy_odometry(T: np.ndarray, rot_sigma_rad: float, trans_sigma_m: float, runs: int,
                   rng: np.random.Generator) -> np.ndarray:
    """``runs`` trajectories (runs, n, 4, 4): ``T``'s frame-to-frame motions, each times an error
    ``exp(w) , t`` (w ~ N(0, rot_sigma^2 I), t ~ N(0, trans_sigma^2 I)) in the new frame, composed
    from ``T[0]``."""
    from vo.geometry import inv_T

    n = len(T)
    out = np.empty((runs, n, 4, 4))
    out[:, 0] = T[0]
    E = np.zeros((runs, 4, 4))
    E[:, 3, 3] = 1.0
    for i in range(1, n):
        D = inv_T(T[i - 1]) @ T[i]
        w = rng.normal(0.0, rot_sigma_rad, (runs, 3)) if rot_sigma_rad else np.zeros((runs, 3))
        E[:, :3, :3] = so3_exp_batch(w)
        E[:, :3, 3] = rng.normal(0.0, trans_sigma_m, (runs, 3)) if trans_sigma_m else 0.0
        out[:, i] = out[:, i - 1] @ D @ E
    return out


def spread(T: np.ndarray, rot_sigma_rad: float, trans_sigma_m: float, runs: int, trials: int,
           rng: np.random.Generator) -> dict:
    from vo.eval.metrics import ate

    ates = np.array([[ate(T, run, align="se3").rmse
                      for run in noisy_odometry(T, rot_sigma_rad, trans_sigma_m, runs, rng)]
                     for _ in range(trials)])
    ratio = ates.max(axis=1) / ates.min(axis=1)
    cv = ates.std(axis=1) / ates.mean(axis=1)
    return {
        "ate_mean_m": float(ates.mean()),
        "cv_median": float(np.median(cv)),
        "max_min_median": float(np.median(ratio)),
        "max_min_p5": float(np.percentile(ratio, 5)),
        "max_min_p95": float(np.percentile(ratio, 95)),
        "share_within_target": float(np.mean(ratio <= TARGET)),
    }


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        paths = [(p, read_path(p)) for p in args.poses]
    except InputError as e:
        fail(str(e))
    rng = np.random.default_rng(args.seed)
    rot = np.deg2rad(args.rot_sigma_deg)
    st = args.trans_sigma_m
    kinds = (("rotation", rot, 0.0), ("translation", 0.0, st), ("both", rot, st))
    print(f"{args.runs} runs per trial, {args.trials} trials, seed {args.seed}; per frame and axis "
          f"{args.rot_sigma_deg} deg, {st} m")
    print(f"{'path':24s} {'frames':>6} {'noise':12s} {'ATE mean':>9} {'CV':>5} {'max/min':>7} "
          f"{'5..95 %':>11} {'<=1.3':>6}")
    report = []
    for path, T in paths:
        for kind, sr, st in kinds:
            s = spread(T, sr, st, args.runs, args.trials, rng)
            report.append({"path": str(path), "frames": len(T), "noise": kind, **s})
            print(f"{path.name[:24]:24s} {len(T):6d} {kind:12s} {s['ate_mean_m']:9.4f} {s['cv_median']:5.2f} "
                  f"{s['max_min_median']:7.2f} {s['max_min_p5']:5.2f}..{s['max_min_p95']:<5.2f} "
                  f"{s['share_within_target']:6.3f}")
    if args.json:
        args.json.write_text(json.dumps({"args": {k: str(v) for k, v in vars(args).items()}, "rows": report},
                                        indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
