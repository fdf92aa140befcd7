"""Speed (and accuracy) of ``vo run --mode mono_lidar``, with per-stage medians.

    .venv/bin/python benchmarks/bench_mono_lidar.py --data ROOT [--sequence SS] [--frames N]
        [--repeat 3] [--set KEY=VALUE ...]

ROOT is a dataset with image_0/, velodyne/ and calib.txt (P0, Tr), for example a render of
scenes/kitti_urban.yaml (1241x376, the size of the speed target). Frames per second are measured on
wall time over the first N frames, image and scan loading included (the scan is projected in the
loading thread); each repeat is a fresh run and the median repeat is reported with its per-stage
medians (ms); one more run without prefetch measures each stage's CPU time on one thread (the
figure that does not depend on what else the machine runs). The baselines, measured in the same
run: reading and decoding the images alone, and the images plus the scans (read and projected).
With ground truth present the Sim3-aligned ATE is printed too.
"""

from __future__ import annotations

import argparse
import copy
import os
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def head(ds, n: int | None):
    """The first ``n`` frames of a ``MonoLidarSequence`` (a shallow copy)."""
    if n is None or n >= len(ds):
        return ds
    out = copy.copy(ds)
    out.times_s = ds.times_s[:n]
    out.image_paths = ds.image_paths[:n]
    out.scan_paths = ds.scan_paths[:n]
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, default=REPO / "out" / "kitti_urban")
    ap.add_argument("--sequence", default="00")
    ap.add_argument("--frames", type=int, default=300, help="first N frames (default 300)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--set", dest="assignments", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args()

    import cv2

    from vo.config import load_config
    from vo.dataset import open_mono_lidar
    from vo.estimators.mono_lidar import STAGES, _load, run_mono_lidar
    from vo.eval.io import read_kitti_poses
    from vo.eval.metrics import ate
    from vo.kitti_format import read_gray

    cfg = load_config(None, args.assignments)
    ds = head(open_mono_lidar(args.data, args.sequence), args.frames)
    n = len(ds)
    gt_path = args.data / "poses" / f"{args.sequence}.txt"
    gt = read_kitti_poses(gt_path)[:n] if gt_path.is_file() else None
    w, h = ds.image_size
    print(f"data {args.data} {w}x{h}, {n} frames, cv2 threads {cv2.getNumThreads()}")

    def timed(fn) -> float:
        walls = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            fn()
            walls.append(time.perf_counter() - t0)
        return float(np.median(walls))

    c0 = time.process_time()
    img_wall = timed(lambda: [read_gray(p) for p in ds.image_paths])
    img_cpu = (time.process_time() - c0) / args.repeat
    zmin = cfg.mono_lidar.lidar_min_depth_m
    both_wall = timed(lambda: [_load(ds, i, zmin) for i in range(n)])
    print(f"[images only]        {n / img_wall:7.1f} frames/s (wall, median of {args.repeat}); "
          f"CPU {img_cpu / n * 1e3:.1f} ms per frame")
    print(f"[images + scans]     {n / both_wall:7.1f} frames/s (read, decode, project)")
    run_mono_lidar(head(ds, min(n, 20)), cfg)  # warm-up: imports, caches
    runs = []
    for _ in range(args.repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        res = run_mono_lidar(ds, cfg)
        runs.append((time.perf_counter() - t0, time.process_time() - c0, res))
    runs.sort(key=lambda r: r[0])
    wall, cpu, res = runs[len(runs) // 2]
    tot = res.stats_dict()["totals"]
    med = tot["ms_median"]
    print(f"[mono_lidar]         {n / wall:7.1f} frames/s (wall, median of {args.repeat}; "
          f"{wall / img_wall:.1f}x the image-loading time); keyframes {tot['keyframes']}, "
          f"lost {tot['lost_frames']}, stopped {tot['stopped_frames']}, tracked {tot['tracked_mean']:.0f}")
    print(f"[mono_lidar] CPU {cpu / n * 1e3:.1f} ms per frame (both threads; {n / cpu:.1f} frames per CPU"
          f" second); load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print("[mono_lidar] median ms per stage: " + " ".join(f"{s}={med[s]:.2f}" for s in STAGES))
    kf = [f for f in res.frames if f.keyframe]
    if kf:
        print("[mono_lidar] keyframes only:      "
              + " ".join(f"{s}={np.median([f.ms.get(s, 0.0) for f in kf]):.2f}" for s in STAGES))
    # CPU per stage on one thread: one more run without prefetch, the stage clock switched to this
    # thread's CPU time (load average independent, unlike the wall figures on a shared machine).
    wall_clock = time.perf_counter
    time.perf_counter = time.thread_time
    try:
        cpu_res = run_mono_lidar(ds, cfg, prefetch=False)
    finally:
        time.perf_counter = wall_clock
    # Each stage's lap is a difference of the same (CPU) clock; "prepare" (its first lap starts from
    # the timer's wall-clock creation time) and "total" mix the two clocks and are left out.
    work = [s for s in STAGES if s not in ("load", "prepare", "total")]
    ms = {s: np.array([f.ms.get(s, 0.0) for f in cpu_res.frames]) for s in ["load", *work]}
    est_ms = sum(ms[s] for s in work)
    ms["total"] = est_ms + ms["load"]
    print("[mono_lidar] CPU ms per frame, mean (median) per stage: "
          + " ".join(f"{s}={ms[s].mean():.2f}({np.median(ms[s]):.2f})" for s in ["load", *work]))
    two_cores = 1e3 / max(est_ms.mean(), ms["load"].mean())
    print(f"[mono_lidar] CPU: estimator thread {est_ms.mean():.1f} ms per frame, loading (prefetch thread)"
          f" {ms['load'].mean():.1f} ms: {two_cores:.1f} frames/s on two free cores,"
          f" {1e3 / ms['total'].mean():.1f} on one")
    if gt is not None:
        a = ate(gt, res.T_c0_ci, align="sim3")
        print(f"[mono_lidar] ATE (Sim3) {a.rmse:.4f} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
