"""``vo validate SCENE.yaml... | --dataset ROOT``: parse, call ``vo.validate``, print the table.

Exit 0 when every (scene, mode) passes, 1 when any threshold is passed or a run fails, 2 on bad input.
"""

from __future__ import annotations

import argparse
import logging

log = logging.getLogger(__name__)

MODES = ("stereo", "mono_lidar", "descriptor")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenes", nargs="*", metavar="SCENE.yaml",
                        help="scene files to render, run and judge")
    parser.add_argument("--dataset", metavar="ROOT",
                        help="judge an existing dataset with ground truth (rendered or real KITTI) instead")
    parser.add_argument("--cameras", metavar="L,R",
                        help="with --dataset: the KITTI cameras to run on, as vo run --cameras (default 0,1; "
                             "2,3: the colour pair image_2/, image_3/)")
    parser.add_argument("--sequence", action="append", metavar="SS",
                        help="with --dataset: sequence to judge (repeatable; default: all with poses/SS.txt)")
    parser.add_argument("--mode", nargs="+", choices=MODES, metavar="MODE",
                        help="modes to run: stereo, descriptor, mono_lidar (default: the scene's "
                             "validate.modes, or stereo)")
    parser.add_argument("--config", metavar="FILE", help="VO configuration YAML (see docs/vo_config.md)")
    parser.add_argument("--set", dest="assignments", action="append", default=[], metavar="KEY=VALUE",
                        help="a scene key (rig.baseline_m=0.3) or a VO key (frontend.grid_cell_px=40); "
                             "prefix scene. or vo. where both have it (seed); repeatable")
    parser.add_argument("--max-ate-m", type=float, metavar="X",
                        help="fail when the RMS ATE is above X metres")
    parser.add_argument("--max-drift-pct", type=float, metavar="Y",
                        help="fail when the drift (mean over 10..50 %% of the path) is above Y %%")
    parser.add_argument("--max-scale-err-pct", type=float, metavar="S",
                        help="fail when the estimate's scale (Sim(3) alignment) is off by more than S %%")
    parser.add_argument("--max-lost", type=int, metavar="N", help="fail when more than N frames are lost")
    parser.add_argument("--min-inlier-pct", type=float, metavar="P",
                        help="fail when the mean share of tracked features kept as inliers is below P %%")
    parser.add_argument("--align", choices=("se3", "sim3", "none"),
                        help="alignment before ATE and drift (default: the scene's validate.align, or se3)")
    parser.add_argument("--cache", metavar="DIR",
                        help="render cache (default $SYNTHVO_CACHE/validate, else ~/.cache/synthvo/validate)")
    parser.add_argument("--inject", metavar="FAULT",
                        help="inject a known fault to check that the thresholds catch it: baseline_5pct, "
                             "right_late_1_frame, no_fb_check, tr_rotated_1deg, tr_yawed_1deg, "
                             "lidar_ranges_2pct (docs/validate.md)")
    parser.add_argument("--quiet", action="store_true", help="no progress bars, warnings only")
    parser.add_argument("--verbose", action="store_true", help="debug logging")


def run(args: argparse.Namespace) -> int:
    from vo.cliutil import setup_logging
    from vo.errors import CheckFailed, InputError
    from vo.faults import fault
    from vo.validate import Thresholds, validate_dataset, validate_scenes

    setup_logging(quiet=args.quiet, verbose=args.verbose)
    if bool(args.scenes) == bool(args.dataset):
        raise InputError("give scene files or --dataset ROOT (one of them)")
    if args.sequence and not args.dataset:
        raise InputError("--sequence goes with --dataset (a scene renders sequence 00)")
    if args.dataset and args.cache:
        raise InputError("--cache goes with scene files (--dataset renders nothing)")
    if args.cameras and not args.dataset:
        raise InputError("--cameras goes with --dataset (a scene renders cameras 0 and 1)")
    thresholds = Thresholds(args.max_ate_m, args.max_drift_pct, args.max_scale_err_pct, args.max_lost,
                            args.min_inlier_pct)
    faults = fault(args.inject) if args.inject else None
    modes = tuple(dict.fromkeys(args.mode)) if args.mode else None  # a mode given twice runs once
    if args.dataset:
        from vo.run_command import parse_cameras

        modes = modes or ("stereo",)
        stereo = any(m != "mono_lidar" for m in modes)
        cameras = parse_cameras(args.cameras or "0,1", "stereo" if stereo else "mono_lidar")
        report = validate_dataset(
            args.dataset, sequences=args.sequence, modes=modes, config_path=args.config,
            assignments=args.assignments, thresholds=thresholds, faults=faults, align=args.align or "se3",
            quiet=args.quiet, cameras=cameras,
        )
    else:
        report = validate_scenes(
            args.scenes, modes=modes, config_path=args.config, assignments=args.assignments,
            thresholds=thresholds, cache_dir=args.cache, faults=faults, align=args.align, quiet=args.quiet,
        )
    print(report.table())
    line = report.summary_line() + (f" (fault injected: {args.inject})" if args.inject else "")
    print(line, flush=True)
    if not report.passed:  # exit 1; stderr names what failed (the table is on stdout)
        why = [f"{r.scene} {r.mode}: {r.error if r.error is not None else ', '.join(r.failures)}"
               for r in report.results if not r.passed]
        raise CheckFailed(f"{line}: " + "; ".join(why))
    return 0
