"""Flow vs descriptors, as the literature compares them: ``vo run`` in ``stereo`` (optical flow) and
``descriptor`` (ORB matching) mode, N runs each on the same sequence, then the multi-run table of
``vo eval --runs`` (Method, RMS ATE (m), RMS ATE stddev, Runtime (s), Runtime stddev), and the drift.

    .venv/bin/python benchmarks/flow_vs_descriptor.py ROOT [--sequence 00] [--runs 5] [--out DIR]
        [--set KEY=VALUE ...]

ROOT is any dataset in the KITTI layout with poses/SS.txt (a ``synth render`` output or real KITTI,
e.g. ``$SYNTHVO_REFDATA/kitti-snippet``). Runs go one after the other, each a fresh process, so the
runtime column includes start-up and image loading; the machine is shared, hence several runs.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

BIN = Path(sys.executable).parent
MODES = ("stereo", "descriptor")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("root")
    ap.add_argument("--sequence", default="00")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--out", help="folder for the runs (default: a temporary folder)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args()
    out = Path(args.out or tempfile.mkdtemp(prefix="flow_vs_desc_"))
    gt = Path(args.root) / "poses" / f"{args.sequence}.txt"
    env = dict(os.environ, OPENBLAS_NUM_THREADS=os.environ.get("OPENBLAS_NUM_THREADS", "1"))
    for mode in MODES:
        for k in range(args.runs):
            run_dir = out / mode / f"run{k}"
            cmd = [str(BIN / "vo"), "run", args.root, "--sequence", args.sequence, "--mode", mode,
                   "--out", str(run_dir), "--quiet"]
            for s in args.set:
                cmd += ["--set", s]
            subprocess.run(cmd, check=True, env=env)
    table = subprocess.run([str(BIN / "vo"), "eval", "--gt", str(gt), "--sequence", args.sequence,
                            "--runs", *(str(out / m) for m in MODES)], check=True, env=env,
                           capture_output=True, text=True).stdout
    print(table, end="")
    print(f"{'mode':12s} {'rel drift 10..50 % (%)':>24s} {'KITTI t_err (%)':>16s} {'frames lost':>12s}")
    for mode in MODES:
        report = out / mode / "eval_run0.json"
        subprocess.run([str(BIN / "vo"), "eval", "--gt", str(gt), "--est", str(out / mode / "run0" /
                        f"{args.sequence}.txt"), "--json", str(report), "--quiet"], check=True, env=env)
        m = json.loads(report.read_text())
        stats = json.loads((out / mode / "run0" / f"{args.sequence}_stats.json").read_text())
        rel = m["rel"]["t_err_pct"]
        rel_mean = sum(rel) / len(rel) if rel else float("nan")
        kitti = m["kitti"]["t_err_pct"]
        print(f"{mode:12s} {rel_mean:24.3f} {'-' if kitti is None else f'{kitti:.3f}':>16s} "
              f"{stats['totals']['lost_frames']:12d}")
    print(f"runs in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
