"""Speed (and accuracy) of ``vo run`` per mode, with per-stage medians.

    .venv/bin/python benchmarks/bench_vo.py [--data ROOT] [--sequence SS] [--mode stereo descriptor]
        [--size 1241x376] [--repeat 3] [--set KEY=VALUE ...] [--variant NAME=KEY=VALUE[,KEY=VALUE] ...]

By default it runs on the real KITTI snippet (``$SYNTHVO_REFDATA/kitti-snippet``, 1226x370), resized
to 1241x376 (the KITTI 00-02 size of the speed target) into a temporary copy with the calibration
scaled to match. Frames per second are measured on wall time over the whole sequence, image loading
(PNG decoding) included; each repeat is a fresh run; the median repeat is reported with its per-stage
medians (ms). With ground truth present, the ATE (SE3 alignment, as evo_ape -a) and the end-point error
are printed too. Each ``--variant`` (the ``--set`` configuration plus its own assignments) runs
interleaved with the base configuration, repeat by repeat, so that both see the same machine load;
its frames per second are also given as a ratio of the base's (median runs).
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def resized_copy(root: Path, sequence: str, size: tuple[int, int], out: Path) -> Path:
    """A copy of ``root``'s sequence with images resized to ``size`` (w, h) and P0/P1 scaled.

    ``cv2.resize`` maps pixel centres (x + 0.5) / s - 0.5 back to the source, so u' = s u + (s - 1) / 2:
    the principal point moves by (s - 1) / 2 on top of the scaling (0.25 px at half size)."""
    import cv2

    from vo.kitti_format import Calib, format_calib, read_calib

    src = root / "sequences" / sequence
    dst = out / "sequences" / sequence
    calib = read_calib(src / "calib.txt")
    first = cv2.imread(str(src / "image_0" / "000000.png"), cv2.IMREAD_GRAYSCALE)
    sx, sy = size[0] / first.shape[1], size[1] / first.shape[0]
    S = np.array([[sx, 0.0, (sx - 1.0) / 2.0], [0.0, sy, (sy - 1.0) / 2.0], [0.0, 0.0, 1.0]])
    for cam in ("image_0", "image_1"):
        (dst / cam).mkdir(parents=True)
        for p in sorted((src / cam).glob("*.png")):
            img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
            cv2.imwrite(str(dst / cam / p.name), cv2.resize(img, size, interpolation=cv2.INTER_LINEAR))
    (dst / "calib.txt").write_text(format_calib(Calib(S @ calib.P0, S @ calib.P1)))
    shutil.copy(src / "times.txt", dst / "times.txt")
    if (root / "poses" / f"{sequence}.txt").is_file():
        (out / "poses").mkdir()
        shutil.copy(root / "poses" / f"{sequence}.txt", out / "poses" / f"{sequence}.txt")
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    default_data = Path(os.environ.get("SYNTHVO_REFDATA", REPO.parent / "shared" / "data")) / "kitti-snippet"
    ap.add_argument("--data", type=Path, default=default_data)
    ap.add_argument("--sequence", default="00")
    ap.add_argument("--mode", nargs="+", default=["stereo"], choices=["stereo", "descriptor"])
    ap.add_argument("--size", default="1241x376", help="WxH to resize to, or 'native'")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-prefetch", action="store_true", help="load images on the estimator's thread")
    ap.add_argument("--cv-threads", type=int, default=None, help="cv2.setNumThreads (default: OpenCV's)")
    ap.add_argument("--set", dest="assignments", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--variant", action="append", default=[], metavar="NAME=KEY=VALUE[,KEY=VALUE]",
                    help="a configuration timed against the base in the same run")
    args = ap.parse_args()

    import cv2

    from vo.config import load_config
    from vo.dataset import open_sequence
    from vo.eval.io import read_kitti_poses
    from vo.eval.metrics import ate
    from vo.pipeline import STAGES, run_sequence

    if args.cv_threads is not None:
        cv2.setNumThreads(args.cv_threads)
    configs = [("base", load_config(None, args.assignments))]
    for v in args.variant:
        name, _, sets = v.partition("=")
        configs.append((name, load_config(None, [*args.assignments, *(x for x in sets.split(",") if x)])))
    with tempfile.TemporaryDirectory(prefix="bench_vo_") as tmp:
        root = args.data
        if args.size != "native":
            w, h = (int(v) for v in args.size.lower().split("x"))
            root = resized_copy(args.data, args.sequence, (w, h), Path(tmp))
        ds = open_sequence(root, args.sequence)
        gt_path = root / "poses" / f"{args.sequence}.txt"
        gt = read_kitti_poses(gt_path) if gt_path.is_file() else None
        print(f"data {args.data} -> {ds.image_size[0]}x{ds.image_size[1]}, {len(ds)} frames, "
              f"cv2 threads {cv2.getNumThreads()}, prefetch {not args.no_prefetch}")
        # Baseline measured in the same run: reading and decoding every stereo pair, nothing else.
        load_walls = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            for i in range(len(ds)):
                ds.load(i).right  # noqa: B018 (decoded too: load leaves it to its first use)
            load_walls.append(time.perf_counter() - t0)
        load_wall = float(np.median(load_walls))
        print(f"[load only] {len(ds) / load_wall:.1f} frames/s (wall, median of {args.repeat})")
        for mode in args.mode:
            for _, cfg in configs:
                run_sequence(ds, cfg, mode, prefetch=not args.no_prefetch)  # warm-up: imports, caches
            runs: dict[str, list] = {name: [] for name, _ in configs}
            for _ in range(args.repeat):
                for name, cfg in configs:
                    t0 = time.perf_counter()
                    res = run_sequence(ds, cfg, mode, prefetch=not args.no_prefetch)
                    runs[name].append((time.perf_counter() - t0, res))
            base_wall = None
            for name, _ in configs:
                rs = sorted(runs[name], key=lambda r: r[0])
                wall, res = rs[len(rs) // 2]  # the median run
                base_wall = wall if base_wall is None else base_wall
                tag = mode if name == "base" else f"{mode} {name}"
                tot = res.stats_dict()["totals"]
                med = tot["ms_median"]
                line = " ".join(f"{s}={med[s]:.2f}" for s in STAGES)
                fps = len(ds) / wall
                ratio = "" if name == "base" else f"; {base_wall / wall:.2f}x the base's frames/s"
                print(f"[{tag}] {fps:.1f} frames/s (wall, median of {args.repeat}; "
                      f"{wall / load_wall:.1f}x the loading-only time{ratio}); keyframes {tot['keyframes']}, "
                      f"lost {tot['lost_frames']}, tracked {tot['tracked_mean']:.0f}")
                print(f"[{tag}] median ms per stage: {line}")
                kf = [f for f in res.frames if f.keyframe]
                if kf:
                    kf_line = " ".join(f"{s}={np.median([f.ms.get(s, 0.0) for f in kf]):.2f}" for s in STAGES)
                    print(f"[{tag}] keyframes only:      {kf_line}")
                if gt is not None:
                    end = float(np.linalg.norm(res.T_c0_ci[-1, :3, 3] - gt[-1, :3, 3]))
                    rmse = ate(gt, res.T_c0_ci, align="se3").rmse
                    print(f"[{tag}] ATE (SE3) {rmse:.4f} m, end-point error {end:.3f} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
