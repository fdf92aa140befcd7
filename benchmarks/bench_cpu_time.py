"""CPU time of the stereo VO per configuration: a speed ratio that a loaded machine does not distort.

    .venv/bin/python benchmarks/bench_cpu_time.py [--data ROOT] [--sequence SS] [--repeat 7]
        --variant NAME=KEY=VALUE[,KEY=VALUE] [--variant ...]

``benchmarks/bench_vo.py`` times the wall clock, which on a shared machine (load 6-14 on two cores)
moves by 10-30 % from run to run. This runs ``vo.pipeline.run_sequence`` (images loaded as in
``vo run``) with the default configuration and each ``--variant``, alternating their order on every
repeat, with OpenCV on one thread, and reports the process CPU time (all threads): the median per
configuration, frames per CPU second, and each variant's ratio to the default (frames per CPU
second, medians and minima). CPU time still grows a little with the load (shared caches), which
the alternation spreads evenly over the configurations.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def main() -> int:
    import cv2

    from vo.config import load_config
    from vo.dataset import open_sequence
    from vo.pipeline import run_sequence

    default = Path(os.environ.get("SYNTHVO_REFDATA", REPO / "data")) / "kitti-snippet"
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=default)
    ap.add_argument("--sequence", default="00")
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--variant", action="append", default=[], metavar="NAME=KEY=VALUE[,KEY=VALUE]")
    args = ap.parse_args()
    configs = {"default": load_config(None, [])}
    for v in args.variant:
        name, _, sets = v.partition("=")
        configs[name] = load_config(None, [s for s in sets.split(",") if s])
    cv2.setNumThreads(1)
    ds = open_sequence(args.data, args.sequence)
    for i in range(len(ds)):  # the files in the page cache before the first timed run
        ds.load(i)
    cpu_s: dict[str, list[float]] = {name: [] for name in configs}
    order = list(configs.items())
    for rep in range(args.repeat):
        for name, cfg in order if rep % 2 == 0 else order[::-1]:
            t0 = time.process_time()
            run_sequence(ds, cfg, "stereo")
            cpu_s[name].append(time.process_time() - t0)
    base_med, base_min = np.median(cpu_s["default"]), min(cpu_s["default"])
    print(f"data {args.data} ({len(ds)} frames), {args.repeat} alternating runs each, OpenCV on one thread")
    for name, values in cpu_s.items():
        med = float(np.median(values))
        line = (f"{name:<12} CPU {med:.3f} s per run (min {min(values):.3f}), "
                f"{len(ds) / med:.1f} frames per CPU s")
        if name != "default":
            line += f"; {base_med / med:.3f}x the default's (minima {base_min / min(values):.3f}x)"
        print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
