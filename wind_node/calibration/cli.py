"""``windcomp calibrate IN_BAG --config CFG --out FITTED_CFG``: the in-flight calibration.

Reads the recording, detects the manoeuvres (or takes ``--intervals``), runs the DLR, UND and
Aventech fits, the quality checks and the error propagation, writes the fitted installation file
(the method of ``--method``; other sections of CFG are kept) and an HTML report with figures.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

from .common import CalibrationError, Stopwatch


def add_arguments(parser: argparse.ArgumentParser):
    parser.add_argument("bag", metavar="IN_BAG", help="recording (rosbag2 MCAP directory or .mcap file)")
    parser.add_argument("--config", required=True, help="installation file to start from (ROS 2 parameters YAML)")
    parser.add_argument("--out", required=True, help="fitted installation file to write")
    parser.add_argument("--method", choices=("dlr", "und", "aventech"), default="dlr",
                        help="which calibration goes into --out (default dlr; all three are reported)")
    parser.add_argument("--report", default=None,
                        help="report directory (index.html + PNGs; default: OUT without extension + _report)")
    parser.add_argument("--no-report", action="store_true", help="write no report")
    parser.add_argument("--intervals", default=None,
                        help="JSON/YAML list of {label, t_start, t_end} (s, probe time) instead of detection")
    parser.add_argument("--ground-pressure", type=float, default=None,
                        help="tower fly-by reference: ground pressure, Pa")
    parser.add_argument("--ground-altitude", type=float, default=None,
                        help="height of the ground pressure reference, m (same datum as /ins/fix altitude)")
    parser.add_argument("--ground-temperature", type=float, default=None,
                        help="air temperature at the ground reference, K (optional)")
    parser.add_argument("--methods", default="dlr,und,aventech",
                        help="comma-separated methods to run and report (default all)")
    parser.add_argument("--quiet", action="store_true", help="no progress messages")


def _progress(quiet):
    t0 = time.perf_counter()

    def say(msg):
        if not quiet:
            print(f"[{time.perf_counter() - t0:6.1f} s] {msg}", file=sys.stderr, flush=True)
    return say


def main_calibrate(args) -> int:
    from msgs_adapters.convert import INPUT_TOPICS, PROBE_TOPICS, columns_to_streams
    from wind_node.bag import BagError
    from wind_node.bag.reader import BagReader
    from wind_node.config import ConfigError, load_config, save_config

    from . import manoeuvres
    from .flight import PressureReference
    from .pipeline import METHODS, calibrate_streams

    say = _progress(args.quiet)
    try:
        inst = load_config(args.config)
    except ConfigError as exc:
        raise CalibrationError(str(exc)) from None
    ref = None
    if (args.ground_pressure is None) != (args.ground_altitude is None):
        raise CalibrationError("--ground-pressure and --ground-altitude go together")
    if args.ground_pressure is not None:
        ref = PressureReference(args.ground_pressure, args.ground_altitude, args.ground_temperature)
    intervals = manoeuvres.load_intervals(args.intervals) if args.intervals else None
    methods = tuple(m.strip() for m in args.methods.split(",") if m.strip())
    bad = [m for m in methods if m not in METHODS]
    if bad:
        raise CalibrationError(f"unknown method {bad[0]!r} in --methods (one of {', '.join(METHODS)})")
    out_dir = os.path.dirname(os.path.abspath(args.out))
    if not os.path.isdir(out_dir):
        raise CalibrationError(f"directory of --out does not exist: {out_dir}")
    say(f"reading {args.bag}")
    sw = Stopwatch()
    with sw("read_bag"):
        streams = {}
        try:
            with BagReader(args.bag) as reader:
                # only the input topics (the bag may hold outputs), a few at a time: the message
                # columns the streams do not use (covariances, quaternions) go before the next
                # group is read (a 2-h flight: 450 MB peak instead of 680 MB, and faster)
                have = [t for t in INPUT_TOPICS if t in reader.topics]
                big = ("/ins/imu", "/ins/velocity")
                groups = [[t for t in have if t in PROBE_TOPICS]] + [[t] for t in big if t in have] \
                    + [[t for t in have if t not in PROBE_TOPICS and t not in big]]
                for g in groups:
                    if g:
                        streams.update(columns_to_streams(reader.read(g)))
        except BagError as exc:
            raise CalibrationError(str(exc)) from None
    missing = [k for k in ("probe", "attitude", "velocity", "temperature") if k not in streams]
    if missing:
        raise CalibrationError(f"recording lacks the {', '.join(missing)} stream(s) needed for a calibration")
    if "fix" not in streams:
        raise CalibrationError("recording has no /ins/fix altitude: the pressure references need the DGPS height")
    outcome = calibrate_streams(streams, inst, method=args.method, intervals=intervals, reference=ref,
                                run_methods=methods, progress=say)
    # the bag's reading is part of the command's time: first in the report's table
    outcome.timings = {**sw.wall, **outcome.timings}
    outcome.cpu_timings = {**sw.cpu, **outcome.cpu_timings}
    for line in outcome.summary_lines():
        print(line)
    comment = (f"fitted by windcomp calibrate ({args.method}) from {os.path.basename(str(args.bag))} "
               f"starting from {os.path.basename(args.config)}")
    save_config(outcome.fitted, args.out, template=args.config, comment=comment)
    say(f"wrote {args.out}")
    if not args.no_report:
        from .report import write_report
        rep = args.report or (os.path.splitext(args.out)[0] + "_report")
        path = write_report(outcome, rep, args.out)
        say(f"wrote the report {path}")
    return 0


main = main_calibrate
