"""A simulated flight on disk: the readings as a recording (rosbag2, MCAP, the contract's input
topics), the truth, and the truth installation as an installation file, so that
``windcomp process DIR/recording --config DIR/installation.yaml`` returns the true wind."""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

from msgs_adapters.convert import streams_to_columns
from wind_node.io.config import save_config

if TYPE_CHECKING:
    import numpy as np

    from wind_node.analysis.sim.simulate import SimResult
    from wind_node.physics.installation import Installation

RECORDING_NAME = "recording"


def write_recording(
    streams: dict[str, dict[str, np.ndarray]], path: str | os.PathLike, compression: str = "zstd"
) -> int:
    """The readings as a recording of the contract's input topics; returns the message count."""
    from wind_node.io.bag import BagWriter

    n = 0
    with BagWriter(str(path), compression=compression) as w:
        for topic, cols in streams_to_columns(streams).items():
            n += w.write_columns(topic, cols)
    return n


def write_simulation(result: SimResult, out: str | os.PathLike, compression: str = "zstd") -> int:
    """A SimResult as DIR/recording + truth + installation.yaml (API for tests and benchmarks);
    returns the recording's message count."""
    from wind_node.analysis.sim import save_truth

    os.makedirs(out, exist_ok=True)
    n = write_recording(result.streams, os.path.join(out, RECORDING_NAME), compression)
    save_truth(result, out)
    save_installation(result.installation, out, f"{result.config.name} (seed {result.config.seed})")
    return n


def save_installation(inst: Installation, out: str | os.PathLike, what: str) -> None:
    """DIR/installation.yaml: ``inst`` as an installation file, its comment naming ``what``."""
    save_config(
        inst, os.path.join(out, "installation.yaml"), comment=f"truth installation of simulation {what}"
    )
