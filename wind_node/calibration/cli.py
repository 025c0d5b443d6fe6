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

from .common import CalibrationError, Stopwatch, can_fork, start_in_child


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
    parser.add_argument("--reference-topic", default=None, metavar="TOPIC",
                        help="reference static pressure in the recording (sensor_msgs/FluidPressure, Pa, "
                             "e.g. a trailing cone); default /reference/static_pressure, used when the "
                             "recording has it")
    parser.add_argument("--reference-dz", type=float, default=0.0, metavar="M",
                        help="height of the reference static pressure above the probe's static ports, m "
                             "(up; a trailing cone below the aircraft: negative; default 0)")
    parser.add_argument("--ignore-reference-topic", action="store_true",
                        help="do not use a reference static pressure topic even if the recording has it")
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
    from .flight import REFERENCE_TOPIC, PressureReference, StaticPressureSeries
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
                groups = [g for g in groups if g]
                # a long recording: the INS attitude (the largest group after the probe) read by a
                # forked child with a reader of its own, beside this process (same columns)
                child = None
                if len(groups) > 2 and os.path.getsize(_bag_file(args.bag)) > BAG_PARALLEL_BYTES and can_fork():
                    part = groups.pop(1)
                    child = start_in_child(lambda: _read_groups(BagReader, args.bag, [part],
                                                                columns_to_streams))
                    if child is None:
                        groups.insert(1, part)
                for g in groups:
                    streams.update(columns_to_streams(reader.read(g)))
                if child is not None:
                    got = child()
                    # the child failed (it says nothing): read it here, where an error is reported
                    streams.update(got if got is not None else columns_to_streams(reader.read(part)))
                if not args.ignore_reference_topic and ref_topic in reader.topics:
                    ref = _reference_series(reader, ref_topic, args, ref, StaticPressureSeries)
                elif args.reference_topic and not args.ignore_reference_topic:
                    raise CalibrationError(f"{args.bag}: no topic {ref_topic} (--reference-topic)")
        except BagError as exc:
            raise CalibrationError(str(exc)) from None
    missing = [k for k in ("probe", "attitude", "velocity", "temperature") if k not in streams]
    if missing:
        raise CalibrationError(f"recording lacks the {', '.join(missing)} stream(s) needed for a calibration")
    if "fix" not in streams:
        raise CalibrationError("recording has no /ins/fix altitude: the pressure references need the DGPS height")
    _check_finite(streams, args.bag)
    try:
        with np.errstate(all="ignore"):  # NaN inputs are flagged samples, not warnings on stderr
            outcome = calibrate_streams(streams, inst, method=args.method, intervals=intervals,
                                        reference=ref, run_methods=methods, progress=say)
    except CalibrationError as exc:
        raise CalibrationError(f"{args.bag}: {exc}") from None
    except (ArithmeticError, IndexError, np.linalg.LinAlgError) as exc:
        if os.environ.get("WINDCOMP_DEBUG"):
            raise
        raise CalibrationError(f"{args.bag}: the calibration could not be computed from these inputs "
                               f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})") from None
    # the bag's reading is part of the command's time: first in the report's table
    outcome.timings = {**sw.wall, **outcome.timings}
    outcome.cpu_timings = {**sw.cpu, **outcome.cpu_timings}
    for line in outcome.summary_lines():
        print(line)
    comment = (f"fitted by windcomp calibrate ({args.method}) from {os.path.basename(str(args.bag))} "
               f"starting from {os.path.basename(args.config)}")
    for line in outcome.validity_lines():
        comment += "\n" + line
    save_config(outcome.fitted, args.out, template=args.config, comment=comment)
    say(f"wrote {args.out}")
    if not args.no_report:
        from .report import write_report
        rep = args.report or (os.path.splitext(args.out)[0] + "_report")
        path = write_report(outcome, rep, args.out)
        say(f"wrote the report {path}")
    return 0


# the columns every calibration needs, with the topic they come from
_NEEDED = {("probe", "p_si"): "/probe/static_pressure", ("probe", "q_ci"): "/probe/dynamic_pressure",
           ("probe", "dp_alpha"): "/probe/alpha_pressure", ("probe", "dp_beta"): "/probe/beta_pressure",
           ("temperature", "T_total"): "/air/total_temperature", ("attitude", "roll"): "/ins/imu",
           ("attitude", "pitch"): "/ins/imu", ("attitude", "heading"): "/ins/imu",
           ("velocity", "v_n"): "/ins/velocity", ("fix", "alt"): "/ins/fix"}


BAG_PARALLEL_BYTES = 50_000_000  # a recording this large is read by two processes


def _bag_file(path):
    """The recording's size is that of its files (a rosbag2 directory or one .mcap file)."""
    if os.path.isdir(path):
        return max((os.path.join(path, f) for f in os.listdir(path)), key=os.path.getsize, default=path)
    return path


def _read_groups(reader_cls, bag, groups, to_streams):
    """Streams of the topic groups, read with a reader of this process's own."""
    out = {}
    with reader_cls(bag) as r:
        for g in groups:
            out.update(to_streams(r.read(g)))
    return out


def _check_finite(streams, bag):
    """A needed input with no finite value at all is refused here, naming it (partly non-finite
    inputs are the estimator's: those samples are flagged and left out)."""
    for (st, col), topic in _NEEDED.items():
        v = streams.get(st, {}).get(col)
        if v is not None and not np.isfinite(np.asarray(v, dtype=float)).any():
            raise CalibrationError(f"{bag}: {topic} holds no finite value ({len(v)} messages): "
                                   "nothing to calibrate with")


def _reference_series(reader, topic, args, ground, cls):
    """The reference static pressure topic as a :class:`StaticPressureSeries`."""
    mt = reader.topics[topic]
    mt = getattr(mt, "msgtype", mt)
    if not mt.endswith("FluidPressure"):
        raise CalibrationError(f"{args.bag}: {topic} is {mt}, not sensor_msgs/msg/FluidPressure")
    if ground is not None:
        raise CalibrationError(f"{args.bag} has the reference static pressure {topic} and "
                               "--ground-pressure was given: use one (--ignore-reference-topic)")
    cols = reader.read([topic])[topic]
    t = np.asarray(cols["stamp_ns"], dtype=np.int64) / 1e9
    try:
        return cls(t, cols["fluid_pressure"], args.reference_dz, name=topic)
    except CalibrationError as exc:
        raise CalibrationError(f"{args.bag}: {exc}") from None


main = main_calibrate
