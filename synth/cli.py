"""The ``synth`` command line: parse, load, call. The work lives in synth.writer and synth.check.

    synth render SCENE.yaml --out ROOT [--sequence SS] [--frames N] [--seed S] [--set KEY=VALUE ...]
                 [--workers N] [--resume] [--force] [--quiet] [--format {kitti,euroc,tum_rgbd} ...]
    synth check ROOT [--sequence SS] [--json FILE|-] [--quiet]
    synth export ROOT --format {euroc,tum_rgbd} --out DIR [--sequence SS] [--no-imu] [--force]

Exit codes: 0 success, 1 a check failed, 2 bad input (one line naming the file, key or frame).
"""

from __future__ import annotations

import argparse
import logging
import sys

from vo import __version__
from vo.cliutil import OneLineErrorParser, run_main, setup_logging

EXPORT_FORMATS = ("euroc", "tum_rgbd")
"""Layouts ``synth export`` writes (synth.export.FORMATS, without importing it)."""


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineErrorParser(
        prog="synth", description="Render synthetic stereo/depth/LIDAR sequences with exact ground truth."
    )
    parser.add_argument("--version", action="version", version=f"synth {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    r = sub.add_parser("render", help="render a scene into the KITTI layout",
                       description="Render a scene file into ROOT/sequences/SS (KITTI odometry layout).")
    r.add_argument("scene", metavar="SCENE.yaml", help="scene description (see scenes/README.md)")
    r.add_argument("--out", required=True, metavar="ROOT", help="dataset root to write into")
    r.add_argument("--sequence", default="00", metavar="SS", help="two-digit sequence name (default 00)")
    r.add_argument("--frames", type=_positive_int, metavar="N", help="number of frames (overrides the scene)")
    r.add_argument("--seed", type=_int, metavar="S", help="random seed (overrides the scene)")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="overrides",
                   help="override a scene key, e.g. --set rig.resolution_px=[320,96] (repeatable)")
    r.add_argument("--workers", type=_positive_int, default=1, metavar="N",
                   help="render frame ranges in N processes (same bytes as 1)")
    r.add_argument("--resume", action="store_true", help="continue an interrupted render of the same scene")
    r.add_argument("--force", action="store_true", help="overwrite an existing sequence")
    r.add_argument("--quiet", action="store_true", help="no progress bar, warnings only")
    r.add_argument("--format", action="append", choices=("kitti",) + EXPORT_FORMATS, dest="formats",
                   help="also export the sequence to ROOT/FORMAT/SS (euroc, tum_rgbd; repeatable); the KITTI "
                        "layout is always written")
    r.set_defaults(_run=run_render)

    c = sub.add_parser("check", help="manifest and geometric self-check of a dataset",
                       description="Check every file against manifest.json, then that poses, depth, "
                                   "calibration and scans explain the images (exit 1 when they do not). One "
                                   "line per check: what it compared, the threshold and the margin.")
    c.add_argument("root", metavar="ROOT", help="dataset root (holds sequences/ and poses/)")
    c.add_argument("--sequence", default="00", metavar="SS", help="two-digit sequence name (default 00)")
    c.add_argument("--json", metavar="FILE", dest="json_path",
                   help="also write every check's raw figures and thresholds as JSON to FILE ('-': stdout)")
    c.add_argument("--quiet", action="store_true", help="print nothing when every check passes")
    c.set_defaults(_run=run_check)

    e = sub.add_parser("export", help="export a sequence to the EuRoC (ASL) or TUM RGB-D layout",
                       description="Export ROOT/sequences/SS to the EuRoC (ASL) layout, with an exact IMU "
                                   "from the trajectory, or to the TUM RGB-D layout (see docs/export.md).")
    e.add_argument("root", metavar="ROOT", help="dataset root (holds sequences/ and poses/)")
    e.add_argument("--format", required=True, choices=EXPORT_FORMATS, help="layout to write")
    e.add_argument("--out", required=True, metavar="DIR", help="folder to create")
    e.add_argument("--sequence", default="00", metavar="SS", help="two-digit sequence name (default 00)")
    e.add_argument("--no-imu", action="store_true",
                   help="euroc: no imu0 (needed for a ROOT without scene.yaml, such as real KITTI)")
    e.add_argument("--force", action="store_true", help="replace an existing DIR")
    e.add_argument("--quiet", action="store_true", help="no progress bar, warnings only")
    e.set_defaults(_run=run_export)
    return parser


def run_render(args) -> int:
    from synth.scene import load_scene
    from synth.writer import render_sequence
    from vo.errors import InputError
    from vo.kitti_format import check_sequence_name

    check_sequence_name(args.sequence)
    if args.resume and args.force:
        raise InputError("--resume and --force exclude each other")
    scene = load_scene(args.scene, args.overrides, frames=args.frames, seed=args.seed)
    exports = render_export_dirs(args.out, args.sequence, args.formats)
    for out in exports.values():  # before rendering, like an existing sequence
        if out.exists() and not (args.force or args.resume):
            raise InputError(f"{out}: export exists; use --force to overwrite it")
    render_sequence(scene, args.out, args.sequence, workers=args.workers, resume=args.resume,
                    force=args.force, quiet=args.quiet)
    if exports:
        from synth.export import export_sequence

        for fmt, out in exports.items():
            export_sequence(args.out, fmt, out, args.sequence, force=True, quiet=args.quiet)
    return 0


def render_export_dirs(root, sequence: str, formats) -> dict:
    """``synth render --format F``: the export folder ``ROOT/F/SS`` of each non-KITTI format."""
    from pathlib import Path

    return {f: Path(root) / f / sequence for f in dict.fromkeys(formats or ()) if f != "kitti"}


def run_export(args) -> int:
    from synth.export import export_sequence

    export_sequence(args.root, args.format, args.out, args.sequence, imu=not args.no_imu, force=args.force,
                    quiet=args.quiet)
    return 0


def run_check(args) -> int:
    import json

    from synth.check import check_sequence, format_results, raise_if_failed, results_json
    from vo.errors import InputError
    from vo.eval.io import write_text_atomic
    from vo.kitti_format import check_sequence_name

    check_sequence_name(args.sequence)
    results = check_sequence(args.root, args.sequence, quiet=args.quiet)
    to_stdout = args.json_path == "-"
    if (not args.quiet or any(r.failed for r in results)) and not to_stdout:
        print(format_results(results))
    if args.json_path is not None:
        text = json.dumps(results_json(args.root, args.sequence, results), indent=1) + "\n"
        if to_stdout:
            sys.stdout.write(text)
        else:
            try:
                write_text_atomic(args.json_path, text)
            except OSError as e:
                raise InputError(f"--json {args.json_path}: cannot write: {e.strerror or e}") from None
    raise_if_failed(args.root, args.sequence, results)
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser()
    if not argv:  # no command: the usage, as any other incomplete command line (exit 2)
        parser.print_help(sys.stderr)
        return 2
    args = parser.parse_args(argv)
    setup_logging(quiet=getattr(args, "quiet", False))
    logging.getLogger("OpenGL").setLevel(logging.WARNING)  # PyOpenGL's INFO about its accelerate module
    return run_main("synth", lambda: args._run(args))


if __name__ == "__main__":
    sys.exit(main())
