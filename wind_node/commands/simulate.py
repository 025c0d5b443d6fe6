"""``windcomp simulate --scenario NAME --seed N --out DIR``: a simulated flight on disk.

The options and the truth files are the simulator's (wind_node.sim.cli); this adds the recording:
DIR/recording/ (rosbag2, MCAP, the contract's input topics) and DIR/installation.yaml (the truth
installation as an installation file), so that
``windcomp process DIR/recording --config DIR/installation.yaml`` returns the true wind.
"""
from __future__ import annotations

import os

from msgs_adapters.convert import streams_to_columns
from wind_node.config import save_config
from wind_node.sim.cli import add_simulate_arguments, build_config, main_simulate


def add_arguments(p):
    add_simulate_arguments(p)
    p.add_argument("--compression", default="zstd", choices=("zstd", "lz4", "none"))


def write_recording(streams, path, compression="zstd"):
    """The readings as a recording of the contract's input topics; returns the message count."""
    from wind_node.bag import BagWriter
    n = 0
    with BagWriter(path, compression=compression) as w:
        for topic, cols in streams_to_columns(streams).items():
            n += w.write_columns(topic, cols)
    return n


def write_simulation(result, out, compression="zstd"):
    """A SimResult as DIR/recording + truth + installation.yaml (API for tests and benchmarks)."""
    from wind_node.sim import save_truth
    os.makedirs(out, exist_ok=True)
    n = write_recording(result.streams, os.path.join(out, "recording"), compression)
    save_truth(result, out)
    save_installation(result.installation, out, f"{result.config.name} (seed {result.config.seed})")
    return n


def save_installation(inst, out, what):
    save_config(inst, os.path.join(out, "installation.yaml"), comment=f"truth installation of simulation {what}")


def main(args):
    def writer(streams, path):
        write_recording(streams, str(path), args.compression)
        cfg = build_config(args)  # deterministic: the same config the simulator ran
        save_installation(cfg.installation, str(args.out), f"{cfg.name} (seed {cfg.seed})")
    return main_simulate(args, write_recording=writer)
