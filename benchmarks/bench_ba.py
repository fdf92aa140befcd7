"""Bundle-adjustment backends and motion-only refinement on synthetic windows of the VO's sizes.

    .venv/bin/python benchmarks/bench_ba.py [--repeats 5] [--seeds 3] [--backends schur,scipy,gtsam,pyceres]
                                            [--json FILE]

Windows (vo.backend.ba_synth.make_window): KITTI-like rig (fx 718.9 px, baseline 0.537 m, 1241x376),
keyframes 1 m apart, landmarks at 3..40 m seen by runs of 2..6 keyframes, 0.5 px noise, 5 % gross
outliers (8..40 px), 10 % mono observations, 2 fixed keyframes, start perturbed by 5 cm / 0.5 deg
per axis (poses) and 10 cm per axis (landmarks); max_iters 10 for every backend.
Reported per backend and window size: median wall time over repeats (then median over seeds), ratio
to the fastest, max pose error after the solve (translation mm, rotation deg; mean over seeds), the
robust cost at the solution (the same cost function for every backend) and outlier recall.
refine_pose: one keyframe's observations of 200/400/800 landmarks, start perturbed 5 cm / 0.5 deg.
"""

from __future__ import annotations

import os

# One BLAS thread unless the caller says otherwise: on this shared 2-core machine, OpenBLAS's second
# thread spin-waits for a core and made the 7 keyframe / 1000 landmark window 8x slower (260 ms
# instead of 35 ms) while other jobs ran. Must be set before numpy is imported.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from vo.backend.ba import bundle_adjust, refine_pose  # noqa: E402
from vo.backend.ba_synth import make_window, perturb_pose, pose_errors  # noqa: E402

WINDOWS = [(5, 300), (7, 1000), (10, 1500)]
REFINE_POINTS = [200, 400, 800]


def _time(fn, repeats: int) -> tuple[float, float, object]:
    """Median wall time and median CPU time of this process (s), and the last result.

    CPU time is the steadier figure on a machine shared with other jobs (it leaves out the time
    spent waiting for a core); wall time is what a frame budget sees.
    """
    wall, cpu, out = [], [], None
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return float(np.median(wall)), float(np.median(cpu)), out


def bench_windows(backends, repeats, seeds, max_iters=10):
    rows = []
    for n_kf, n_pts in WINDOWS:
        per_backend = {
            b: {"t": [], "cpu": [], "te": [], "re": [], "cost": [], "recall": [], "it": []} for b in backends
        }
        n_obs = []
        for seed in range(seeds):
            w = make_window(np.random.default_rng(100 + seed), n_kf=n_kf, n_points=n_pts)
            n_obs.append(len(w.obs_kf))
            for b in backends:
                reps = 1 if b == "pyceres" else repeats

                def run(b=b, w=w):
                    return bundle_adjust(
                        w.T_w_c_init, w.fixed, w.points_w_init, w.obs_kf, w.obs_pt, w.obs_uv,
                        w.obs_u_right, w.cam, max_iters=max_iters, backend=b,
                    )  # fmt: skip

                run()  # warm-up: imports, caches
                t, cpu, res = _time(run, reps)
                te, re = pose_errors(res.T_w_c, w.T_w_c_true)
                d = per_backend[b]
                d["t"].append(t)
                d["cpu"].append(cpu)
                d["te"].append(te.max())
                d["re"].append(re.max())
                d["cost"].append(res.cost_final)
                d["recall"].append(float((~res.inlier[w.outlier]).mean()))
                d["it"].append(res.iterations)
        fastest = min(np.median(per_backend[b]["cpu"]) for b in backends)
        for b in backends:
            d = per_backend[b]
            rows.append(
                {
                    "n_kf": n_kf,
                    "n_points": n_pts,
                    "n_obs": int(np.mean(n_obs)),
                    "backend": b,
                    "time_ms": 1e3 * float(np.median(d["t"])),
                    "cpu_ms": 1e3 * float(np.median(d["cpu"])),
                    "ratio": float(np.median(d["cpu"]) / fastest),
                    "pose_err_max_mm": 1e3 * float(np.mean(d["te"])),
                    "rot_err_max_deg": float(np.rad2deg(np.mean(d["re"]))),
                    "cost_final": float(np.mean(d["cost"])),
                    "outlier_recall": float(np.mean(d["recall"])),
                    "iterations": float(np.mean(d["it"])),
                }
            )
    return rows


def bench_refine(repeats, seeds):
    rows = []
    for n in REFINE_POINTS:
        ts, cs, te_all, re_all = [], [], [], []
        for seed in range(seeds):
            rng = np.random.default_rng(200 + seed)
            w = make_window(rng, n_kf=2, n_points=n, max_obs_per_point=2, n_fixed=1)
            sel = w.obs_kf == 1
            T_true = w.T_w_c_true[1]
            T0 = perturb_pose(T_true, rng, 0.05, np.deg2rad(0.5))
            pts, uv, ur = w.points_w_true[w.obs_pt[sel]], w.obs_uv[sel], w.obs_u_right[sel]

            def run(T0=T0, pts=pts, uv=uv, ur=ur, cam=w.cam):
                return refine_pose(T0, pts, uv, ur, cam)

            run()
            t, cpu, (T, _) = _time(run, repeats * 10)
            te, re = pose_errors(T[None], T_true[None])
            ts.append(t)
            cs.append(cpu)
            te_all.append(te[0])
            re_all.append(re[0])
        rows.append(
            {
                "n_points": int(sel.sum()),
                "time_ms": 1e3 * float(np.median(ts)),
                "cpu_ms": 1e3 * float(np.median(cs)),
                "pose_err_mm": 1e3 * float(np.mean(te_all)),
                "rot_err_deg": float(np.rad2deg(np.mean(re_all))),
            }
        )
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--backends", default="schur,scipy,gtsam,pyceres")
    ap.add_argument("--max-iters", type=int, default=10)
    ap.add_argument("--json", help="write the rows to this file")
    args = ap.parse_args()
    print(f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}")
    backends = [b.strip() for b in args.backends.split(",") if b.strip()]
    win = bench_windows(backends, args.repeats, args.seeds, args.max_iters)
    print("bundle_adjust (median wall and CPU time; ratio of CPU times; errors: max over the window's poses)")
    print(
        f"{'kf':>3} {'pts':>5} {'obs':>5} {'backend':>8} {'wall ms':>9} {'cpu ms':>9} {'ratio':>6} "
        f"{'t_err mm':>9} {'r_err deg':>9} {'cost':>9} {'recall':>6} {'iters':>5}"
    )
    for r in win:
        print(
            f"{r['n_kf']:>3} {r['n_points']:>5} {r['n_obs']:>5} {r['backend']:>8} {r['time_ms']:>9.1f} "
            f"{r['cpu_ms']:>9.1f} {r['ratio']:>6.1f} {r['pose_err_max_mm']:>9.3f} "
            f"{r['rot_err_max_deg']:>9.4f} {r['cost_final']:>9.1f} {r['outlier_recall']:>6.3f} "
            f"{r['iterations']:>5.1f}"
        )
    ref = bench_refine(args.repeats, args.seeds)
    print("\nrefine_pose (median wall and CPU time)")
    print(f"{'pts':>5} {'wall ms':>8} {'cpu ms':>8} {'t_err mm':>9} {'r_err deg':>9}")
    for r in ref:
        print(
            f"{r['n_points']:>5} {r['time_ms']:>8.3f} {r['cpu_ms']:>8.3f} {r['pose_err_mm']:>9.3f} "
            f"{r['rot_err_deg']:>9.4f}"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"bundle_adjust": win, "refine_pose": ref}, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
