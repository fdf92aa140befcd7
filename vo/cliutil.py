"""Helpers shared by the ``synth`` and ``vo`` command lines: exit codes, logging, progress bars."""

from __future__ import annotations

import argparse
import logging
import os
import sys
from collections.abc import Callable, Iterable

from vo.errors import CheckFailed, InputError

EXIT_OK = 0
EXIT_CHECK_FAILED = 1
EXIT_BAD_INPUT = 2


def run_main(prog: str, fn: Callable[[], int]) -> int:
    """Run a command body and map the project's exceptions to one-line messages and exit codes."""
    try:
        return int(fn() or 0)
    except InputError as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except CheckFailed as e:
        print(f"{prog}: check failed: {e}", file=sys.stderr)
        return EXIT_CHECK_FAILED
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # stdout closed early (`vo eval ... | head`): stop quietly, as a shell tool does on SIGPIPE.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141


def setup_logging(quiet: bool = False, verbose: bool = False) -> None:
    level = logging.WARNING if quiet else (logging.DEBUG if verbose else logging.INFO)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)


def progress(iterable: Iterable, *, total: int | None = None, desc: str = "", quiet: bool = False):
    """A tqdm progress bar on stderr, off when ``quiet`` or when stderr is not a terminal."""
    from tqdm import tqdm

    disable = quiet or not sys.stderr.isatty()
    return tqdm(iterable, total=total, desc=desc, disable=disable, leave=False, file=sys.stderr)


class OneLineErrorParser(argparse.ArgumentParser):
    """argparse with one-line errors (exit 2), like every other bad input: no usage block (``--help``
    shows it). Sub-commands' parsers are of the same class."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}\n")
