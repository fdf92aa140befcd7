"""The ``vo`` command line: parse, load, call, save. The work lives in the library modules.

Each subcommand module exposes ``add_arguments(parser)`` and ``run(args) -> int`` and is imported
only when its subcommand runs, so ``vo eval --help`` does not pay for OpenCV and vice versa.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from vo import __version__
from vo.cliutil import run_main

# subcommand -> (module, one-line help). Modules are imported lazily.
SUBCOMMANDS = {
    "run": ("vo.run_command", "run visual odometry on a sequence in the KITTI layout"),
    "eval": ("vo.eval.command", "evaluate an estimated trajectory against ground truth"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="vo", description="Visual odometry and trajectory evaluation.")
    parser.add_argument("--version", action="version", version=f"vo {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (module, help_text) in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        mod = importlib.import_module(module)
        mod.add_arguments(p)
        p.set_defaults(_module=mod)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    return run_main("vo", lambda: args._module.run(args))


if __name__ == "__main__":
    sys.exit(main())
