"""Issue 11's table for our side: the default stereo VO on the shipped scenes and the real snippet.

    .venv/bin/python benchmarks/bench_stereo_table.py [--renders DIR] [--snippet ROOT]
        [--variant NAME=KEY=VALUE[,KEY=VALUE...] ...] [--json FILE]

Renders are read from DIR (default ``out/``), one dataset root per scene, made once with
``synth render`` (see the commands printed with ``--print-render-commands``); the real KITTI snippet
from ``$SYNTHVO_REFDATA/kitti-snippet``. Every variant (``default`` = ``vo run --mode stereo`` with
no configuration, plus each ``--variant``) runs on every dataset in the same run, so that a change is
judged on all of them at once. Per row: ATE (SE3 alignment, as evo_ape -a), drift (translation error
over 10..50 % of the path, the rel protocol of ``vo eval``, %), rotation drift (deg/100 m, same
segments), frames per second with image loading (wall time of the whole run), lost frames, and the
ATE as a ratio of half VISO2-S's figure from the issue (<= 1 meets its target).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from bench_stability import FirstFrames, open_with_gt, score_run  # noqa: E402


@dataclass(frozen=True)
class Row:
    """A dataset of the table: its folder, frames used (None: all) and VISO2-S's ATE from issue 11."""

    name: str
    folder: str
    frames: int | None
    viso2_ate_m: float
    render: str


ROWS = (
    Row("KITTI snippet (real)", "kitti-snippet", None, 0.1198, ""),
    Row("kitti_urban", "kitti_urban", None, 0.4234, "scenes/kitti_urban.yaml"),
    Row("exposure_change", "exposure_change", None, 0.1219, "scenes/exposure_change.yaml"),
    Row("fast_rotation_blur 300", "fast_rotation_blur", 300, 0.0487,
        "scenes/fast_rotation_blur.yaml --frames 300"),
    Row("indoor_handheld", "indoor_handheld", None, 0.0585, "scenes/indoor_handheld.yaml"),
)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--renders", type=Path, default=REPO / "out")
    refdata = Path(os.environ.get("SYNTHVO_REFDATA", REPO.parent / "shared" / "data"))
    ap.add_argument("--snippet", type=Path, default=refdata / "kitti-snippet")
    ap.add_argument("--only", nargs="+", default=None, help="folders of the rows to run (default: all)")
    ap.add_argument("--variant", action="append", default=[], metavar="NAME=KEY=VALUE[,KEY=VALUE]")
    ap.add_argument("--no-default", action="store_true", help="run the variants only")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--print-render-commands", action="store_true")
    args = ap.parse_args()

    if args.print_render_commands:
        for r in ROWS:
            if r.render:
                print(f"synth render {r.render} --out {args.renders / r.folder}")
        return 0

    from vo.config import load_config

    variants = [] if args.no_default else [("default", [])]
    for v in args.variant:
        name, _, sets = v.partition("=")
        variants.append((name, [s for s in sets.split(",") if s]))
    configs = [(name, load_config(None, sets)) for name, sets in variants]
    out = []
    print(f"{'data':<24} {'variant':<14} {'ATE m':>8} {'target':>7} {'ratio':>6} {'drift %':>8} "
          f"{'rot deg/100m':>12} {'fps':>6} {'lost':>5}")
    for row in ROWS:
        if args.only and row.folder not in args.only:
            continue
        root = args.snippet if row.folder == "kitti-snippet" else args.renders / row.folder
        if not (root / "poses").is_dir():
            print(f"{row.name:<24} missing: {root} (render it: --print-render-commands)")
            continue
        ds, gt = open_with_gt(root, "00")
        target = 0.5 * row.viso2_ate_m
        for name, cfg in configs:
            run_ds = FirstFrames(ds, row.frames)
            s, _ = score_run(run_ds, gt, cfg)
            out.append({"data": row.name, "variant": name, **s.__dict__, "target_ate_m": target})
            drift = "-" if s.drift_pct is None else f"{s.drift_pct:.3f}"
            rot = "-" if s.rot_drift_deg_per_100m is None else f"{s.rot_drift_deg_per_100m:.3f}"
            print(f"{row.name:<24} {name:<14} {s.ate_m:8.4f} {target:7.4f} {s.ate_m / target:6.2f} "
                  f"{drift:>8} {rot:>12} {s.frames_per_s:6.1f} {s.lost:5d}", flush=True)
    if args.json:
        args.json.write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
