"""The recording a diagnosis reads: a rosbag2/MCAP recording or an NCAR RAF netCDF file."""

from __future__ import annotations

import os
from collections.abc import Callable

import numpy as np


def read_recording(
    path: str, progress: Callable[[str], None]
) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, np.ndarray] | None]:
    """The streams of a recording (rosbag2/MCAP: its input topics) or of an NCAR RAF netCDF file,
    and the solution an NCAR file stores (None for a bag); ValueError (one line) when it has no
    probe pressures or does not exist."""
    if not os.path.exists(path):
        raise ValueError(f"{path}: no such recording")
    if path.lower().endswith((".nc", ".cdf", ".netcdf")):
        from wind_node.io.importers.ncar import read_ncar_netcdf

        progress(f"reading NCAR netCDF {path}")
        out = read_ncar_netcdf(path)
        streams, ref = out[0], out[1]
        return streams, ref
    from msgs_adapters.convert import INPUT_TOPICS, columns_to_streams
    from wind_node.io.bag import BagReader

    progress(f"reading recording {path}")
    with BagReader(path) as reader:
        # only the input topics: a recording of a live graph also holds its outputs
        streams = columns_to_streams(reader.read([t for t in INPUT_TOPICS if t in reader.topics]))
    if "probe" not in streams:
        raise ValueError(f"{path}: no /probe/* pressures in the recording")
    return streams, None
