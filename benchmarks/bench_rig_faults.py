"""The stereo VO on rigs that are not quite the renderer's: a right camera with another gain, a pair
rectified a few rows off, a disparity offset (data nobody here rendered, issue 11).

    .venv/bin/python benchmarks/bench_rig_faults.py DATA [DATA ...] [--gains 1 0.95 0.9]
        [--rows 0 1 2 3] [--cols PX ...] [--frames N] [--mode stereo] [--set KEY=VALUE ...]
        [--json FILE]

For each dataset (a root in the KITTI layout with ground truth, sequence ``--sequence``) the VO runs
once per level, on the images as ``vo.faults.PerturbedSequence`` presents them (the estimator is not
touched): the right image times each of ``--gains`` (``Faults.right_gain``), then moved down by each
of ``--rows`` whole rows (``Faults.right_row_shift_px``; the edge row repeats; 0 rows is the gain-1
run when there is one), then moved left by each of ``--cols`` pixels (``Faults.right_col_shift_px``,
sub-pixel by a Fourier shift: every disparity that much larger, a disparity offset; none by
default). Printed per run: ATE
(SE3 alignment, as ``vo eval --align se3``), drift over 10..50 % of the path, lost frames and the
rig's gain and row offset as the front end measured them (``effective.frontend`` of the stats) and
the disparity offset the window BA estimated (``effective.stereo``). A
degenerate alignment (every frame lost) prints as such. docs/vo_config.md, "Left / right gain" and
"Row offset", has what it showed.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from bench_stability import FirstFrames, open_with_gt, score_poses  # noqa: E402


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("data", nargs="+", type=Path, help="dataset roots (KITTI layout with poses/)")
    ap.add_argument("--sequence", default="00")
    ap.add_argument("--gains", nargs="+", type=float, default=[1.0, 0.95, 0.9])
    ap.add_argument("--rows", nargs="+", type=int, default=[0, 1, 2, 3])
    ap.add_argument("--cols", nargs="+", type=float, default=[],
                    help="right image moved left by these pixels (a disparity offset)")
    ap.add_argument("--frames", type=int, help="first N frames only")
    ap.add_argument("--mode", choices=("stereo", "descriptor"), default="stereo")
    ap.add_argument("--set", dest="assignments", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--json", type=Path)
    return ap.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    from vo.config import load_config
    from vo.errors import InputError
    from vo.faults import Faults, apply_faults
    from vo.pipeline import run_sequence

    try:
        cfg = load_config(None, args.assignments)
        levels = [Faults(right_gain=g) for g in args.gains]
        levels += [Faults(right_row_shift_px=r) for r in args.rows if r or 1.0 not in args.gains]
        levels += [Faults(right_col_shift_px=c) for c in args.cols]
    except InputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out = []
    print(f"{'data':<18} {'right image':<16} {'ATE m':>8} {'drift %':>8} {'lost':>5} {'gain':>7} {'rows':>7} "
          f"{'offset':>7}")
    for root in args.data:
        try:
            ds, gt = open_with_gt(root, args.sequence)
        except InputError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        ds = FirstFrames(ds, args.frames)
        for f in levels:
            what = (f"{f.right_row_shift_px:+d} rows" if f.right_row_shift_px
                    else f"{f.right_col_shift_px:+g} px left" if f.right_col_shift_px
                    else f"gain {f.right_gain:g}")
            res = run_sequence(apply_faults(ds, f), cfg, args.mode)
            tot = res.stats_dict()["totals"]
            fe = res.effective.get("frontend", {})
            try:
                s = score_poses(gt, res.T_c0_ci, tot["seconds"], int(tot["lost_frames"]))
                ate, drift = f"{s.ate_m:8.4f}", f"{s.drift_pct:8.3f}"
                row = {"ate_m": s.ate_m, "drift_pct": s.drift_pct}
            except InputError:
                ate, drift, row = f"{'degen.':>8}", f"{'-':>8}", {"ate_m": None, "drift_pct": None}
            gain, dy = fe.get("rig_gain"), fe.get("rig_dy_px")
            offset = res.effective.get("stereo", {}).get("disparity_offset_px")
            print(f"{root.name:<18} {what:<16} {ate} {drift} {int(tot['lost_frames']):5d} "
                  f"{'-' if gain is None else f'{gain:7.4f}':>7} {'-' if dy is None else f'{dy:+7.3f}':>7} "
                  f"{'-' if offset is None else f'{offset:+7.3f}':>7}", flush=True)
            out.append({"data": root.name, "faults": f.as_dict(), "lost": int(tot["lost_frames"]),
                        "rig_gain": gain, "rig_dy_px": dy, "disparity_offset_px": offset, **row})
    if args.json:
        args.json.write_text(json.dumps({"overrides": args.assignments, "mode": args.mode, "runs": out},
                                        indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
