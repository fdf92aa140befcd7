"""The ``vo`` command line: parse, load, call, save. The work lives in the library modules.

Each subcommand module exposes ``add_arguments(parser)`` and ``run(args) -> int`` and is imported
only when its subcommand is named on the command line, so ``vo eval`` does not pay for OpenCV and vice
versa.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from vo import __version__
from vo.cliutil import OneLineErrorParser, run_main

# One OpenBLAS thread unless the user set it: the per-frame maths is small matrices, and on a busy
# 2-core machine OpenBLAS's second thread spin-waits for a core. Measured with `vo run` on the KITTI
# snippet under load: bundle adjustment 1100-1200 ms in total with the default, 135-225 ms with one
# thread; 13 vs 21-27 frames/s overall (docs/optimiser.md). numpy reads it when first imported,
# which for the command line is after this point (subcommand modules are imported lazily below).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

# subcommand -> (module, one-line help). Modules are imported lazily.
SUBCOMMANDS = {
    "run": ("vo.run_command", "run visual odometry on a sequence in the KITTI layout"),
    "eval": ("vo.eval.command", "evaluate an estimated trajectory against ground truth"),
    "validate": ("vo.validate_command", "render (cached), run, evaluate and fail past the thresholds"),
    "ablate": ("vo.ablate_command", "parameter sweeps over scenes, seeds, modes and repeats on Dask"),
}


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The full parser; only the subcommand named in ``argv`` (if any) has its module imported."""
    argv = sys.argv[1:] if argv is None else argv
    chosen = next((a for a in argv if a in SUBCOMMANDS), None)
    parser = OneLineErrorParser(prog="vo", description="Visual odometry and trajectory evaluation.")
    parser.add_argument("--version", action="version", version=f"vo {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (module, help_text) in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if name == chosen:
            mod = importlib.import_module(module)
            mod.add_arguments(p)
            p.set_defaults(_module=mod)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser(argv).parse_args(argv)
    return run_main("vo", lambda: args._module.run(args))


if __name__ == "__main__":
    sys.exit(main())
