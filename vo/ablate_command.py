"""``vo ablate SPEC.yaml --out DIR [--scheduler ADDRESS] [--workers N]``: parse, call ``vo.ablate``.

Exit 0 when every run finished without an error, 1 when some failed (their errors are in runs.csv
and summary.md), 2 on a bad spec, 130 on Ctrl-C (every finished run is kept: run again to go on).
"""

from __future__ import annotations

import argparse
import logging
import sys

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("spec", metavar="SPEC.yaml", help="the ablation spec (docs/validate.md)")
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="results folder: runs.jsonl, runs.csv, summary.md, plots/ (resumable)")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="an existing Dask scheduler (tcp://HOST:PORT); default: a local cluster")
    parser.add_argument("--workers", type=int, metavar="N",
                        help="worker processes of the local cluster (default: the CPU count)")
    parser.add_argument("--cache", metavar="DIR",
                        help="render cache every worker can read and write (default: OUT/renders)")
    parser.add_argument("--force", action="store_true",
                        help="start afresh when --out holds the results of another spec")
    parser.add_argument("--quiet", action="store_true", help="no progress bar, warnings only")
    parser.add_argument("--verbose", action="store_true", help="debug logging")


def run(args: argparse.Namespace) -> int:
    from vo.ablate import load_spec, run_sweep
    from vo.cliutil import setup_logging
    from vo.errors import CheckFailed, InputError

    setup_logging(quiet=args.quiet, verbose=args.verbose)
    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers {args.workers}: must be at least 1")
    if args.scheduler and args.workers is not None:
        raise InputError("--workers sizes the local cluster; with --scheduler the cluster is the scheduler's")
    sweep = load_spec(args.spec)

    def dashboard(link: str) -> None:
        print(f"vo ablate: Dask dashboard at {link}", file=sys.stderr, flush=True)

    res = run_sweep(sweep, args.out, scheduler=args.scheduler, workers=args.workers, cache_dir=args.cache,
                    force=args.force, quiet=args.quiet, on_dashboard=dashboard)
    print(f"vo ablate: {res.total} runs: {res.skipped} already recorded, {res.ran} run now, "
          f"{res.failed} failed; results in {res.out_dir}/runs.csv, summary.md, plots/", flush=True)
    if res.failed:
        raise CheckFailed(f"{res.failed} run(s) failed; their errors are in {res.out_dir}/runs.csv")  # exit 1
    return 0
