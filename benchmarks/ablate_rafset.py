"""What each RAFset mechanism buys: aging, overlap check, reappearance, flow outlier filter and stop
detection, each switched off in turn, on two scenes with three scene seeds.

    .venv/bin/python benchmarks/ablate_rafset.py [--out out/ablate] [--seeds 1 2 3]
        [--street-frames 150] [--indoor-frames 200]

Scenes (rendered once per seed into OUT/renders, reused by every variant and by later calls):
``street`` = scenes/kitti_urban.yaml on a 120 m L-shaped path with a 3 s stop at 30 m (1241x376,
64-beam LIDAR), its first ``--street-frames`` frames; ``indoor`` = scenes/indoor_handheld.yaml
(752x480, 16-beam LIDAR), its first ``--indoor-frames`` frames; ``street_noise`` (``--scenes``) is the
street with 2 gray levels of sensor noise. The seed changes the world, its
textures and the LIDAR noise. Every run writes a row (variant, scene, seed, ATE RMSE with SE3
alignment as evo_ape -a, Sim3 scale, relative drift over 10..50 % of the path (all segments of the
five lengths, Sim3-aligned as ``vo eval --align sim3``), the largest estimated position change while
the ground truth stands still, lost and stopped frames, runtime) to OUT/runs.csv; OUT/summary.md has
the mean and population std per variant and scene. This
``vo ablate`` stand-in is to be replaced by it when it lands.
"""

from __future__ import annotations

import argparse
import csv
import os
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

VARIANTS = {
    "all on": [],
    "aging off": ["mono_lidar.aging_enabled=false"],
    "overlap check off": ["mono_lidar.overlap_check_enabled=false"],
    "reappearance off": ["mono_lidar.reappearance_enabled=false"],
    "outlier filter off": ["mono_lidar.flow_filter_enabled=false"],
    "stop detection off": ["mono_lidar.stop_detection_enabled=false"],
}

SCENES = {
    "street": (
        "kitti_urban.yaml",
        [
            "trajectory.waypoints_m=[[0, 0], [80, 0], [80, 40]]",
            "trajectory.stops=[{at_m: 30, duration_s: 3.0}]",
            "trajectory.speed_profile=[{from_m: 0, speed_mps: 8.0}]",
        ],
    ),
    "indoor": ("indoor_handheld.yaml", []),
    # The street with sensor noise (2 gray levels): a standing camera no longer sees identical images.
    "street_noise": (
        "kitti_urban.yaml",
        [
            "trajectory.waypoints_m=[[0, 0], [80, 0], [80, 40]]",
            "trajectory.stops=[{at_m: 30, duration_s: 3.0}]",
            "trajectory.speed_profile=[{from_m: 0, speed_mps: 8.0}]",
            "effects.noise_std_dn=2.0",
        ],
    ),
}
DEFAULT_SCENES = ("street", "indoor")


def render(scene: str, seed: int, frames: int, out: Path) -> Path:
    from synth.cli import main as synth_main

    root = out / "renders" / f"{scene}_s{seed}"
    if (root / "manifest.json").is_file():
        return root
    yaml_name, sets = SCENES[scene]
    argv = ["render", str(REPO / "scenes" / yaml_name), "--out", str(root), "--seed", str(seed),
            "--frames", str(frames), "--quiet", "--force"]
    for s in sets:
        argv += ["--set", s]
    if synth_main(argv) != 0:
        raise SystemExit(f"render of {scene} seed {seed} failed")
    return root


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=REPO / "out" / "ablate")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--street-frames", type=int, default=150)
    ap.add_argument("--indoor-frames", type=int, default=200)
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    ap.add_argument("--scenes", nargs="+", default=list(DEFAULT_SCENES), choices=list(SCENES))
    args = ap.parse_args()
    os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")

    from vo.config import load_config
    from vo.dataset import open_mono_lidar
    from vo.estimators.mono_lidar import run_mono_lidar
    from vo.eval.evaluate import evaluate
    from vo.eval.io import read_kitti_poses

    args.out.mkdir(parents=True, exist_ok=True)
    frames = {"street": args.street_frames, "indoor": args.indoor_frames, "street_noise": args.street_frames}
    csv_path = args.out / "runs.csv"
    done = set()
    if csv_path.is_file():
        with open(csv_path) as fh:
            done = {(r["variant"], r["scene"], int(r["seed"])) for r in csv.DictReader(fh)}
    fields = ["variant", "scene", "seed", "ate_se3_m", "sim3_scale", "rel_t_err_pct", "stop_motion_cm",
              "lost", "stopped", "runtime_s"]
    new_file = not csv_path.is_file()
    with open(csv_path, "a", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields)
        if new_file:
            w.writeheader()
        for scene in args.scenes:
            for seed in args.seeds:
                root = render(scene, seed, frames[scene], args.out)
                gt = read_kitti_poses(root / "poses" / "00.txt")
                ds = open_mono_lidar(root)
                for variant in args.variants:
                    if (variant, scene, seed) in done:
                        continue
                    cfg = load_config(None, VARIANTS[variant])
                    t0 = time.perf_counter()
                    res = run_mono_lidar(ds, cfg)
                    runtime = time.perf_counter() - t0
                    se3 = evaluate(gt, res.T_c0_ci, "se3")
                    sim3 = evaluate(gt, res.T_c0_ci, "sim3")
                    rel = sim3.rel["mean"]["t_err_pct"]
                    tot = res.stats_dict()["totals"]
                    row = {
                        "variant": variant, "scene": scene, "seed": seed,
                        "ate_se3_m": f"{float(np.sqrt(np.mean(se3.ate_errors_m ** 2))):.5f}",
                        "sim3_scale": f"{sim3.alignment.scale:.5f}",
                        "rel_t_err_pct": f"{rel:.4f}" if rel is not None else "",
                        "stop_motion_cm": f"{stop_motion_m(gt, res.T_c0_ci) * 100:.3f}",
                        "lost": tot["lost_frames"], "stopped": tot["stopped_frames"],
                        "runtime_s": f"{runtime:.2f}",
                    }
                    w.writerow(row)
                    fh.flush()
                    print(" ".join(f"{k}={v}" for k, v in row.items()), flush=True)
    write_summary(csv_path, args.out / "summary.md")
    print((args.out / "summary.md").read_text())
    return 0


def stop_motion_m(gt: np.ndarray, est: np.ndarray) -> float:
    """Largest estimated position change over the frames where the ground truth stands still
    (NaN when it never does)."""
    step = np.linalg.norm(np.diff(gt[:, :3, 3], axis=0), axis=1)
    still = np.flatnonzero(step < 1e-6)
    if still.size == 0:
        return float("nan")
    frames = np.r_[still, still + 1]
    runs = np.split(np.unique(frames), np.flatnonzero(np.diff(np.unique(frames)) > 1) + 1)
    return max(float(np.linalg.norm(est[r, :3, 3] - est[r[0], :3, 3], axis=1).max()) for r in runs)


def write_summary(csv_path: Path, md_path: Path) -> None:
    with open(csv_path) as fh:
        rows = list(csv.DictReader(fh))
    lines = ["| Variant | Scene | runs | RMS ATE (m) | RMS ATE std | rel. drift (%) | drift std | Sim3 scale "
             "| stop motion (cm) | lost | Runtime (s) | Runtime std |", "|" + "---|" * 12]
    for variant in VARIANTS:
        for scene in SCENES:
            sel = [r for r in rows if r["variant"] == variant and r["scene"] == scene]
            if not sel:
                continue
            ate = np.array([float(r["ate_se3_m"]) for r in sel])
            drift = np.array([float(r["rel_t_err_pct"]) for r in sel if r["rel_t_err_pct"]])
            scale = np.array([float(r["sim3_scale"]) for r in sel])
            rt = np.array([float(r["runtime_s"]) for r in sel])
            lost = sum(int(r["lost"]) for r in sel)
            stop = np.array([float(r["stop_motion_cm"]) for r in sel])
            stop_txt = f"{np.nanmax(stop):.2f}" if np.isfinite(stop).any() else "-"
            lines.append(
                f"| {variant} | {scene} | {len(sel)} | {ate.mean():.4f} | {ate.std():.4f} | "
                f"{drift.mean():.3f} | {drift.std():.3f} | {scale.mean():.4f} | {stop_txt} | {lost} | "
                f"{rt.mean():.1f} | {rt.std():.1f} |"
            )
    from vo.eval.io import write_text_atomic

    write_text_atomic(md_path, "\n".join(lines) + "\n")


if __name__ == "__main__":
    sys.exit(main())
