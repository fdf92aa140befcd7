"""``vo eval``: parse, load, evaluate, print a table, write ``--json`` / ``--plot``; or ``--runs``.

Exit codes: 0 ok, 2 bad input (one line naming the file and line, or an option that does not apply),
1 when a ``--max-*`` threshold is exceeded (with ``--runs``: by any run). The files and JSON keys are
described in docs/formats.md.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
from pathlib import Path

from vo.eval.associate import T_MAX_DIFF_S

log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.epilog = (
        "Exit codes: 0 ok, 1 a --max-* threshold exceeded, 2 bad input. The pose formats, the JSON keys "
        "and their units: docs/formats.md."
    )
    p.add_argument("--gt", required=True, metavar="GT", help="ground-truth pose file")
    p.add_argument("--est", metavar="EST", help="estimated pose file")
    p.add_argument(
        "--format",
        choices=("kitti", "tum", "euroc"),
        help="kitti: 12 numbers a line, no stamps; tum: 't tx ty tz qx qy qz qw'; euroc: GT is an "
        "EuRoC CSV and EST a TUM file (as evo_ape euroc). Default: from the GT file",
    )
    p.add_argument(
        "--gt-sensor",
        metavar="SENSOR.yaml",
        help="an EuRoC sensor.yaml (cam0/sensor.yaml): its T_BS moves the ground truth from the body to "
        "that sensor (T_W_B T_BS), to evaluate a camera's estimate against EuRoC's body ground truth",
    )
    p.add_argument(
        "--align",
        choices=("none", "se3", "sim3"),
        help="se3 = evo_ape -a, sim3 = evo_ape -as (scale corrected), none (default: se3, or none with "
        "--align-origin)",
    )
    p.add_argument(
        "--align-origin",
        action="store_true",
        help="make the first poses equal instead (evo_ape --align_origin; not with --align se3/sim3)",
    )
    p.add_argument(
        "--align-frames", type=int, metavar="N", help="fit the alignment on the first N poses only"
    )
    p.add_argument(
        "--t-max-diff",
        type=float,
        metavar="S",
        help=f"largest stamp difference for association, seconds (default {T_MAX_DIFF_S}, as evo; "
        "tum and euroc only)",
    )
    p.add_argument(
        "--t-offset", type=float, metavar="S", help="seconds added to the estimate's stamps (tum, euroc)"
    )
    p.add_argument(
        "--keep-duplicate-stamps",
        action="store_true",
        help="accept equal consecutive stamps, as evo does (some public files have them): the default, "
        "with a warning naming the first",
    )
    p.add_argument(
        "--refuse-duplicate-stamps",
        action="store_true",
        help="fail on equal consecutive stamps (exit 2, naming the line) instead of keeping them",
    )
    p.add_argument(
        "--rpe-delta", type=float, metavar="D", help="RPE pair spacing (default 1; not with --runs)"
    )
    p.add_argument(
        "--rpe-unit", choices=("f", "m"), help="RPE delta unit: f frames (default), m metres of path"
    )
    p.add_argument(
        "--json", metavar="FILE", help="write every metric as JSON (keys and units: docs/formats.md)"
    )
    p.add_argument(
        "--plot",
        metavar="FILE.png",
        help="top view, error along the path, segment drift; with --runs a box plot of each method's ATE",
    )
    p.add_argument(
        "--max-ate-rmse-m",
        type=float,
        metavar="X",
        help="exit 1 when the ATE RMSE exceeds X metres (with --runs: any run's)",
    )
    p.add_argument(
        "--max-t-err-pct",
        type=float,
        metavar="X",
        help="exit 1 when the KITTI (or, on short paths, the rel mean) t_err exceeds X percent",
    )
    p.add_argument(
        "--runs",
        nargs="+",
        metavar="DIR",
        help="multi-run table instead of --est: each DIR is one method whose runs are its "
        "subfolders holding SS.txt (vo run --out; SS_tum.txt for TUM or EuRoC ground truth); mean "
        "and stddev over runs; --max-* apply to each run",
    )
    p.add_argument("--sequence", metavar="SS", help="sequence of the --runs folders (default 00)")
    p.add_argument("--quiet", action="store_true", help="no table on stdout, warnings only")
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")


def _fmt(x) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:.6g}"


def format_table(d: dict) -> str:
    """The short human summary of an evaluation dictionary (``Evaluation.as_dict()``)."""
    a = d["align"]
    lines = [
        f"poses {d['n_poses']}  path {d['length_m']:.3f} m  align {a['type']} (scale {a['scale']:.6g})",
        f"{'metric':<22}" + "".join(f"{k:>12}" for k in ("rmse", "mean", "median", "std", "min", "max")),
    ]
    rpe = d["rpe"]
    delta = f"{rpe['delta_frames']} f" if "delta_frames" in rpe else f"{rpe['delta_m']:g} m"
    keys = ("rmse", "mean", "median", "std", "min", "max")
    for name, s in (
        ("ATE (m)", d["ate"]),
        ("ATE rot (deg)", d["ate_rot_deg"]),
        (f"RPE trans (m) d={delta}", rpe["trans"]),
        (f"RPE rot (deg) d={delta}", rpe["rot_deg"]),
    ):
        lines.append(f"{name:<22}" + "".join(f"{_fmt(s[key]):>12}" for key in keys))
    k = d["kitti"]
    lines.append(
        f"KITTI 100..800 m: t_err {_fmt(k['t_err_pct'])} %  r_err {_fmt(k['r_err_deg_per_100m'])} deg/100m"
        f"  ({k['segments']} segments)"
    )
    r = d["rel"]
    lines.append(
        "rel 10..50 %: t_err "
        + " ".join(_fmt(v) for v in r["t_err_pct"])
        + f" %  (mean {_fmt(r['mean']['t_err_pct'])} %,"
        + f" r_err mean {_fmt(r['mean']['r_err_deg_per_m'])} deg/m)"
    )
    return "\n".join(lines)


def _json_text(d: dict) -> str:
    def clean(x):
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        if isinstance(x, float) and not math.isfinite(x):
            return None
        return x

    return json.dumps(clean(d), indent=2, allow_nan=False) + "\n"


def threshold_failures(d: dict, args) -> list[str]:
    """What in the evaluation dictionary ``d`` is past ``--max-ate-rmse-m`` / ``--max-t-err-pct``."""
    failed = []
    if args.max_ate_rmse_m is not None and d["ate"]["rmse"] > args.max_ate_rmse_m:
        failed.append(f"ATE RMSE {d['ate']['rmse']:.6g} m > {args.max_ate_rmse_m:g} m")
    if args.max_t_err_pct is not None:
        t = d["kitti"]["t_err_pct"]
        which = "KITTI t_err"
        if t is None:
            t, which = d["rel"]["mean"]["t_err_pct"], "rel mean t_err"
        if t is None or t > args.max_t_err_pct:
            failed.append(f"{which} {_fmt(t)} % > {args.max_t_err_pct:g} %")
    return failed


def _check_options(args, fmt: str) -> dict:
    """Refuse what does not apply (exit 2); the association options for ``load_pair``."""
    from vo.errors import InputError

    # (the duplicate-stamp options only permit or refuse; on stampless KITTI files there is nothing to)
    if args.keep_duplicate_stamps and args.refuse_duplicate_stamps:
        raise InputError("--keep-duplicate-stamps with --refuse-duplicate-stamps: give one of them")
    stamps = {"--t-max-diff": args.t_max_diff, "--t-offset": args.t_offset}
    given = [k for k, v in stamps.items() if v is not None]
    if fmt == "kitti" and given:
        raise InputError(
            f"{' and '.join(given)}: KITTI pose files have no stamps (give --format tum or euroc)"
        )
    if args.runs:
        rpe_given = (("--rpe-delta", args.rpe_delta), ("--rpe-unit", args.rpe_unit))
        rpe = [k for k, v in rpe_given if v is not None]
        if rpe:
            raise InputError(f"{' and '.join(rpe)} with --runs: the multi-run table has no RPE")
    from vo.eval.io import read_sensor_T_BS

    return {
        "t_max_diff_s": T_MAX_DIFF_S if args.t_max_diff is None else args.t_max_diff,
        "t_offset_s": args.t_offset or 0.0,
        "keep_duplicate_stamps": not args.refuse_duplicate_stamps,
        "gt_T_BS": None if args.gt_sensor is None else read_sensor_T_BS(args.gt_sensor),
    }


def _run_multi(args, align_kind: str) -> int:
    """``--runs DIR...``: the table (naming the alignment), ``--json``, ``--plot``, thresholds per run."""
    from vo.errors import CheckFailed, InputError
    from vo.eval.evaluate import detect_format
    from vo.eval.io import write_text_atomic
    from vo.eval.runs import align_label, format_runs_table, summarise_runs

    if args.est:
        raise InputError("--runs and --est: give one of them")
    fmt = args.format or detect_format(args.gt)
    options = _check_options(args, fmt)
    sequence = args.sequence or "00"
    rows = summarise_runs(
        args.runs, args.gt, sequence=sequence, fmt=fmt, align_kind=align_kind,
        align_frames=args.align_frames, **options,
    )
    label = align_label(align_kind, args.align_frames)
    if not args.quiet:
        print(format_runs_table(rows, label))
        sys.stdout.flush()
    if args.json:
        doc = {"align": {"type": align_kind, "frames": args.align_frames}, "format": fmt,
               "sequence": sequence, "runs": [r.as_dict() for r in rows]}
        write_text_atomic(args.json, _json_text(doc))
    if args.plot:
        from vo.eval.plots import plot_runs

        plot_runs(rows, args.plot, title=f"sequence {sequence} vs {args.gt}, {label}")
    failed = [
        (f"{row.method}/{name}", why)
        for row in rows
        for name, d in zip(row.runs, row.metrics, strict=True)
        for why in threshold_failures(d, args)
    ]
    if failed:
        n_runs = sum(len(row.runs) for row in rows)
        n_bad = len({run for run, _ in failed})
        raise CheckFailed(
            f"{n_bad} of {n_runs} runs past the thresholds: "
            + "; ".join(f"{run}: {why}" for run, why in failed)
        )
    return 0


def run(args: argparse.Namespace) -> int:
    from vo.cliutil import setup_logging
    from vo.errors import CheckFailed, InputError
    from vo.eval.evaluate import detect_format, evaluate, load_pair
    from vo.eval.io import write_text_atomic

    setup_logging(quiet=args.quiet, verbose=args.verbose)
    for opt in ("json", "plot"):
        out = getattr(args, opt)
        if out is not None and not Path(out).resolve().parent.is_dir():
            raise InputError(f"--{opt} {out}: the folder {Path(out).parent} does not exist")
        if out is not None and Path(out).is_dir():
            raise InputError(f"--{opt} {out}: is a folder, expected a file path")
    if args.plot is not None:
        from vo.eval.plots import check_plot_path

        check_plot_path(args.plot)
    if args.align_origin and args.align not in (None, "none"):
        raise InputError(f"--align-origin with --align {args.align}: use one of them (as in evo)")
    align_kind = "origin" if args.align_origin else (args.align or "se3")
    if args.runs:
        return _run_multi(args, align_kind)
    if not args.est:
        raise InputError("--est: required (or --runs DIR...)")
    if args.sequence is not None:
        raise InputError("--sequence: only with --runs (the sequence of the run folders)")
    fmt = args.format or detect_format(args.gt)
    pair = load_pair(args.gt, args.est, fmt, **_check_options(args, fmt))
    result = evaluate(
        pair.T_ref,
        pair.T_est,
        align_kind,
        align_frames=args.align_frames,
        rpe_delta=1 if args.rpe_delta is None else args.rpe_delta,
        rpe_delta_unit=args.rpe_unit or "f",
    )
    from vo.eval.align import line_warning

    warning = line_warning(pair.T_ref, align_kind)
    if warning:
        logging.getLogger("vo.eval").warning(warning)
    d = result.as_dict()
    d["format"] = pair.fmt
    d["n_gt_read"], d["n_est_read"] = pair.n_ref_read, pair.n_est_read
    if not args.quiet:
        print(format_table(d))
        sys.stdout.flush()
    if args.json:
        write_text_atomic(args.json, _json_text(d))
    if args.plot:
        from vo.eval.plots import plot_evaluation

        view = "extent" if fmt == "euroc" else "camera0"  # EuRoC's world is not a camera's (z up)
        plot_evaluation(result, args.plot, title=f"{args.est} vs {args.gt}", top_view=view)
    failed = threshold_failures(d, args)
    if failed:
        raise CheckFailed("; ".join(failed))
    return 0
