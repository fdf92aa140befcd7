"""The project's exception hierarchy, shared by ``synth`` and ``vo``.

Library code raises these; the command lines turn them into one-line messages and exit codes
(``InputError`` -> 2, ``CheckFailed`` -> 1). Messages name the file, the key or the frame.
"""


class SynthVOError(Exception):
    """Base class of every error this project raises on purpose."""


class InputError(SynthVOError):
    """Bad input: a malformed file, an unknown or ill-typed key, a missing frame. Exit code 2."""


class CheckFailed(SynthVOError):
    """A check or a threshold failed: ``synth check``, the thresholds of ``vo eval`` (``--max-ate-rmse-m``,
    ``--max-t-err-pct``) and of ``vo validate``; runs of ``vo ablate`` that failed. Exit code 1."""
