"""VO on the hard shipped scenes, each short and at half resolution, through the command lines
(``synth render`` -> ``vo run``), with a bound per scene and mode: frames lost, ATE (SE(3)-aligned)
and, on exposure_change, the drift while the car stands.

Each bound is the worst value measured over equally valid inputs, times 1.3 (``MARGIN``), the
measurements next to it. The inputs: this rendering and three copies with +-1 gray level of seeded
noise in every pixel (``vo.faults``, as ``benchmarks/bench_stability.py --kind noise``); earlier
measurements used six copies with one pixel changed by 48 DN in 15 % of the images, and a render
under another PYTHONHASHSEED. The last two stand for what another
run of the same render gives: synth's output depends on the hash seed by single pixels (13 of the 96
images of tests/test_end_to_end.py's street), and some figures move with that (the descriptor on
exposure_change: ATE 0.029-0.062 m). The margin leaves room for estimator changes that move a figure
without being regressions (a trade of a little here for more elsewhere, another OpenCV or BLAS
build); a change that costs more shows here. The bounds are on these renderings, not on the scenes
in general: other render seeds (101, 102) give indoor_handheld ATE 0.0039-0.0041 m (stereo) and
0.012-0.018 m (descriptor), exposure_change 0.008-0.010 m and 0.024-0.028 m.

Cost: half resolution, 1.5-7 s of each scene, the LIDAR with a quarter of its azimuth steps (a
mono_lidar run will need the scans), one render per scene for the whole session.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from conftest import SCENES, SHIPPED_SCENES

from synth.cli import main as synth_main
from vo.cli import main as vo_main
from vo.eval.io import read_kitti_poses
from vo.eval.metrics import ate


def half_resolution(scene: str) -> list[str]:
    """``--set`` assignments for half the scene's resolution; pixel centres stay put, so
    c' = (c + 0.5) / 2 - 0.5, and the LIDAR keeps a quarter of its azimuth steps."""
    from synth.scene import load_scene

    s = load_scene(SCENES / f"{scene}.yaml", frames=1)
    r = s.rig
    w, h = r.width_px // 2, r.height_px // 2
    sx, sy = w / r.width_px, h / r.height_px
    return [
        f"rig.resolution_px=[{w}, {h}]",
        f"rig.fx_px={r.fx_px * sx}",
        f"rig.fy_px={r.fy_px * sy}",
        f"rig.cx_px={(r.cx_px + 0.5) * sx - 0.5}",
        f"rig.cy_px={(r.cy_px + 0.5) * sy - 0.5}",
        f"lidar.azimuth_steps={s.lidar.azimuth_steps // 4}",
    ]


@dataclass(frozen=True)
class Case:
    frames: int
    sets: tuple[str, ...]
    ate_m: dict[str, float]  # the worst measured, per mode
    standstill_drift_m: dict[str, float] | None = None  # the worst measured, per mode, where it stops


MARGIN = 1.3
"""Every bound is the worst measured value times this (see the module docstring for why)."""

CASES = {
    # Measured with the rig's disparity offset an unknown of the BA (stereo to 60 m from frame 0) on
    # this rendering clean and under +-1 gray level of seeded noise (vo.faults noise seeds 1..3);
    # the figures before that change in brackets.
    # 3 s of walking (1.8 m, up to 0.5 rad/s). ATE: stereo 0.0056 m (0.0040-0.0073 under noise; before
    # 0.0072), descriptor 0.0145 m (0.0201-0.0225; before 0.0171).
    "indoor_handheld": Case(60, (), {"stereo": 0.0073, "descriptor": 0.0225}),
    # 1.5 s of the fastest swings (1.8-2.4 rad/s) with the 12 ms, 8-sub-frame motion blur (0.9 m).
    # ATE: stereo 0.0099 m (0.0069-0.0102; before 0.0101), descriptor 0.0767 m (0.0701-0.0749; before
    # 0.0590; its end point is 0.22 m off).
    "fast_rotation_blur": Case(30, (), {"stereo": 0.0102, "descriptor": 0.0767}),
    # 7 s of street (12.6 m): the exposure falls to 45 % over 1 s from t = 1.5 s while driving at
    # 5 m/s, the car brakes to a 1.5 s stop at 12 m (frames 41-55) and pulls away; noise and vignetting
    # as in the scene. ATE: stereo 0.0128 m (0.0047-0.0182; before 0.0397), descriptor 0.0462 m
    # (0.0446-0.0949; before 0.0615). While standing the estimate moves: stereo 0.89 mm (0.63-1.11;
    # before 0.57: far stereo now from the first frame, its disparity noise moves a standing pose more),
    # descriptor 0.65 mm (0.78-1.39; before 3.01).
    "exposure_change": Case(
        70,
        (
            "trajectory.waypoints_m=[[0, 0], [40, 0]]",
            "trajectory.speed_profile=[{from_m: 0, speed_mps: 5.0}]",
            "trajectory.stops=[{at_m: 12, duration_s: 1.5}]",
            "effects.exposure_change_start_s=1.5",
        ),
        {"stereo": 0.0182, "descriptor": 0.0949},
        {"stereo": 0.00111, "descriptor": 0.00139},
    ),
    # 3 s in the washed-out room (2.2 m): 26-54 FAST corners per frame, the weak-texture corners of
    # frontend.weak_min_corners make up the rest (every frame was lost without them). ATE: stereo
    # 0.0058 m (0.0052-0.0070 perturbed, 0.0058 other hash seed), descriptor 0.0592 m (0.0576-0.0602,
    # 0.0592; 6-13 stereo points per frame at ORB's threshold, 75-114 with the weak keypoints).
    # Stereo again with frontend.lk_coarse_window_px 9: 0.0103 m clean, 0.0083-0.0100 under noise
    # seeds 1..3; the same code with the former 11 px coarse window gave 0.0068 and 0.0076-0.0117, so
    # the bound of 0.0070 had gone stale before that change (its worst input was 0.0117).
    "low_texture": Case(60, (), {"stereo": 0.0103, "descriptor": 0.0602}),
}


@pytest.fixture(scope="session", params=sorted(CASES))
def hard_scene(request, tmp_path_factory) -> tuple[str, Path]:
    name = request.param
    case = CASES[name]
    root = tmp_path_factory.mktemp(name) / "data"
    argv = ["render", str(SCENES / f"{name}.yaml"), "--out", str(root), "--frames", str(case.frames)]
    argv.append("--quiet")
    for s in (*half_resolution(name), *case.sets):
        argv += ["--set", s]
    assert synth_main(argv) == 0
    return name, root


@pytest.mark.parametrize("mode", ["stereo", "descriptor"])
def test_vo_on_hard_scene_meets_its_bounds(hard_scene, mode, tmp_path):
    name, root = hard_scene
    case = CASES[name]
    out = tmp_path / "vo"
    assert vo_main(["run", str(root), "--mode", mode, "--out", str(out), "--quiet"]) == 0
    gt = read_kitti_poses(root / "poses" / "00.txt")
    est = read_kitti_poses(out / "00.txt")
    assert est.shape == gt.shape == (case.frames, 4, 4)
    totals = json.loads((out / "00_stats.json").read_text())["totals"]
    assert totals["lost_frames"] == 0, f"{name} {mode}: lost frames {totals['lost_indices']}"
    e = ate(gt, est, align="se3").rmse
    bound = MARGIN * case.ate_m[mode]
    assert e <= bound, f"{name} {mode}: ATE {e:.4f} m > {bound:.4f} m (measured {case.ate_m[mode]} m)"
    if case.standstill_drift_m is not None:
        step = np.linalg.norm(np.diff(gt[:, :3, 3], axis=0), axis=1)
        still = np.flatnonzero(step == 0.0)  # steps i -> i + 1 with the car standing
        assert len(still) >= 10 and np.all(np.diff(still) == 1), "the stop is in the rendered frames"
        a, b = still[0], still[-1] + 1
        drift = float(np.linalg.norm(est[b, :3, 3] - est[a, :3, 3]))
        bound = MARGIN * case.standstill_drift_m[mode]
        assert drift <= bound, f"{name} {mode}: moved {drift * 1e3:.2f} mm standing, > {bound * 1e3:.2f}"


def test_shipped_scene_list_matches_the_folder_and_its_readme():
    """conftest.SHIPPED_SCENES (what CI requires) is what scenes/ holds and scenes/README.md lists."""
    on_disk = {p.stem for p in SCENES.glob("*.yaml")}
    listed = set(re.findall(r"^\| `(\w+)\.yaml` \|", (SCENES / "README.md").read_text(), flags=re.M))
    assert set(SHIPPED_SCENES) == on_disk == listed
    assert set(CASES) == set(SHIPPED_SCENES) - {"kitti_urban"}  # kitti_urban: test_end_to_end.py
