"""The ``windcomp`` command: one console command with the contract's subcommands.

Each subcommand lives in the module that does the work and gives this file two functions:
``add_arguments(parser)`` and ``main(args) -> int``. Bad input ends with a one-line reason on
stderr and a non-zero exit, never a traceback.
"""
from __future__ import annotations

import argparse
import importlib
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


def build_parser(selected=None):
    """The argument parser; only the selected subcommand's module is imported (fast start-up)."""
    parser = argparse.ArgumentParser(prog="windcomp", description="Onboard wind computer for research aircraft.")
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
    argv = sys.argv[1:] if argv is None else list(argv)
    selected = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(selected if selected in SUBCOMMANDS else None)
    args = parser.parse_args(argv)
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
