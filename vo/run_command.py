"""``vo run ROOT --mode {stereo,mono_lidar,descriptor} --out OUT [--sequence SS] [--config FILE] [--set]``.

Parses, loads, calls ``vo.pipeline.run_sequence``, saves OUT/SS.txt, OUT/SS_tum.txt, OUT/SS_stats.json.
"""

from __future__ import annotations

import argparse
import logging

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("root", metavar="ROOT", help="dataset root in the KITTI odometry layout")
    parser.add_argument("--sequence", default="00", metavar="SS", help="two-digit sequence (default 00)")
    parser.add_argument(
        "--mode",
        required=True,
        choices=("stereo", "mono_lidar", "descriptor"),
        help="stereo: optical-flow front end; descriptor: ORB by descriptor; mono_lidar: camera + LIDAR",
    )
    parser.add_argument("--config", metavar="FILE", help="VO configuration YAML (see docs/vo_config.md)")
    parser.add_argument(
        "--set",
        dest="assignments",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a configuration key, e.g. --set frontend.grid_cell_px=40 (repeatable)",
    )
    parser.add_argument("--out", required=True, metavar="OUT", help="output folder")
    parser.add_argument("--quiet", action="store_true", help="no progress bar, warnings only")
    parser.add_argument("--verbose", action="store_true", help="debug logging")


def run(args: argparse.Namespace) -> int:
    from vo.cliutil import setup_logging
    from vo.config import load_config
    from vo.dataset import open_sequence
    from vo.pipeline import run_sequence, write_outputs

    setup_logging(quiet=args.quiet, verbose=args.verbose)
    config = load_config(args.config, args.assignments)
    if args.mode == "mono_lidar":
        from vo.dataset import open_mono_lidar
        from vo.estimators.mono_lidar import run_mono_lidar

        result = run_mono_lidar(open_mono_lidar(args.root, args.sequence), config, quiet=args.quiet)
    else:
        result = run_sequence(open_sequence(args.root, args.sequence), config, args.mode, quiet=args.quiet)
    paths = write_outputs(result, args.out, args.sequence)
    totals = result.stats_dict()["totals"]
    log.info(
        "%d frames, %d lost, %d keyframes, %.1f frames/s; wrote %s",
        totals["frames"], totals["lost_frames"], totals["keyframes"], totals["frames_per_s"] or 0.0,
        ", ".join(str(p) for p in paths.values()),
    )
    return 0
