"""Measure tests/test_vo_scenes.py's figures the way its bounds were measured.

    .venv/bin/python benchmarks/scene_bounds.py SCENE [SCENE ...] --out DIR [--modes stereo descriptor]
        [--copies 6] [--set KEY=VALUE ...]

Per scene (the test's case: half resolution, its frames and ``--set`` assignments), the inputs are
this rendering, ``--copies`` copies of it with one pixel changed by 48 DN in 15 % of the images
(seeded by the copy's number: which images, which pixel, up or down), and a render under another
PYTHONHASHSEED (synth's output depends on it by single pixels). Each runs through ``vo run`` with
the default configuration (plus ``--set``); per mode the lost frames, the ATE (SE3) and, where the
scene stops, the drift while standing, then the worst of each: the test's bound is the worst times
its MARGIN.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))


def render(scene: str, out: Path, hash_seed: str) -> None:
    from test_vo_scenes import CASES, SCENES, half_resolution

    if (out / "poses").is_dir():
        return
    case = CASES[scene]
    argv = [sys.executable, "-m", "synth.cli", "render", str(SCENES / f"{scene}.yaml"), "--out", str(out),
            "--frames", str(case.frames), "--quiet"]
    for s in (*half_resolution(scene), *case.sets):
        argv += ["--set", s]
    env = {**os.environ, "PYTHONHASHSEED": hash_seed, "PYTHONPATH": str(REPO)}
    subprocess.run(argv, check=True, env=env)


def perturbed_copy(src: Path, dst: Path, seed: int) -> None:
    """``src`` with one pixel changed by +-48 DN in 15 % of its images (left and right)."""
    import cv2

    if dst.is_dir():
        shutil.rmtree(dst)
    shutil.copytree(src, dst)
    rng = np.random.default_rng(seed)
    images = sorted((dst / "sequences" / "00").glob("image_[01]/*.png"))
    for p in rng.choice(images, size=max(1, round(0.15 * len(images))), replace=False):
        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        v, u = rng.integers(0, img.shape[0]), rng.integers(0, img.shape[1])
        img[v, u] = np.clip(int(img[v, u]) + (48 if rng.random() < 0.5 else -48), 0, 255)
        cv2.imwrite(str(p), img)


def score(root: Path, mode: str, sets: list[str], out: Path) -> dict:
    from vo.cli import main as vo_main
    from vo.eval.io import read_kitti_poses
    from vo.eval.metrics import ate

    argv = ["run", str(root), "--mode", mode, "--out", str(out), "--quiet", "--force"]
    argv += ["--max-lost-fraction", "1"]
    for s in sets:
        argv += ["--set", s]
    if vo_main(argv) != 0:
        raise SystemExit(f"vo run {root} --mode {mode} failed")
    gt = read_kitti_poses(root / "poses" / "00.txt")
    est = read_kitti_poses(out / "00.txt")
    totals = json.loads((out / "00_stats.json").read_text())["totals"]
    row = {"lost": int(totals["lost_frames"]), "ate_m": float(ate(gt, est, align="se3").rmse)}
    step = np.linalg.norm(np.diff(gt[:, :3, 3], axis=0), axis=1)
    still = np.flatnonzero(step == 0.0)
    if len(still) >= 10:
        a, b = still[0], still[-1] + 1
        row["standstill_drift_m"] = float(np.linalg.norm(est[b, :3, 3] - est[a, :3, 3]))
    return row


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("scenes", nargs="+")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--modes", nargs="+", default=["stereo", "descriptor"])
    ap.add_argument("--copies", type=int, default=6)
    ap.add_argument("--set", dest="sets", action="append", default=[])
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    results = {}
    for scene in args.scenes:
        base = args.out / scene / "render"
        render(scene, base, "0")
        inputs = [("render", base)]
        for k in range(args.copies):
            dst = args.out / scene / f"copy{k + 1}"
            perturbed_copy(base, dst, k + 1)
            inputs.append((f"copy{k + 1}", dst))
        other = args.out / scene / "hashseed1"
        render(scene, other, "1")
        inputs.append(("hashseed1", other))
        for mode in args.modes:
            rows = {}
            for name, root in inputs:
                rows[name] = score(root, mode, args.sets, args.out / scene / "vo" / f"{name}-{mode}")
                r = rows[name]
                drift = f"{r['standstill_drift_m'] * 1e3:.2f} mm" if "standstill_drift_m" in r else "-"
                print(f"{scene:<20} {mode:<10} {name:<10} lost {r['lost']:3d} ATE {r['ate_m']:.4f} m "
                      f"standing {drift}", flush=True)
            worst = {k: max(r[k] for r in rows.values()) for k in rows["render"]}
            print(f"{scene:<20} {mode:<10} worst      lost {worst['lost']:3d} ATE {worst['ate_m']:.4f} m"
                  + (f" standing {worst['standstill_drift_m'] * 1e3:.2f} mm" if "standstill_drift_m" in worst
                     else ""), flush=True)
            results[f"{scene}/{mode}"] = {"runs": rows, "worst": worst}
    if args.json:
        args.json.write_text(json.dumps(results, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
