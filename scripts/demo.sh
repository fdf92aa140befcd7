#!/usr/bin/env bash
# Set up (scripts/setup.sh), render a short sequence of a shipped scene, check it, run stereo VO on
# it, print the ATE and write a plot. Output goes to out/demo/.
# The kitti_urban street is shortened with --set to about 100 m with one turn (about 130 frames):
# a straight-only path would make the SE(3) alignment of the ATE degenerate, as in evo.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export PYOPENGL_PLATFORM=osmesa
out=out/demo
.venv/bin/synth render scenes/kitti_urban.yaml --out "$out/data" --seed 1 --force \
    --set 'trajectory.waypoints_m=[[0, 0], [60, 0], [60, 50]]' --set 'trajectory.stops=[]' \
    --set 'trajectory.speed_profile=[{from_m: 0, speed_mps: 8.0}]'
.venv/bin/synth check "$out/data"
.venv/bin/vo run "$out/data" --mode stereo --out "$out/vo" --force
.venv/bin/vo eval --gt "$out/data/poses/00.txt" --est "$out/vo/00.txt" --align se3 \
    --json "$out/eval.json" --plot "$out/eval.png"
echo "demo: plot written to $out/eval.png"
