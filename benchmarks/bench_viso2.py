"""VISO2-S (libviso2, stereo) beside our default stereo VO on issue 11's rows, in the same run.

    .venv/bin/python benchmarks/bench_viso2.py --viso2-lib DIR/libviso2_wrapper.so [--renders DIR]
        [--snippet ROOT] [--repeat N] [--noise] [--only FOLDER ...] [--data ROOT ...] [--every K]
        [--drop P [--drop-seed S]] [--right-col-shift PX] [--on-failure {last,constant_velocity}]
        [--poses-out DIR] [--json FILE]

The rows are bench_stereo_table.py's: the real KITTI snippet (``$SYNTHVO_REFDATA/kitti-snippet``)
and the shipped renders under ``--renders`` (kitti_urban, exposure_change, fast_rotation_blur first
300 frames, indoor_handheld; each a KITTI-layout root with sequence 00). libviso2 is not part of this
repository: ``--viso2-lib`` is the shared library built by ``benchmarks/build_viso2.sh`` from its
public source and ``benchmarks/viso2_wrapper.cpp`` (docs/baselines.md), run with libviso2's default
parameters and the sequence's calibration (f, cu, cv from P0, the baseline from P1).

``--data ROOT ...`` adds rows: any KITTI-layout root with ``poses/SS.txt`` (``--sequence``, 00 by
default), named by its folder, with ``--only`` selecting among them too; with ``--data`` and no
``--only`` only those rows run. ``--every K`` runs each row on every K-th frame (frames 0, K, 2K,
...; the ground truth likewise): the same rig at 1/K of its frame rate, K times the motion between
frames. ``--drop P`` then leaves out each frame with probability P (seeded by ``--drop-seed``,
frames 0 and 1 kept; ``bench_dropped_frames.kept_frames``), the rest keeping their timestamps: a
camera that drops frames. ``--right-col-shift PX`` moves every right image PX pixels left
(``vo.faults.Faults.right_col_shift_px``): every disparity PX larger than the calibration says,
a rig with a disparity offset such as KITTI's +0.2 px. All four are for judging the two on data
and rates nobody tuned for (docs/baselines.md has what they showed).

Both sides read the images the same way: ``StereoSequence.load`` (``vo.kitti_format.read_gray``) on
a prefetch thread that decodes the next pair while the current one is processed, as
``vo.pipeline.run_sequence`` does (the ctypes call releases the GIL). VISO2-S's poses follow its
demo: pose = pose * inv(Tr_delta) after each successful ``process()``; the first frame and failed
frames keep the last pose (``--on-failure constant_velocity`` applies the last motion again).

Per row, over ``--repeat`` runs in alternating order (VISO2-S first in even repeats, ours first in
odd ones, after one warm-up of each on the first frames): ATE (SE3 alignment, as ``vo eval --align
se3``) of both and their ratio, frames per second with image loading (wall time of the whole run,
median of the repeats) of both and the ratio ours / VISO2-S (>= 1: we are faster), VISO2-S's failed
frames, and issue 11's VISO2-S ATE for comparison. The load average is printed before and after:
frames per second are only comparable within one run on an otherwise idle machine.

``--noise``: repeat r runs both sides on the images with seeded +-1 gray-level noise (seed r + 1,
``vo.faults``, as ``bench_stereo_table.py --runs``; ``--noise-dn A``: +-A, a noisier sensor), so that
the ATE is the median over ``--repeat`` noise samples with its min..max: VISO2-S's ATE moves by up to
2x under such noise (docs/baselines.md).
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from bench_dropped_frames import kept_frames  # noqa: E402
from bench_stability import (  # noqa: E402
    EveryKth,
    FirstFrames,
    Frames,
    config_or_exit,
    open_with_gt,
    score_poses,
    score_run,
)
from bench_stereo_table import ROWS, Row  # noqa: E402

BUILD_HINT = "build it with benchmarks/build_viso2.sh DIR from libviso2's public source (docs/baselines.md)"
WARMUP_FRAMES = 10


class Viso2:
    """libviso2's VisualOdometryStereo through benchmarks/viso2_wrapper.cpp (ctypes)."""

    def __init__(self, lib_path: Path):
        self.lib = ctypes.CDLL(str(lib_path))
        dp = ctypes.POINTER(ctypes.c_double)
        self.lib.viso2_create.restype = ctypes.c_void_p
        self.lib.viso2_create.argtypes = [ctypes.c_double] * 4
        self.lib.viso2_destroy.argtypes = [ctypes.c_void_p]
        self.lib.viso2_process.restype = ctypes.c_int32
        self.lib.viso2_process.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int32,
                                           ctypes.c_int32, ctypes.c_int32, dp, ctypes.c_void_p]

    def run(self, dataset, extrapolate: bool) -> tuple[np.ndarray, int, float]:
        """(T_c0_ci (n, 4, 4), failed frames, wall seconds) of one run over ``dataset``, images
        decoded on a prefetch thread. A frame whose pair cannot be read is not given to libviso2
        and keeps the last pose (counted as failed)."""
        from concurrent.futures import ThreadPoolExecutor

        from vo.pipeline import _load  # the reader run_sequence's prefetch thread calls

        P0 = dataset.calib.P0
        n = len(dataset)
        poses = np.empty((n, 4, 4))
        pose = np.eye(4)
        failed = 0
        t0 = time.perf_counter()
        handle = self.lib.viso2_create(P0[0, 0], P0[0, 2], P0[1, 2], dataset.calib.baseline_m)
        try:
            with ThreadPoolExecutor(max_workers=1) as pool:
                # the right image decoded on that thread too: libviso2 takes both at every frame
                pending = pool.submit(_load, dataset, 0, True)
                for i in range(n):
                    frame = pending.result()[0]
                    if i + 1 < n:
                        pending = pool.submit(_load, dataset, i + 1, True)
                    if frame is None:
                        failed += 1
                    else:
                        left = np.ascontiguousarray(frame.left, dtype=np.uint8)
                        right = np.ascontiguousarray(frame.right, dtype=np.uint8)
                        ok = self.lib.viso2_process(
                            handle, left.ctypes.data, right.ctypes.data, left.shape[1], left.shape[0],
                            int(extrapolate), pose.ctypes.data_as(ctypes.POINTER(ctypes.c_double)), None)
                        failed += int(not ok and i > 0)  # frame 0 has no previous pair
                    poses[i] = pose
        finally:
            self.lib.viso2_destroy(handle)
        return poses, failed, time.perf_counter() - t0


def span(scores) -> str:
    return f"{min(s.ate_m for s in scores):.4f}..{max(s.ate_m for s in scores):.4f}"


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--viso2-lib", type=Path, default=os.environ.get("SYNTHVO_VISO2_LIB"),
                    help="libviso2_wrapper.so from benchmarks/build_viso2.sh (default $SYNTHVO_VISO2_LIB)")
    ap.add_argument("--renders", type=Path, default=REPO / "out")
    refdata = Path(os.environ.get("SYNTHVO_REFDATA", REPO.parent / "shared" / "data"))
    ap.add_argument("--snippet", type=Path, default=refdata / "kitti-snippet")
    ap.add_argument("--repeat", type=int, default=3, help="runs of each side per row (median fps)")
    ap.add_argument("--noise", action="store_true",
                    help="repeat r on +-1 gray-level noise of seed r + 1 (both sides): ATE median and range")
    ap.add_argument("--noise-dn", type=int, default=1, metavar="A",
                    help="with --noise: the noise's amplitude, uniform on -A..A gray levels (default 1)")
    ap.add_argument("--only", nargs="+", default=None, help="folders of the rows to run (default: all)")
    ap.add_argument("--data", nargs="+", type=Path, default=[],
                    help="more rows: KITTI-layout roots with ground truth (alone unless --only)")
    ap.add_argument("--sequence", default="00", help="sequence of the --data rows")
    ap.add_argument("--every", type=int, default=1, help="every K-th frame of each row (1/K the frame rate)")
    ap.add_argument("--drop", type=float, default=0.0, help="share of frames dropped at random (0..1)")
    ap.add_argument("--drop-seed", type=int, default=1)
    ap.add_argument("--right-col-shift", type=float, default=0.0, metavar="PX",
                    help="right images moved PX pixels left on both sides (a disparity offset of PX)")
    ap.add_argument("--on-failure", choices=("last", "constant_velocity"), default="last",
                    help="VISO2-S pose of a frame whose process() fails (libviso2's demo: last)")
    ap.add_argument("--poses-out", type=Path, help="write VISO2-S's KITTI poses to DIR/FOLDER_viso2.txt")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="our side's configuration: vo run's --set (default: the defaults)")
    ap.add_argument("--json", type=Path)
    return ap.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.viso2_lib is None:
        print(f"error: --viso2-lib not given: the libviso2 wrapper library is needed; {BUILD_HINT}",
              file=sys.stderr)
        return 2
    if not args.viso2_lib.is_file():
        print(f"error: {args.viso2_lib}: libviso2 wrapper library not found; {BUILD_HINT}", file=sys.stderr)
        return 2
    if args.repeat < 1:
        print(f"error: --repeat {args.repeat}: must be at least 1", file=sys.stderr)
        return 2
    if args.every < 1:
        print(f"error: --every {args.every}: must be at least 1", file=sys.stderr)
        return 2
    if not 0.0 <= args.drop < 1.0:
        print(f"error: --drop {args.drop}: a share in [0, 1)", file=sys.stderr)
        return 2
    if not (np.isfinite(args.right_col_shift) and abs(args.right_col_shift) <= 8.0):
        print(f"error: --right-col-shift {args.right_col_shift}: a number of pixels in -8..8",
              file=sys.stderr)
        return 2
    from vo.backend.camera import rig_camera
    from vo.errors import InputError
    from vo.kitti_format import read_calib

    config = config_or_exit("bench_viso2.py", args.set)
    for root in args.data:
        if not (root / "poses" / f"{args.sequence}.txt").is_file():
            print(f"error: {root}: no ground truth poses/{args.sequence}.txt (--data needs a KITTI-layout "
                  "root with poses)", file=sys.stderr)
            return 2
        calib = root / "sequences" / args.sequence / "calib.txt"
        try:  # a calib.txt that is unreadable or has no P1 is named when the row's dataset is opened
            rig = read_calib(calib)
            shift = rig_camera(rig).right_cx_shift_px if rig.P1 is not None else 0.0
        except InputError:
            shift = 0.0
        if shift:
            print(f"error: {calib}: P1[0,2] != P0[0,2] (the right principal point shifted by {shift:g} px): "
                  "libviso2 takes one principal point for both cameras", file=sys.stderr)
            return 2
    try:
        viso2 = Viso2(args.viso2_lib)
    except (OSError, AttributeError) as e:
        print(f"error: {args.viso2_lib}: not a libviso2 wrapper library ({e}); {BUILD_HINT}", file=sys.stderr)
        return 2

    from vo.eval.io import write_kitti_poses, write_text_atomic
    from vo.faults import Faults, apply_faults
    from vo.pipeline import run_sequence

    extrapolate = args.on_failure == "constant_velocity"
    rows = []
    shipped = [(row, args.snippet if row.folder == "kitti-snippet" else args.renders / row.folder, "00")
               for row in ROWS if args.only or not args.data]
    extra = [(Row(root.name, root.name, None, float("nan"), ""), root, args.sequence) for root in args.data]
    for row, root, seq in shipped + extra:
        if args.only and row.folder not in args.only:
            continue
        if not (root / "poses").is_dir():
            print(f"{row.name:<24} missing: {root} "
                  "(render it: bench_stereo_table.py --print-render-commands)")
            continue
        ds, gt = open_with_gt(root, seq)
        ds = FirstFrames(ds, row.frames)
        if args.every > 1:
            ds = EveryKth(ds, args.every)
            gt = gt[ds.indices]
        if args.drop > 0.0:
            keep = kept_frames(len(ds), args.drop, args.drop_seed)
            ds = Frames(ds, keep)
            gt = gt[keep]
        rows.append((row, ds, gt))
    if not rows:
        print("error: no dataset found (see --renders and --snippet)", file=sys.stderr)
        return 2

    load0 = os.getloadavg()
    print(f"load average before: {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f} (1, 5, 15 min); "
          f"{args.repeat} repeats, VISO2-S on failure: {args.on_failure}")
    warm = FirstFrames(rows[0][1], WARMUP_FRAMES)  # imports, caches, first calls: not timed
    viso2.run(warm, extrapolate)
    run_sequence(warm, config)  # not scored: a few frames of a straight road cannot be aligned

    print(f"{'data':<24} {'frames':>6} {'ATE ours':>9} {'ATE viso2':>9} {'ratio':>6} {'issue':>7} "
          f"{'fps ours':>8} {'fps viso2':>9} {'ratio':>6} {'fails':>5}"
          + (f" {'ATE ours min..max':>17} {'ATE viso2 min..max':>18}" if args.noise else ""))
    out = []
    for row, ds, gt in rows:
        ours, theirs = [], []
        fails = 0
        T_viso2 = None
        for r in range(args.repeat):
            noise = Faults(input_noise_dn=args.noise_dn if args.noise else 0, noise_seed=r + 1,
                           right_col_shift_px=args.right_col_shift)
            run_ds = apply_faults(ds, noise) if noise.touches_data else ds
            for side in (("viso2", "ours") if r % 2 == 0 else ("ours", "viso2")):
                if side == "ours":
                    ours.append(score_run(run_ds, gt, config)[0])
                else:
                    T_viso2, fails, wall = viso2.run(run_ds, extrapolate)
                    theirs.append(score_poses(gt, T_viso2, wall, fails))
        if args.poses_out is not None:
            args.poses_out.mkdir(parents=True, exist_ok=True)
            write_kitti_poses(args.poses_out / f"{row.folder}_viso2.txt", T_viso2)
        ate_ours = float(np.median([s.ate_m for s in ours]))
        ate_viso2 = float(np.median([s.ate_m for s in theirs]))
        fps_ours = float(np.median([s.frames_per_s for s in ours]))
        fps_viso2 = float(np.median([s.frames_per_s for s in theirs]))
        print(f"{row.name:<24} {len(ds):6d} {ate_ours:9.4f} {ate_viso2:9.4f} {ate_ours / ate_viso2:6.2f} "
              f"{row.viso2_ate_m:7.4f} {fps_ours:8.1f} {fps_viso2:9.1f} {fps_ours / fps_viso2:6.2f} "
              f"{fails:5d}" + (f" {span(ours):>17} {span(theirs):>18}" if args.noise else ""), flush=True)
        out.append({
            "data": row.name, "folder": row.folder, "frames": len(ds),
            "ate_m": {"ours": ate_ours, "viso2": ate_viso2, "ratio": ate_ours / ate_viso2,
                      "viso2_issue_11": row.viso2_ate_m},
            "frames_per_s": {"ours": fps_ours, "viso2": fps_viso2, "ratio": fps_ours / fps_viso2},
            "viso2_failed_frames": fails,
            "runs": {"ours": [s.__dict__ for s in ours], "viso2": [s.__dict__ for s in theirs]},
        })
    load1 = os.getloadavg()
    print(f"load average after:  {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}")
    if args.json:
        write_text_atomic(args.json, json.dumps({
            "repeat": args.repeat, "noise": args.noise, "noise_dn": args.noise_dn, "set": args.set,
            "on_failure": args.on_failure,
            "every": args.every,
            "drop": args.drop, "drop_seed": args.drop_seed,
            "viso2_lib": str(args.viso2_lib),
            "load_average_before": load0, "load_average_after": load1, "rows": out}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
