"""The ``windcomp`` command: one console command with the contract's subcommands.

Each subcommand lives in the module that does the work and gives this file two functions:
``add_arguments(parser)`` and ``main(args) -> int``. Bad input ends with a one-line reason on
stderr and a non-zero exit, never a traceback.
"""
from __future__ import annotations

import argparse
import importlib
import math
import os
import sys

# subcommand -> (module, its add-arguments function, its main function, one-line help)
SUBCOMMANDS = {
    "simulate": ("wind_node.commands.simulate", "add_arguments", "main",
                 "simulate a flight: a recording (MCAP bag) plus its truth"),
    "process": ("wind_node.commands.process", "add_arguments", "main",
                "run the estimator over a recording and write the output topics"),
    "campaign": ("wind_node.commands.campaign", "add_arguments", "main",
                 "one command (process, diagnose, calibrate) over many recordings, in parallel"),
    "import": ("wind_node.commands.importer", "add_arguments", "main",
               "turn another recording format into a recording"),
    "calibrate": ("wind_node.calibration.cli", "add_arguments", "main_calibrate",
                  "in-flight calibration: fitted installation file and HTML report"),
    "diagnose": ("wind_node.diagnosis.cli", "add_arguments", "main",
                 "mismatch diagnosis: where a recording and a simulation disagree, and which installation effect explains it"),
    "run": ("wind_node.nodes.run", "add_run_arguments", "main_run",
            "the live node graph: serial drivers (or a replay, or the built-in simulated flight), wind node, display"),
    "record": ("wind_node.nodes.recorder", "add_record_arguments", "main_record",
               "record topics into a rosbag2 (MCAP) bag, raw, crash-safe to the last second"),
    "play": ("wind_node.nodes.player", "add_play_arguments", "main_play",
             "play a recording with its recorded timing and /clock"),
    "display": ("wind_node.display.node", "add_display_options", "main_display",
                "serve the cabin web display, IWG1 feed and Foxglove server"),
    "info": ("wind_node.bag.cli", "add_info_arguments", "main_info",
             "topics, counts, duration of a recording (ros2 bag info)"),
    "recover": ("wind_node.bag.recover", "add_recover_arguments", "main_recover",
                "make a recording cut off mid-write (power cut, kill) readable again"),
}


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


# numpy's floating-point warnings (NaN inputs are flagged, not errors): kept off stderr
_NUMPY_WARNINGS = (r"(invalid value|divide by zero|overflow|underflow) encountered",
                   r"Mean of empty slice", r"All-NaN (slice|axis) encountered",
                   r"Degrees of freedom <= 0")


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line usage error (``windcomp CMD: error: ...``, exit 2); ``--help``
    still shows the usage."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser(selected=None):
    """The argument parser; only the selected subcommand's module is imported (fast start-up)."""
    parser = _Parser(prog="windcomp", description="Onboard wind computer for research aircraft.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name, (module, add, run, text) in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=text, description=text)
        if name == selected:
            mod = importlib.import_module(module)
            getattr(mod, add)(p)
            p.set_defaults(_main=getattr(mod, run))
    return parser


def main(argv=None) -> int:
    """Run one subcommand; ``argv`` None: the process's command line (then a graph command ends
    the process as soon as it is done, see ``_exit_now``)."""
    rc = _main(sys.argv[1:] if argv is None else list(argv))
    if argv is None and "rclpy" in sys.modules:
        _exit_now(rc)
    return rc


def _exit_now(rc: int) -> None:
    """End the process now: the command has closed its bags and nodes; the DDS teardown of the
    interpreter's finalisation takes 2-3 s more, which would make SIGINT/SIGTERM take that long."""
    import logging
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


def _main(argv) -> int:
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
    except KeyboardInterrupt:
        print("windcomp: interrupted", file=sys.stderr)
        return 130
    except (CommandError, ValueError, OSError) as exc:
        if os.environ.get("WINDCOMP_DEBUG"):
            raise
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        print(f"windcomp {args.command}: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
