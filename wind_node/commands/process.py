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
    from wind_node.commands.campaign import add_campaign_options
    p.add_argument("input", nargs="*", help="input recording (rosbag2 directory or .mcap); several, or a "
                                            "folder of them, make a campaign (wind_node.commands.campaign)")
    p.add_argument("--config", help="installation file (ROS 2 parameters YAML); in a campaign the "
                                    "default is each flight's installation.yaml beside its recording")
    p.add_argument("--out", required=True, help="output bag directory (must not exist); in a campaign "
                                                "the directory of the output bags")
    p.add_argument("--window", type=float, default=120.0, help="seconds of recording per processing window")
    p.add_argument("--compression", default="zstd", choices=("zstd", "lz4", "none"))
    add_campaign_options(p)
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
    with BagWriter(out, compression=compression) as writer:
        for topic in OUTPUT_TOPICS:
            writer.add_topic(topic)
        for win in iter_windows(path, window_s=window_s, topics=wanted, margin_s=margin):
            streams = columns_to_streams(win.columns)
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
    return {"samples": n_total, "flags": flags, "seconds": time.perf_counter() - t_start}


def main(args):
    from wind_node.commands import campaign
    inputs = args.input
    if not inputs and not args.list:
        raise ProcessError("no input recording given")
    if len(inputs) > 1 or args.list or campaign.is_campaign_input(inputs[0]):
        if args.jobs is not None and args.jobs < 1:
            raise ProcessError(f"--jobs must be >= 1, got {args.jobs}")
        return campaign.campaign_main("process", inputs, args.out, args.config, args.list, args.jobs,
                                      args.scheduler, options={"window": args.window,
                                                               "compression": args.compression},
                                      quiet=args.quiet)
    if not args.config:
        raise ProcessError("--config is required (the installation file of the recording)")
    inst = load_config(args.config)
    sigmas = load_sigmas(args.config)
    progress = None
    if not args.quiet:
        def progress(n, win):
            print(f"  {n} samples processed (to t = {win.stop_ns / 1e9:.1f} s)", file=sys.stderr)
    res = process_recording(inputs[0], inst, args.out, args.window, args.compression, progress, sigmas)
    bad = ", ".join(f"{k} {v}" for k, v in sorted(res["flags"].items())) or "none"
    print(f"processed {res['samples']} samples in {res['seconds']:.2f} s -> {args.out}; flagged: {bad}")
    return 0
