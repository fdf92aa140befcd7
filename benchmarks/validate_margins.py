"""The figures behind the thresholds of tests/test_validate.py: the good build and each injected
fault on one dataset, on the clean input and under seeded input noise (1 gray level).

    PYTHONPATH=. python benchmarks/validate_margins.py ROOT [--mode stereo] [--seeds 3]

ROOT: a dataset with ground truth (the tests use the short street at half KITTI resolution:
``synth render scenes/kitti_urban.yaml --seed 7`` with tests/conftest.py's SHORT_STREET + HALF_KITTI).
Prints one line per (fault, noise seed): scale error, ATE, drift, lost frames, inlier share.
"""

from __future__ import annotations

import argparse
import dataclasses
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def main() -> None:
    from vo.faults import FAULTS, Faults
    from vo.validate import effective_config, run_and_evaluate

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("root")
    ap.add_argument("--mode", default="stereo")
    ap.add_argument("--seeds", type=int, default=3, help="noise seeds besides the clean input")
    ap.add_argument("--faults", nargs="*", default=["good", *FAULTS])
    args = ap.parse_args()
    head = ("noise", "scale %", "ATE m", "drift %", "lost", "inl %")
    print(f"{'fault':20s} " + " ".join(f"{h:>8s}" for h in head))
    for name in args.faults:
        base = FAULTS.get(name, Faults())
        for seed in range(args.seeds + 1):
            f = dataclasses.replace(base, input_noise_dn=1 if seed else 0, noise_seed=seed)
            try:
                m = run_and_evaluate(args.root, "00", args.mode, effective_config(None, [], f), faults=f)
            except Exception as e:  # noqa: BLE001 - report and go on
                print(f"{name:20s} {seed:5d} error: {e}")
                continue
            drift = "-" if m.drift_pct is None else f"{m.drift_pct:.3f}"
            print(f"{name:20s} {seed:5d} {m.scale_err_pct:+8.2f} {m.ate_m:8.4f} {drift:>8s} {m.lost:5d} "
                  f"{m.inlier_pct:6.2f}", flush=True)


if __name__ == "__main__":
    main()
