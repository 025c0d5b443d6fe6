"""The ``windcomp`` subcommands: one module each, with ``add_arguments(parser)`` and
``main(args) -> int`` (wind_node/cli.py builds the parser from them and dispatches). A command
module holds the options and the exit status; the work is done below it (no command module
imports another). What several take is here."""

from __future__ import annotations

import argparse
import math


class CommandError(Exception):
    """A user-facing failure: the message is printed as one line and the exit status is 2."""


def positive_seconds(text: str) -> float:
    """argparse type: a finite number of seconds > 0 (``inf``, ``nan``, 0 and negatives are
    refused with a one-line usage error, exit 2)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number of seconds > 0, not {text}")
    return value


def check_output_file(path: str, option: str, *inputs: str) -> None:
    """Refuse, before any work, an output file that cannot be written as one or that would
    overwrite an input or another output of the same run (``inputs``: paths, None skipped):
    ValueError, one line."""
    import os

    if os.path.isdir(path):
        raise ValueError(f"{option} {path}: is a directory, not a file to write")
    for given in inputs:
        same = given and (
            os.path.abspath(path) == os.path.abspath(given)
            or (os.path.exists(path) and os.path.exists(given) and os.path.samefile(path, given))
        )
        if same:
            raise ValueError(f"{option} {path}: is also {given} of this run; write it to another file")
