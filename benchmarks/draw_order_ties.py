"""Diagnostic: does a scene's image depend on the order in which its meshes are drawn?

    .venv/bin/python benchmarks/draw_order_ties.py scenes/kitti_urban.yaml [--frames N] [--step K]
        [--set KEY=VALUE ...]

Renders both cameras of every K-th of the first N frames twice, the meshes and the triangles of each
drawn forward and then backward (``synth.render.draw_order_differences``), and prints the pixels
that differ (0 = the image is a function of the geometry alone). Exit 1 when any pixel differs.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np


def main(argv=None) -> int:
    from synth.render import draw_order_differences
    from synth.rig import camera_poses
    from synth.scene import load_scene
    from synth.writer import build_world_and_trajectory

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene")
    ap.add_argument("--frames", type=int, default=None, help="frames to look at (default: the scene's)")
    ap.add_argument("--step", type=int, default=1, help="every STEP-th frame")
    ap.add_argument("--set", action="append", default=[], dest="overrides", metavar="KEY=VALUE")
    args = ap.parse_args(argv)
    scene = load_scene(args.scene, args.overrides, frames=args.frames)
    world, trajectory = build_world_and_trajectory(scene)
    times_s = scene.frame_times_s()[:: args.step]
    T0, T1 = camera_poses(scene.rig, trajectory.poses_at(times_s))
    diff = draw_order_differences(world.render_meshes, scene.rig, np.concatenate([T0, T1]))
    n = len(times_s)
    worst = np.argsort(diff)[::-1][:5]
    print(f"{scene.name}: {len(world.render_meshes)} meshes, {2 * n} images ({n} frames, step {args.step}): "
          f"{int(diff.sum())} pixels differ between the two draw orders, in {int(np.count_nonzero(diff))} "
          f"images" + ("" if not diff.any() else "; most in frames " + ", ".join(
              f"{int(times_s[k % n] * scene.rate_hz)} (cam {k // n}): {diff[k]}" for k in worst if diff[k])))
    return 1 if diff.any() else 0


if __name__ == "__main__":
    sys.exit(main())
