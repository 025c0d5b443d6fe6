"""The ``windcomp`` command: one console command with the contract's subcommands.

Each subcommand is one module of wind_node.commands with two functions, ``add_arguments(parser)``
and ``main(args) -> int``; this file builds the parser from the table below and dispatches. Only
the chosen subcommand's module is imported (start-up time). Bad input ends with a one-line reason
on stderr and a non-zero exit, never a traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import io
import os
import sys
from collections.abc import Sequence

from wind_node.commands import CommandError

# subcommand -> (module in wind_node.commands, one-line help)
SUBCOMMANDS = {
    "simulate": ("simulate", "simulate a flight: a recording (MCAP bag) plus its truth"),
    "process": ("process", "run the estimator over a recording and write the output topics"),
    "campaign": ("campaign", "one command (process, diagnose, calibrate) over many recordings, in parallel"),
    "import": ("importer", "turn another recording format into a recording"),
    "calibrate": ("calibrate", "in-flight calibration: fitted installation file and HTML report"),
    "diagnose": (
        "diagnose",
        "mismatch diagnosis: where a recording and a simulation disagree, and which "
        "installation effect explains it",
    ),
    "run": (
        "run",
        "the live node graph: serial drivers (or a replay, or the built-in simulated flight), "
        "wind node, display",
    ),
    "record": ("record", "record topics into a rosbag2 (MCAP) bag, raw, crash-safe to the last second"),
    "play": ("play", "play a recording with its recorded timing and /clock"),
    "display": ("display", "serve the cabin web display, IWG1 feed and Foxglove server"),
    "info": ("info", "topics, counts, duration of a recording (ros2 bag info)"),
    "recover": ("recover", "make a recording cut off mid-write (power cut, kill) readable again"),
}


# numpy's floating-point warnings (NaN inputs are flagged, not errors): kept off stderr
_NUMPY_WARNINGS = (
    r"(invalid value|divide by zero|overflow|underflow) encountered",
    r"Mean of empty slice",
    r"All-NaN (slice|axis) encountered",
    r"Degrees of freedom <= 0",
)


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line usage error (``windcomp CMD: error: ...``, exit 2); ``--help``
    still shows the usage."""

    def error(self, message: str):  # -> NoReturn
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser(selected: str | None = None) -> argparse.ArgumentParser:
    """The argument parser; only the selected subcommand's module is imported (fast start-up)."""
    parser = _Parser(prog="windcomp", description="Onboard wind computer for research aircraft.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name, (module, text) in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=text, description=text)
        if name == selected:
            mod = importlib.import_module(f"wind_node.commands.{module}")
            mod.add_arguments(p)
            p.set_defaults(_main=mod.main)
    return parser


def run_captured(argv: Sequence[str]) -> tuple[int, str]:
    """Run one subcommand in this process with its stdout and stderr captured: (exit status,
    what it printed); a usage error raises SystemExit (campaign workers run diagnose and calibrate
    so)."""
    argv = list(argv)
    parser = build_parser(argv[0])
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(buf):
        args = parser.parse_args(argv)
        status = int(args._main(args) or 0)
    return status, buf.getvalue()


def main(argv: Sequence[str] | None = None) -> int:
    """Run one subcommand; ``argv`` None: the process's command line (then a graph command, or
    one that loaded the compiled estimator, ends the process as soon as it is done, see
    ``_exit_now``)."""
    rc = _main(sys.argv[1:] if argv is None else list(argv))
    if argv is None and ("rclpy" in sys.modules or "numba" in sys.modules):
        _exit_now(rc)
    return rc


def _exit_now(rc: int) -> None:
    """End the process now: the command has closed its bags, files and nodes; the DDS teardown of
    the interpreter's finalisation takes 2-3 s more, which would make SIGINT/SIGTERM take that
    long, and numba's and LLVM's 0.3-0.7 s (a third of a second of every diagnosis)."""
    import logging

    # os._exit skips multiprocessing's clean-up, which ends the daemonic children (forked
    # helpers, analysis.children); after a signal one may still be at work, and would live on
    mp = sys.modules.get("multiprocessing")
    if mp is not None:
        for child in mp.active_children():
            if child.daemon:
                child.kill()
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(rc)


def _quiet_numpy() -> None:
    import warnings

    for pattern in _NUMPY_WARNINGS:
        warnings.filterwarnings("ignore", message=pattern, category=RuntimeWarning)


def _main(argv: list[str]) -> int:
    selected = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(selected if selected in SUBCOMMANDS else None)
    args = parser.parse_args(argv)
    if not os.environ.get("WINDCOMP_DEBUG"):
        _quiet_numpy()
    try:
        return int(args._main(args) or 0)
    except BrokenPipeError:  # output piped into head & co.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except KeyboardInterrupt as exc:  # SIGINT, or a command's SIGTERM (exit_status 143)
        status = getattr(exc, "exit_status", 130)
        print(f"windcomp: {'terminated' if status == 143 else 'interrupted'}", file=sys.stderr)
        return status
    except (CommandError, ValueError, OSError) as exc:
        if os.environ.get("WINDCOMP_DEBUG"):
            raise
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        print(f"windcomp {args.command}: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
