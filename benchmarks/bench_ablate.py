"""vo ablate's speed-up: a sweep of many short runs on the local Dask cluster against the same runs
one after the other in one process, measured in the same run (target: ratio <= 0.65 with 2 cores).

    PYTHONPATH=. python benchmarks/bench_ablate.py [--runs 64] [--frames 40] [--repeats 3] [--workers 2]

The dataset (the short street at half KITTI resolution, 40 frames, no LIDAR) is rendered once
beforehand into a cache that both sides read, so both time the VO runs alone. The sweep's time
includes starting the cluster and its workers (what a user waits for); the serial baseline calls
the same run function (``vo.ablate.run_task``) in a loop, with OpenCV's default threading (as
``vo run`` in a loop would have, minus the interpreter start-up per run); a second baseline gives
OpenCV one thread, as on a worker. Median of ``--repeats`` alternating measurements. The cluster's
fixed cost (starting the workers, importing the VO in each, the summary and plots at the end) is
a few seconds, so the sweep must be long enough to amortise it: that is why the default is 64 runs.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def write_spec(path: Path, runs: int, frames: int) -> Path:
    import yaml

    from tests.conftest import HALF_KITTI, SHORT_STREET

    street = [s for s in SHORT_STREET if not s.startswith("lidar.")]
    sets = [f"frames={frames}", "lidar.enabled=false", *street, *HALF_KITTI]
    values = [3, 4, 5, 6]
    doc = {
        "name": "bench",
        "scenes": [{"path": str(REPO / "scenes" / "kitti_urban.yaml"), "name": "street", "set": sets}],
        "seeds": [7],
        "modes": ["stereo"],
        "repeats": max(1, runs // len(values)),
        "grid": {"backend.keyframe_max_interval_frames": values},
    }
    path.write_text(yaml.safe_dump(doc))
    return path


def main() -> None:
    import logging

    from vo.ablate import load_spec, render_task, run_sweep, run_task

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=64)
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    logging.getLogger("distributed").setLevel(logging.ERROR)

    with tempfile.TemporaryDirectory(prefix="bench_ablate_") as tmp:
        tmp = Path(tmp)
        sweep = load_spec(write_spec(tmp / "spec.yaml", args.runs, args.frames))
        cache = tmp / "renders"
        (label, seed), scene = next(iter(sweep.scene_objects.items()))
        t0 = time.perf_counter()
        root = render_task(scene, sweep._overrides(label), str(cache), sweep.sequence)
        print(f"rendered {scene.frames} frames in {time.perf_counter() - t0:.1f} s; {len(sweep.runs)} runs")

        serial, serial1, parallel = [], [], []

        def one_after_the_other(cv_threads):
            t0 = time.perf_counter()
            for run in sweep.runs:
                row = run_task(run, root, sweep.run_assignments(run), sweep.config_path, sweep.align,
                               sweep.input_noise_dn, sweep.sequence, cv_threads=cv_threads)
                assert not row["error"], row["error"]
            return time.perf_counter() - t0

        import cv2

        default_threads = cv2.getNumThreads()
        for k in range(args.repeats):
            serial.append(one_after_the_other(default_threads))
            serial1.append(one_after_the_other(1))
            t0 = time.perf_counter()
            res = run_sweep(sweep, tmp / f"out{k}", workers=args.workers, cache_dir=cache)
            parallel.append(time.perf_counter() - t0)
            assert res.ran == len(sweep.runs) and res.failed == 0
            print(f"  repeat {k}: one after the other {serial[-1]:.1f} s ({serial1[-1]:.1f} s with one "
                  f"OpenCV thread), sweep on {args.workers} workers {parallel[-1]:.1f} s (ratio "
                  f"{parallel[-1] / serial[-1]:.2f}); load average {os.getloadavg()[0]:.1f}", flush=True)
        s, s1, p = statistics.median(serial), statistics.median(serial1), statistics.median(parallel)
        print(f"median: one after the other {s:.1f} s ({s1:.1f} s with one OpenCV thread), sweep {p:.1f} s: "
              f"ratio {p / s:.2f} ({p / s1:.2f}) (target <= 0.65); cores available: "
              f"{len(os.sched_getaffinity(0))}, load average {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
