"""Cost of preparing each shipped scene, as ``synth render`` does before its first frame:
load + validate the YAML, build the world (textures + geometry), build the trajectory, and the
geometric scene check. Also reports the world's size and the trajectory's extent.

    .venv/bin/python benchmarks/bench_scene.py [scenes/kitti_urban.yaml ...]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from synth.scene import load_scene
from synth.scene_check import validate_scene_geometry
from synth.trajectory import build_trajectory
from synth.world import build_world


def main(paths: list[str]) -> int:
    if not paths:
        paths = sorted(str(p) for p in (Path(__file__).resolve().parents[1] / "scenes").glob("*.yaml"))
    header = f"{'scene':24s} {'load_s':>7s} {'world_s':>8s} {'traj_s':>7s} {'check_s':>8s} {'meshes':>6s} "
    print(header + f"{'faces':>7s} {'frames':>6s} {'path_m':>8s}")
    for path in paths:
        t0 = time.perf_counter()
        scene = load_scene(path)
        t1 = time.perf_counter()
        world = build_world(scene)
        t2 = time.perf_counter()
        traj = build_trajectory(scene)
        t3 = time.perf_counter()
        validate_scene_geometry(scene, world, traj)
        t4 = time.perf_counter()
        pos = traj.positions_at(scene.frame_times_s())
        length = float(np.linalg.norm(np.diff(pos, axis=0), axis=1).sum())
        print(
            f"{Path(path).name:24s} {t1 - t0:7.2f} {t2 - t1:8.2f} {t3 - t2:7.3f} {t4 - t3:8.3f} "
            f"{len(world.render_meshes):6d} {len(world.collision_mesh.faces):7d} {scene.frames:6d} "
            f"{length:8.1f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
