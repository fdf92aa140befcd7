"""Speed (and accuracy) of ``vo run --mode mono_lidar``, with per-stage medians.

    .venv/bin/python benchmarks/bench_mono_lidar.py --data ROOT [--sequence SS] [--frames N]
        [--repeat 3] [--set KEY=VALUE ...]

ROOT is a dataset with image_0/, velodyne/ and calib.txt (P0, Tr), for example a render of
scenes/kitti_urban.yaml (1241x376, the size of the speed target). Frames per second are measured on
wall time over the first N frames, image and scan loading included (the scan is projected in the
loading thread); each repeat is a fresh run and the median repeat is reported with its per-stage
medians (ms). The baselines, measured in the same run: reading and decoding the images alone, and
the images plus the scans (read and projected). With ground truth present the Sim3-aligned ATE and
scale are printed too.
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
    if gt is not None:
        a = ate(gt, res.T_c0_ci, align="sim3")
        print(f"[mono_lidar] ATE (Sim3) {a.rmse:.4f} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
