"""vo ablate's speed-up: a sweep of many short runs on a local Dask cluster against the same runs one
after the other, measured in the same run (issue 9's target: ratio <= 0.65 with 2 cores).

    PYTHONPATH=. python benchmarks/bench_ablate.py [--runs 64] [--frames 40] [--repeats 3] [--workers 2]

The dataset (the short street at half KITTI resolution, 40 frames, no LIDAR) is rendered once
beforehand into a cache that both sides read, so both time the VO runs alone. The runs: one scene
seed, stereo mode, ``backend.keyframe_max_interval_frames`` in [3, 4, 5, 6], ``--runs / 4`` repeats
each (VO seed and +-1 gray level input noise seeded by the repeat).

- One after the other ("serial"): what a user does without ``vo ablate``, in one process: each run
  as ``vo run`` does it (``vo.ablate.run_task`` with ``vo.ablate.VO_RUN``: OpenCV's default threads,
  the next frame read and decoded in a background thread beside the estimator, every image decoded
  from its PNG in every run), then evaluated as ``vo eval`` would. It leaves out what a shell loop of
  ``vo run`` and ``vo eval`` adds (an interpreter start and the imports per run, about 1 s each, and
  writing the pose files), so the baseline is the fastest serial loop a user can have.
- The sweep: ``vo.ablate.run_sweep`` on a new local cluster of ``--workers`` single-threaded worker
  processes, as ``vo ablate`` runs it: starting the cluster and its workers (importing the VO in
  each), the journal and runs.csv, closing the cluster, the summary and the plots are all timed. Each
  run on a worker takes its settings from ``vo.ablate.worker_settings``: OpenCV threads = cores /
  worker threads on the host (1 here), no background loading thread when the workers' threads take
  every core, and decoded images from the worker's frame cache (``vo.dataset.FrameCache``: each file
  decoded once per worker, shared by every run of the (scene, seed) on that worker). The cluster is
  ``vo ablate``'s: workers started without Dask's ``MALLOC_TRIM_THRESHOLD_``, coarser monitoring
  (``vo.ablate._client``).

Both sides compute the same poses byte for byte (tests/test_ablate.py); the benchmark checks that
their tables agree (runtime aside). Figures: the median of ``--repeats`` alternating measurements of
each side, wall time and CPU time (the process's own and its children's: the workers are joined
when the cluster closes, so their CPU is counted, start-up included), with the load average.
The machine's other jobs inflate the wall-clock ratio (a busy core is not free for the second
worker); CPU seconds per run say what each side costs whatever the load.
"""

from __future__ import annotations

import argparse
import os
import resource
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


def cpu_s() -> float:
    """CPU seconds of this process and of its children that have ended (user + system)."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def measure(fn) -> tuple[float, float, float, object]:
    """(wall s, CPU s, load average at the end, fn's result)."""
    c0, t0 = cpu_s(), time.perf_counter()
    res = fn()
    return time.perf_counter() - t0, cpu_s() - c0, os.getloadavg()[0], res


def main() -> None:
    import csv
    import logging

    from vo.ablate import VO_RUN, load_spec, render_task, run_sweep, run_task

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
        n = len(sweep.runs)
        print(f"rendered {scene.frames} frames in {time.perf_counter() - t0:.1f} s; {n} runs; "
              f"cores {len(os.sched_getaffinity(0))}; load average {os.getloadavg()[0]:.1f}", flush=True)

        def one_after_the_other():
            rows = [run_task(run, root, sweep.run_assignments(run), sweep.config_path, sweep.align,
                             sweep.input_noise_dn, sweep.sequence, VO_RUN) for run in sweep.runs]
            assert not any(r["error"] for r in rows), [r["error"] for r in rows if r["error"]]
            return rows

        def table(rows):
            return [{k: v for k, v in r.items() if k != "runtime_s"} for r in rows]

        serial, parallel = [], []
        for k in range(args.repeats):
            wall, cpu, load, rows = measure(one_after_the_other)
            serial.append((wall, cpu, load))
            out = tmp / f"out{k}"
            wall, cpu, load, res = measure(lambda out=out: run_sweep(sweep, out, workers=args.workers,
                                                                     cache_dir=cache))
            parallel.append((wall, cpu, load))
            assert res.ran == n and res.failed == 0
            with open(out / "runs.csv", newline="") as f:
                swept = list(csv.DictReader(f))
            ref = [{c: ("" if v is None else str(v)) for c, v in r.items() if c in swept[0]} for r in rows]
            assert table(swept) == table(ref), "the sweep's table differs from the serial runs'"
            s, p = serial[-1], parallel[-1]
            print(f"  repeat {k}: one after the other {s[0]:.1f} s wall, {s[1] / n:.2f} CPU s/run (load "
                  f"{s[2]:.1f}); sweep on {args.workers} workers {p[0]:.1f} s wall, {p[1] / n:.2f} CPU s/run "
                  f"(load {p[2]:.1f}); ratio {p[0] / s[0]:.2f}", flush=True)
        s = [statistics.median(x[i] for x in serial) for i in range(3)]
        p = [statistics.median(x[i] for x in parallel) for i in range(3)]
        print(f"median of {args.repeats}: one after the other {s[0]:.1f} s ({s[1] / n:.2f} CPU s/run), sweep "
              f"{p[0]:.1f} s ({p[1] / n:.2f} CPU s/run): ratio {p[0] / s[0]:.2f} (target <= 0.65); "
              f"CPU ratio {p[1] / s[1]:.2f}; load average {min(x[2] for x in serial + parallel):.1f}-"
              f"{max(x[2] for x in serial + parallel):.1f}")


if __name__ == "__main__":
    main()
