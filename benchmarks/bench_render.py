"""Benchmark: the whole synth pipeline against the bare pyrender render calls, in one run.

    .venv/bin/python benchmarks/bench_render.py [--scene scenes/kitti_urban.yaml] [--frames 60]
        [--repeats 3] [--workers 1] [--helper-process off] [--json FILE]

Renders ``--frames`` frames of the scene at its full resolution (kitti_urban: 1241x376) and reports
 - bare: pyrender's own render calls for the same frames (``OffscreenRenderer.render``, left and right
   camera, colour and depth read back, one call each),
 - pipeline: ``synth.writer.render_sequence`` for the same frames: images + depth + LIDAR + effects +
   PNG/.bin encoding + atomic writes (+ poses and manifest), into a temporary folder,
each as the median over ``--repeats`` runs, and the overhead ``pipeline / bare - 1`` (target: at most
+50 %, aim +25 %). World building and renderer start-up are one-time costs and are reported apart.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def cpu_s() -> float:
    """CPU seconds of this process (all its threads, llvmpipe's too) and of its finished children."""
    import resource

    return time.process_time() + resource.getrusage(resource.RUSAGE_CHILDREN).ru_utime + \
        resource.getrusage(resource.RUSAGE_CHILDREN).ru_stime


def bare_render_s(scene, world, trajectory, frames: list[int]) -> tuple[float, float]:
    """Wall time of the bare pyrender calls: ``pyrender.OffscreenRenderer.render(scene, FLAT)`` (colour
    and depth read back) for the left and the right camera of every frame, on the same scene nodes."""
    from synth.render import Renderer
    from synth.rig import T_world_camgl_from_camcv, camera_poses

    times_s = np.array(frames, dtype=float) / scene.rate_hz
    T_cam0, T_cam1 = camera_poses(scene.rig, trajectory.poses_at(times_s))
    with Renderer(world.render_meshes, scene.rig, cull_back_faces=True) as r:  # as the writer
        offscreen, pr_scene, node, flags = r._renderer, r.scene, r.camera_node, r._flags
        pr_scene.set_pose(node, T_world_camgl_from_camcv(T_cam0[0]))
        offscreen.render(pr_scene, flags=flags)  # warm-up (shader compilation, texture upload)
        t0, c0 = time.perf_counter(), cpu_s()
        for k in range(len(frames)):
            for T in (T_cam0[k], T_cam1[k]):
                pr_scene.set_pose(node, T_world_camgl_from_camcv(T))
                offscreen.render(pr_scene, flags=flags)
        return time.perf_counter() - t0, cpu_s() - c0


def pipeline_s(scene, world, trajectory, workers: int, helper_process) -> tuple[float, float, float, dict]:
    """(frame-loop seconds, whole-call seconds, CPU seconds, stage timings) of one full render into a
    temporary folder."""
    from synth.writer import render_sequence

    with tempfile.TemporaryDirectory(prefix="synth-bench-") as tmp:
        t0, c0 = time.perf_counter(), cpu_s()
        timing = render_sequence(scene, tmp, "00", world=world, trajectory=trajectory, workers=workers,
                                 quiet=True, helper_process=helper_process)
        total, cpu = time.perf_counter() - t0, cpu_s() - c0
    stages = {k: getattr(timing, k) for k in ("render_s", "lidar_s", "effects_s", "encode_write_s", "loop_s")}
    loop = timing.loop_s if workers == 1 else total
    return loop, total, cpu, stages


def main(argv=None) -> int:
    sys.path.insert(0, str(REPO))
    from synth.scene import load_scene
    from synth.writer import build_world_and_trajectory

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", default=str(REPO / "scenes" / "kitti_urban.yaml"))
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--helper-process", choices=["on", "off"], default="off",
                    help="effects, LIDAR, encoding and writing in a helper process instead of a thread")
    ap.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)

    scene = load_scene(args.scene, frames=args.frames)
    t0 = time.perf_counter()
    world, trajectory = build_world_and_trajectory(scene)
    world_s = time.perf_counter() - t0
    frames = list(range(scene.frames))
    print(f"scene {scene.name}: {scene.rig.width_px}x{scene.rig.height_px}, {len(frames)} frames, "
          f"LIDAR {'on' if scene.lidar else 'off'}; world built in {world_s:.2f} s", flush=True)

    helper_process = args.helper_process == "on"
    bare, bare_cpu, loops, totals, cpus, stages = [], [], [], [], [], []
    for rep in range(args.repeats):  # interleaved, so both see the same machine load
        b_s, b_cpu = bare_render_s(scene, world, trajectory, frames)
        bare.append(b_s)
        bare_cpu.append(b_cpu)
        loop, total, cpu, st = pipeline_s(scene, world, trajectory, args.workers, helper_process)
        loops.append(loop)
        totals.append(total)
        cpus.append(cpu)
        stages.append(st)
        print(f"  run {rep + 1}: bare render {b_s:.2f} s ({b_cpu:.2f} s CPU), pipeline {loop:.2f} s "
              f"(call {total:.2f} s, {cpu:.2f} s CPU)", flush=True)
    n = len(frames)
    b, p = float(np.median(bare)), float(np.median(loops))
    med_stage = {k: float(np.median([s[k] for s in stages])) for k in stages[0]}
    result = {
        "scene": scene.name, "resolution_px": [scene.rig.width_px, scene.rig.height_px], "frames": n,
        "workers": args.workers, "repeats": args.repeats,
        "bare_render_s": b, "bare_render_fps": n / b,
        "pipeline_s": p, "pipeline_fps": n / p, "pipeline_call_s": float(np.median(totals)),
        "overhead_pct": 100.0 * (p / b - 1.0), "stages_s": med_stage, "world_build_s": world_s,
        "bare_cpu_s": float(np.median(bare_cpu)), "pipeline_cpu_s": float(np.median(cpus)),
        "cpu_overhead_pct": 100.0 * (float(np.median(cpus)) / float(np.median(bare_cpu)) - 1.0),
    }
    print(f"bare pyrender render calls: {n / b:6.2f} stereo frames/s ({1000 * b / n:.0f} ms/frame)")
    print(f"whole pipeline            : {n / p:6.2f} stereo frames/s ({1000 * p / n:.0f} ms/frame)")
    print(f"overhead beyond the render calls: {result['overhead_pct']:+.0f} % wall clock, "
          f"{result['cpu_overhead_pct']:+.0f} % CPU time  (target <= +50 %, aim +25 %)")
    print("pipeline stages (median s; the helper thread's stages overlap the renders): "
          + ", ".join(f"{k}={v:.2f}" for k, v in med_stage.items()))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
