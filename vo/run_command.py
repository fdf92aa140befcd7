"""``vo run ROOT --mode {stereo,mono_lidar,descriptor} --out OUT [--sequence SS] [--config FILE] [--set]
[--force] [--max-lost-fraction F]``.

Parses, loads, calls ``vo.pipeline.run_sequence``, saves OUT/SS.txt, OUT/SS_tum.txt, OUT/SS_stats.json
(docs/formats.md). A non-empty OUT is refused unless ``--force``; the three files are written as one
set (``write_output_set``), so a failure leaves the folder as it was. Every frame gets a pose, but the
run exits 1 when more than ``--max-lost-fraction`` of the frames are lost.
"""

from __future__ import annotations

import argparse
import logging
import os
from pathlib import Path

log = logging.getLogger(__name__)

MAX_LOST_FRACTION = 0.5
"""Default of ``--max-lost-fraction``: a run that lost more than half of its frames exits 1."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.epilog = (
        "Exit codes: 0 ok; 1 more than --max-lost-fraction of the frames lost (every pose still written); "
        "2 bad input. A corrupt or truncated image is a lost frame flagged unreadable, not an error. "
        "The output files and SS_stats.json keys: docs/formats.md."
    )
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
    parser.add_argument(
        "--out", required=True, metavar="OUT", help="output folder: SS.txt, SS_tum.txt, SS_stats.json "
        "(docs/formats.md); refused when it is not empty, unless --force"
    )
    parser.add_argument(
        "--force", action="store_true", help="write into a non-empty OUT, replacing the sequence's outputs"
    )
    parser.add_argument(
        "--cameras",
        default="0,1",
        metavar="L,R",
        help="the KITTI cameras to run on, left,right (default 0,1: image_0/, image_1/; 2,3: the colour "
        "pair image_2/, image_3/ with P2, P3); mono_lidar uses the left one. The trajectory is camera "
        "0's either way, moved from camera L by the calibration",
    )
    parser.add_argument(
        "--max-lost-fraction",
        type=float,
        default=MAX_LOST_FRACTION,
        metavar="F",
        help="exit 1 when more than this fraction of the frames is lost, unreadable images included "
        f"(0..1, default {MAX_LOST_FRACTION:g}); every pose is written either way",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar, warnings only")
    parser.add_argument("--verbose", action="store_true", help="debug logging")


def check_output_folder(out: str | os.PathLike, force: bool) -> Path:
    """``InputError`` unless ``out`` is absent, an empty folder, or (with ``force``) any folder, and
    a folder can be made in it or in its nearest existing parent."""
    import tempfile

    from vo.errors import InputError

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: --out exists and is not a folder")
    if out.is_dir() and not force and any(out.iterdir()):
        raise InputError(f"{out}: output folder is not empty; use --force to overwrite")
    # Where OUT is (or will be) made must take a folder: found now, not after the whole run.
    base = out
    while not base.exists() and base != base.parent:
        base = base.parent
    if not base.is_dir():
        raise InputError(f"{out}: --out cannot be created: {base} is not a folder")
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".vo-run.probe.", dir=base))
    except OSError as e:
        raise InputError(f"{out}: --out cannot be written: {base}: {e.strerror or e}") from None
    return out


def write_output_set(result, out: str | os.PathLike, sequence: str) -> dict[str, Path]:
    """Write OUT/SS.txt, OUT/SS_tum.txt and OUT/SS_stats.json as one set.

    The files are written into a temporary folder inside OUT (``vo.pipeline.write_outputs``) and
    moved into place only when all three are complete: a failure leaves OUT as it was (no new file,
    and the previous outputs, under ``--force``, intact). ``InputError`` when OUT cannot be written.
    """
    import shutil
    import tempfile

    from vo.errors import InputError
    from vo.pipeline import write_outputs

    out = Path(out)
    created = not out.exists()
    staging = None
    try:
        out.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f".{sequence}.vo-run.", dir=out))
        staged = write_outputs(result, staging, sequence)
        paths = {key: out / p.name for key, p in staged.items()}
        for key in ("tum", "stats", "kitti"):  # the pose file, which `vo eval` reads, last
            os.replace(staged[key], paths[key])
    except OSError as e:
        raise InputError(f"{out}: cannot write the outputs: {e.strerror or e}") from None
    finally:
        if staging is not None:
            shutil.rmtree(staging, ignore_errors=True)
        if created and out.is_dir() and not any(out.iterdir()):
            out.rmdir()
    return paths


def _pair_hint(dataset, result) -> str | None:
    """``vo.frontend.stereo.stereo_pair_hint`` on the first readable lost frame of a run that lost
    too many, or None."""
    from vo.errors import InputError
    from vo.frontend.stereo import stereo_pair_hint

    for f in result.frames:
        if f.lost and not f.unreadable:
            try:
                frame = dataset.load(f.index)
                return stereo_pair_hint(frame.left, frame.right, dataset.camera)
            except InputError:
                continue
    return None


def parse_cameras(text: str, mode: str) -> tuple[int, ...]:
    """``--cameras L,R`` as (L, R) (mono_lidar: (L,), R optional): two different KITTI cameras 0..3."""
    from vo.errors import InputError

    parts = [p.strip() for p in str(text).split(",")]
    if not all(p in ("0", "1", "2", "3") for p in parts) or len(parts) not in (1, 2):
        raise InputError(f"--cameras {text}: expected L,R with KITTI cameras 0..3, such as 0,1 or 2,3")
    cams = tuple(int(p) for p in parts)
    if len(cams) == 2 and cams[0] == cams[1]:
        raise InputError(f"--cameras {text}: the left and right cameras must differ")
    if mode == "mono_lidar":
        return cams[:1]
    if len(cams) == 1:
        raise InputError(f"--cameras {text}: --mode {mode} needs a left and a right camera, such as 2,3")
    return cams


def run(args: argparse.Namespace) -> int:
    import dataclasses

    from vo.cliutil import setup_logging
    from vo.config import load_config
    from vo.dataset import open_sequence, trajectory_in_camera_0
    from vo.errors import CheckFailed, InputError
    from vo.pipeline import run_sequence

    setup_logging(quiet=args.quiet, verbose=args.verbose)
    if not 0.0 <= args.max_lost_fraction <= 1.0:
        raise InputError(f"--max-lost-fraction {args.max_lost_fraction:g}: expected a fraction in 0..1")
    cameras = parse_cameras(args.cameras, args.mode)
    config = load_config(args.config, args.assignments)
    if args.mode == "mono_lidar":
        from vo.dataset import open_mono_lidar
        from vo.estimators.mono_lidar import run_mono_lidar

        dataset = open_mono_lidar(args.root, args.sequence, camera=cameras[0])
        out = check_output_folder(args.out, args.force)
        result = run_mono_lidar(dataset, config, quiet=args.quiet)
    else:
        dataset = open_sequence(args.root, args.sequence, cameras=cameras)
        out = check_output_folder(args.out, args.force)
        result = run_sequence(dataset, config, args.mode, quiet=args.quiet)
    # camera L's trajectory as camera 0's (the contract's, KITTI's ground truth's)
    result = dataclasses.replace(result, T_c0_ci=trajectory_in_camera_0(dataset, result.T_c0_ci))
    paths = write_output_set(result, out, args.sequence)
    totals = result.stats_dict()["totals"]
    n, lost, unreadable = totals["frames"], totals["lost_frames"], totals["unreadable_frames"]
    if lost > args.max_lost_fraction * n:
        hint = _pair_hint(dataset, result) if args.mode != "mono_lidar" else None
        raise CheckFailed(
            f"{lost} of {n} frames lost ({100.0 * lost / n:.0f} % > --max-lost-fraction "
            f"{args.max_lost_fraction:g}), {unreadable} unreadable images; every pose written to {out}"
            + (f"; {hint}" if hint else "")
        )
    log.info(
        "%d frames, %d lost, %d unreadable images, %d keyframes, %.1f frames/s; wrote %s",
        n, lost, unreadable, totals["keyframes"], totals["frames_per_s"] or 0.0,
        ", ".join(str(p) for p in paths.values()),
    )
    return 0
