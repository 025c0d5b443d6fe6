"""``windcomp calibrate IN_BAG --config CFG --out FITTED_CFG``: the in-flight calibration.

Reads the recording, detects the manoeuvres (or takes ``--intervals``), runs the DLR, UND and
Aventech fits, the quality checks and the error propagation, writes the fitted installation file
(the method of ``--method``; other sections of CFG are kept) and an HTML report with figures.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

from wind_node.analysis.calibration.common import CalibrationError, Stopwatch
from wind_node.commands import check_output_file


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``windcomp calibrate``."""
    parser.add_argument("bag", metavar="IN_BAG", help="recording (rosbag2 MCAP directory or .mcap file)")
    parser.add_argument(
        "--config", required=True, help="installation file to start from (ROS 2 parameters YAML)"
    )
    parser.add_argument("--out", required=True, help="fitted installation file to write")
    parser.add_argument(
        "--method",
        choices=("dlr", "und", "aventech"),
        default="dlr",
        help="which calibration goes into --out (default dlr; all three are reported)",
    )
    parser.add_argument(
        "--report",
        default=None,
        help="report directory (index.html + PNGs; default: OUT without extension + _report)",
    )
    parser.add_argument("--no-report", action="store_true", help="write no report")
    parser.add_argument(
        "--intervals",
        default=None,
        help="JSON/YAML list of {label, t_start, t_end} (s, probe time) instead of detection",
    )
    parser.add_argument(
        "--ground-pressure", type=float, default=None, help="tower fly-by reference: ground pressure, Pa"
    )
    parser.add_argument(
        "--ground-altitude",
        type=float,
        default=None,
        help="height of the ground pressure reference, m (same datum as /ins/fix altitude)",
    )
    parser.add_argument(
        "--ground-temperature",
        type=float,
        default=None,
        help="air temperature at the ground reference, K (optional)",
    )
    parser.add_argument(
        "--reference-topic",
        default=None,
        metavar="TOPIC",
        help="reference static pressure in the recording (sensor_msgs/FluidPressure, Pa, "
        "e.g. a trailing cone); default /reference/static_pressure, used when the "
        "recording has it",
    )
    parser.add_argument(
        "--reference-dz",
        type=float,
        default=0.0,
        metavar="M",
        help="height of the reference static pressure above the probe's static ports, m "
        "(up; a trailing cone below the aircraft: negative; default 0)",
    )
    parser.add_argument(
        "--ignore-reference-topic",
        action="store_true",
        help="do not use a reference static pressure topic even if the recording has it",
    )
    parser.add_argument(
        "--methods",
        default="dlr,und,aventech",
        help="comma-separated methods to run and report (default all)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress messages")


def _progress(quiet):
    t0 = time.perf_counter()

    def say(msg):
        if not quiet:
            print(f"[{time.perf_counter() - t0:6.1f} s] {msg}", file=sys.stderr, flush=True)

    return say


def main(args: argparse.Namespace) -> int:
    """Calibrate, write the fitted file (and the report); exit status 0 (bad input: a
    CalibrationError, one line, exit 2)."""
    from wind_node.analysis.calibration import manoeuvres
    from wind_node.analysis.calibration.common import METHODS
    from wind_node.analysis.calibration.flight import (
        KERNEL_MIN_SAMPLES,
        REFERENCE_TOPIC,
        PressureReference,
        warm_kernel,
    )
    from wind_node.analysis.calibration.recording import is_long, read_calibration_streams
    from wind_node.io.config import ConfigError, load_config, save_config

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
    ref_topic = args.reference_topic or REFERENCE_TOPIC
    if not math.isfinite(args.reference_dz) or abs(args.reference_dz) > 500.0:
        raise CalibrationError(f"--reference-dz {args.reference_dz} m is not finite or beyond 500 m")
    intervals = manoeuvres.load_intervals(args.intervals) if args.intervals is not None else None
    methods = tuple(m.strip() for m in args.methods.split(",") if m.strip())
    bad = [m for m in methods if m not in METHODS]
    if bad:
        raise CalibrationError(f"unknown method {bad[0]!r} in --methods (one of {', '.join(METHODS)})")
    out_dir = os.path.dirname(os.path.abspath(args.out))
    if not os.path.isdir(out_dir):
        raise CalibrationError(f"directory of --out does not exist: {out_dir}")
    check_output_file(args.out, "--out", args.config, args.intervals)
    if not args.no_report:  # a folder: neither an input nor the fitted file, and not there yet
        rep = args.report or (os.path.splitext(args.out)[0] + "_report")
        if os.path.exists(rep) and not os.path.isdir(rep):  # the input, the fitted file, any file
            raise CalibrationError(f"--report {rep}: is a file, not the report's folder")
        if os.path.abspath(rep) == os.path.abspath(args.out):
            raise CalibrationError(f"--report {rep}: is also --out; give the report a folder of its own")
    say(f"reading {args.bag}")

    sw = Stopwatch()

    def meanwhile() -> None:
        # while forked children read a long recording: the imports the calibration needs
        # (scipy.optimize and .linalg, matplotlib: 1.5-3 s on a busy host) and the estimator's kernel
        with sw("imports"):
            from wind_node.analysis.calibration import pipeline  # noqa: F401

            if not args.no_report:
                from wind_node.analysis.calibration import report  # noqa: F401
            if is_long(args.bag):
                warm_kernel(KERNEL_MIN_SAMPLES)

    with sw("read_bag"):
        streams, ref = read_calibration_streams(
            args.bag,
            ref,
            ref_topic,
            args.reference_dz,
            use_topic=not args.ignore_reference_topic,
            topic_given=bool(args.reference_topic),
            meanwhile=meanwhile,
        )
    for d in (sw.wall, sw.cpu):  # the stages add up: read_bag is the reading beside the imports
        d["read_bag"] -= d["imports"]
    from wind_node.analysis.calibration.pipeline import calibrate_streams

    try:
        with np.errstate(all="ignore"):  # NaN inputs are flagged samples, not warnings on stderr
            outcome = calibrate_streams(
                streams,
                inst,
                method=args.method,
                intervals=intervals,
                reference=ref,
                run_methods=methods,
                progress=say,
            )
    except CalibrationError as exc:
        raise CalibrationError(f"{args.bag}: {exc}") from None
    except (ArithmeticError, IndexError, np.linalg.LinAlgError) as exc:
        if os.environ.get("WINDCOMP_DEBUG"):
            raise
        raise CalibrationError(
            f"{args.bag}: the calibration could not be computed from these inputs "
            f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})"
        ) from None
    # the bag's reading is part of the command's time: first in the report's table
    outcome.timings = {**sw.wall, **outcome.timings}
    outcome.cpu_timings = {**sw.cpu, **outcome.cpu_timings}
    for line in outcome.summary_lines():
        print(line)
    comment = (
        f"fitted by windcomp calibrate ({args.method}) from {os.path.basename(str(args.bag))} "
        f"starting from {os.path.basename(args.config)}"
    )
    for line in outcome.validity_lines():
        comment += "\n" + line
    save_config(outcome.fitted, args.out, template=args.config, comment=comment)
    say(f"wrote {args.out}")
    if not args.no_report:
        from wind_node.analysis.calibration.report import write_report

        rep = args.report or (os.path.splitext(args.out)[0] + "_report")
        path = write_report(outcome, rep, args.out)
        say(f"wrote the report {path}")
    return 0
