"""``windcomp process IN_BAG --config CFG --out OUT_BAG``: the estimator over a recording.

The recording is read in time windows with a margin either side (so interpolation across a window
edge sees the neighbouring samples), each window's probe samples are estimated once, and the output
topics are written as they come: memory stays flat however long the flight.
"""
from __future__ import annotations

import sys
import time

import numpy as np

from msgs_adapters.convert import INPUT_TOPICS, OUTPUT_TOPICS, PROBE_TOPICS, air_to_columns, columns_to_streams
from wind_node.config import load_config, load_sigmas
from wind_node.physics import estimator
from wind_node.pipeline import estimate_streams

REQUIRED_TOPICS = tuple(PROBE_TOPICS) + ("/ins/imu", "/ins/velocity", "/air/total_temperature")


class ProcessError(ValueError):
    """A recording that cannot be processed (one-line message)."""


def add_arguments(p):
    p.add_argument("input", help="input recording (rosbag2 directory or .mcap)")
    p.add_argument("--config", required=True, help="installation file (ROS 2 parameters YAML)")
    p.add_argument("--out", required=True, help="output bag directory (must not exist)")
    from wind_node.cli import positive_seconds
    p.add_argument("--window", type=positive_seconds, default=120.0, help="seconds of recording per processing window")
    p.add_argument("--compression", default="zstd", choices=("zstd", "lz4", "none"))
    p.add_argument("--quiet", action="store_true", help="no progress lines")


def check_topics(path):
    from wind_node.bag import bag_topics
    topics = bag_topics(path)
    missing = [t for t in REQUIRED_TOPICS if t not in topics]
    if missing:
        raise ProcessError(f"{path}: recording lacks required topic(s) {', '.join(missing)}")
    return topics


def process_recording(path, inst, out, window_s=120.0, compression="zstd", progress=None, sigmas=None):
    """Estimate every probe sample of ``path`` with ``inst`` and write the output topics to ``out``.

    ``sigmas``: input uncertainties for the covariance of /wind and /air_data/velocity (None: Table 3).
    Returns {'samples': n, 'flags': {name: count}, 'seconds': wall time}.
    """
    from wind_node.bag import BagWriter, iter_windows
    from wind_node.calibration.uncertainty import InputSigmas
    sigmas = InputSigmas() if sigmas is None else sigmas
    t_start = time.perf_counter()
    topics = check_topics(path)
    wanted = [t for t in INPUT_TOPICS if t in topics]
    margin = max(inst.slow_max_gap_s, inst.ins_max_gap_s, inst.pressure_delay_s) + 1.0
    n_total = 0
    flags = {}
    inputs = {}  # rejected values and incomplete scans (msgs_adapters.convert), counted once
    with BagWriter(out, compression=compression) as writer:
        for topic in OUTPUT_TOPICS:
            writer.add_topic(topic)
        for win in iter_windows(path, window_s=window_s, topics=wanted, margin_s=margin,
                                by_stamp=True):
            streams = columns_to_streams(win.columns, inputs, (win.start_ns, win.stop_ns))
            probe = streams.get("probe")
            if not probe:
                continue
            # this window owns the scans stamped in [start, stop); the margin only feeds interpolation
            own = (probe["t_ns"] >= win.start_ns) & (probe["t_ns"] < win.stop_ns)
            if not own.any():
                continue
            streams["probe"] = {k: v[own] for k, v in probe.items()}
            air = estimate_streams(streams, inst, sigmas)
            for topic, cols in air_to_columns(air).items():
                writer.write_columns(topic, cols)
            n_total += int(own.sum())
            for name, c in estimator.flag_counts(air["flags"]).items():
                flags[name] = flags.get(name, 0) + c
            if progress:
                progress(n_total, win)
    if n_total == 0:
        raise ProcessError(f"{path}: no probe samples to process")
    return {"samples": n_total, "flags": flags, "inputs": inputs,
            "seconds": time.perf_counter() - t_start}


def main(args):
    inst = load_config(args.config)
    sigmas = load_sigmas(args.config)
    progress = None
    if not args.quiet:
        def progress(n, win):
            print(f"  {n} samples processed (to t = {win.stop_ns / 1e9:.1f} s)", file=sys.stderr)
    from wind_node.bag import remove_failed_output
    with remove_failed_output(args.out):  # a failed run leaves nothing that blocks a rerun
        res = process_recording(args.input, inst, args.out, args.window, args.compression, progress, sigmas)
    bad = ", ".join(f"{k} {v}" for k, v in sorted(res["flags"].items())) or "none"
    dropped = ", ".join(f"{k} {v}" for k, v in sorted(res.get("inputs", {}).items())) or "none"
    print(f"processed {res['samples']} samples in {res['seconds']:.2f} s -> {args.out}; flagged: {bad}; "
          f"inputs: {dropped}")
    return 0
