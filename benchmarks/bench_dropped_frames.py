"""The VO on a camera that drops frames: each sequence with a share of its frames left out (seeded),
the rest keeping their true timestamps, predicted counting time (the default) and counting frames.

    .venv/bin/python benchmarks/bench_dropped_frames.py DATA [DATA ...] [--mode stereo]
        [--frames 300] [--drop 0.1 0.25] [--seeds 1 2 3 4] [--set KEY=VALUE ...] [--json FILE]

For each dataset (a root in the KITTI layout with ground truth, sequence ``--sequence``), each share
in ``--drop`` and each seed in ``--seeds``, frames are dropped independently with that probability
(frames 0 and 1 always kept) from the first ``--frames``; the VO (``--mode``: stereo, descriptor or
mono_lidar) runs on what is left twice: with the constant-velocity prediction scaled by the time
since the last good frame (``vo.pipeline.PREDICT_TIME_TOL``, the default) and, as a baseline in the
same run, with the last step repeated once per frame whatever the timestamps say (the tolerance set
to infinity: the prediction before it counted time). Printed per run: frames kept, the longest gap,
ATE (SE3, as ``vo eval --align se3``) and lost frames of both; then the medians.
docs/vo_config.md, "Dropped frames", has what it showed.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import sys
from pathlib import Path

import numpy as np

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from bench_stability import Frames, config_or_exit, read_gt, score_poses  # noqa: E402


def kept_mono_lidar(base, keep: np.ndarray):
    """The frames ``keep`` of a ``MonoLidarSequence`` (a shallow copy with those paths and times)."""
    out = copy.copy(base)
    out.times_s = np.asarray(base.times_s)[keep]
    out.image_paths = [base.image_paths[i] for i in keep]
    out.scan_paths = [base.scan_paths[i] for i in keep]
    return out


def kept_frames(n: int, drop: float, seed: int) -> np.ndarray:
    """Indices of the frames a camera dropping each with probability ``drop`` keeps (0 and 1 always)."""
    rng = np.random.default_rng(seed)
    return np.flatnonzero((rng.random(n) >= drop) | (np.arange(n) < 2))


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("data", nargs="+", type=Path, help="dataset roots (KITTI layout with poses/)")
    ap.add_argument("--sequence", default="00")
    ap.add_argument("--mode", default="stereo", choices=["stereo", "descriptor", "mono_lidar"])
    ap.add_argument("--frames", type=int, default=300, help="first N frames")
    ap.add_argument("--drop", nargs="+", type=float, default=[0.1, 0.25], help="shares of frames dropped")
    ap.add_argument("--seeds", nargs="+", type=int, default=[1, 2, 3, 4])
    ap.add_argument("--set", dest="assignments", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    bad = [d for d in args.drop if not 0.0 <= d < 1.0]
    if bad:
        print(f"bench_dropped_frames: --drop {bad[0]}: a share in [0, 1)", file=sys.stderr)
        raise SystemExit(2)
    if args.frames < 3:
        print("bench_dropped_frames: --frames must be >= 3", file=sys.stderr)
        raise SystemExit(2)
    return args


def run(data: Path, args, cfg, keep: np.ndarray, tol: float):
    import vo.pipeline as pipeline

    saved = pipeline.PREDICT_TIME_TOL
    pipeline.PREDICT_TIME_TOL = tol
    try:
        if args.mode == "mono_lidar":
            from vo.dataset import open_mono_lidar
            from vo.estimators.mono_lidar import run_mono_lidar

            res = run_mono_lidar(kept_mono_lidar(open_mono_lidar(data, args.sequence), keep), cfg)
        else:
            from vo.dataset import open_sequence

            res = pipeline.run_sequence(Frames(open_sequence(data, args.sequence), keep), cfg, args.mode)
    finally:
        pipeline.PREDICT_TIME_TOL = saved
    return res


def main(argv=None) -> int:
    args = parse_args(argv)
    cfg = config_or_exit("bench_dropped_frames", args.assignments)
    import vo.pipeline as pipeline

    print(f"mode {args.mode}; 'time': the prediction scaled by time (tolerance {pipeline.PREDICT_TIME_TOL}), "
          f"'frames': the last step once per frame")
    print(f"{'data':20s} {'drop':>5} {'seed':>4} {'kept':>5} {'gap':>3} {'ATE time':>9} {'lost':>4} "
          f"{'ATE frames':>10} {'lost':>4}")
    rows = []
    for data in args.data:
        gt = read_gt(data, args.sequence)
        n = min(args.frames, len(gt))
        for drop in args.drop:
            per = {"time": [], "frames": []}
            for seed in args.seeds:
                keep = kept_frames(n, drop, seed)
                row = {"data": str(data), "drop": drop, "seed": seed, "kept": len(keep),
                       "max_gap": int(np.diff(keep).max())}
                for label, tol in (("time", pipeline.PREDICT_TIME_TOL), ("frames", float("inf"))):
                    res = run(data, args, cfg, keep, tol)
                    lost = int(res.lost.sum())
                    s = score_poses(gt[keep], res.T_c0_ci, 1.0, lost)
                    row[label] = {"ate_m": s.ate_m, "lost": lost}
                    per[label].append(s.ate_m)
                rows.append(row)
                print(f"{data.name[:20]:20s} {drop:5.2f} {seed:4d} {len(keep):5d} {row['max_gap']:3d} "
                      f"{row['time']['ate_m']:9.4f} {row['time']['lost']:4d} {row['frames']['ate_m']:10.4f} "
                      f"{row['frames']['lost']:4d}", flush=True)
            print(f"{data.name[:20]:20s} {drop:5.2f} median ATE: time {np.median(per['time']):.4f} m, "
                  f"frames {np.median(per['frames']):.4f} m")
    if args.json:
        args.json.write_text(json.dumps({"mode": args.mode, "rows": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
