"""How ``--mode mono_lidar`` reacts to the calibration faults of issue 9: Tr rotated by 1 degree (about
the camera's y axis: yaw; about its x axis: pitch) and LIDAR ranges scaled by 2 %.

    .venv/bin/python benchmarks/mono_lidar_faults.py ROOT [--sequence SS]

The faults are injected into what the estimator sees, through a dataset wrapper (``Faulty``), never
into the estimator. Prints ATE (SE3, as evo_ape -a), Sim3 scale and the relative drift (10..50 %,
SE3-aligned) per case; ROOT needs poses/SS.txt.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from vo.dataset import MonoLidarSequence  # noqa: E402


class Faulty(MonoLidarSequence):
    """A ``MonoLidarSequence`` whose Tr is rotated by ``rot_deg`` about ``axis`` (camera frame) and
    whose scan points are scaled by ``range_scale`` (in the LIDAR frame: every range)."""

    def __init__(self, root, sequence="00", rot_deg=0.0, axis=(0.0, 1.0, 0.0), range_scale=1.0):
        from vo.geometry import so3_exp

        super().__init__(root, sequence)
        self._T = self.calib.T_c0_lidar.copy()
        self._T[:3, :3] = so3_exp(np.deg2rad(rot_deg) * np.asarray(axis, float)) @ self._T[:3, :3]
        self.range_scale = float(range_scale)

    @property
    def T_c0_lidar(self) -> np.ndarray:
        return self._T

    def load(self, index: int):
        f = super().load(index)
        if f.scan_xyz is None:
            return f
        return replace(f, scan_xyz=f.scan_xyz * np.float32(self.range_scale))


CASES = {
    "good": {},
    "Tr yaw +1 deg": {"rot_deg": 1.0, "axis": (0.0, 1.0, 0.0)},
    "Tr pitch +1 deg": {"rot_deg": 1.0, "axis": (1.0, 0.0, 0.0)},
    "ranges x1.02": {"range_scale": 1.02},
}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("root", type=Path)
    ap.add_argument("--sequence", default="00")
    args = ap.parse_args()

    from vo.config import load_config
    from vo.estimators.mono_lidar import run_mono_lidar
    from vo.eval.evaluate import evaluate
    from vo.eval.io import read_kitti_poses

    gt = read_kitti_poses(args.root / "poses" / f"{args.sequence}.txt")
    for name, kw in CASES.items():
        res = run_mono_lidar(Faulty(args.root, args.sequence, **kw), load_config())
        se3, sim3 = evaluate(gt, res.T_c0_ci, "se3"), evaluate(gt, res.T_c0_ci, "sim3")
        ate = float(np.sqrt(np.mean(se3.ate_errors_m**2)))
        rel = se3.rel["mean"]["t_err_pct"]
        print(f"{name:16s} ATE (SE3) {ate:.4f} m  Sim3 scale {sim3.alignment.scale:.4f}  "
              f"rel drift {rel:.3f} %  lost {int(res.lost.sum())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
