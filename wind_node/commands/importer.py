"""``windcomp import FORMAT FILE --out BAG``: other recordings -> a contract recording."""
from __future__ import annotations

import numpy as np

from msgs_adapters.convert import air_to_columns, streams_to_columns

FORMATS = ("ncar-netcdf",)

NCAR_REFERENCE_TOPICS = {"/ncar/wind": "geometry_msgs/msg/TwistWithCovarianceStamped",
                         "/ncar/air_data/flow": "geometry_msgs/msg/Vector3Stamped"}


def add_arguments(p):
    p.add_argument("format", choices=FORMATS, help="input format: ncar-netcdf (NCAR RAF nimbus netCDF)")
    p.add_argument("file", help="the file to import")
    p.add_argument("--out", required=True, help="output bag directory (must not exist)")
    p.add_argument("--compression", default="zstd", choices=("zstd", "lz4", "none"))


def ncar_reference_columns(ref):
    """NCAR's own solution as output-style columns for the /ncar/* comparison topics."""
    n = len(ref["t"])
    nan = np.full(n, np.nan)
    air = {"t": ref["t"], "u": ref["u"], "v": ref["v"], "w": nan, "tas": ref["TASX"],
           "alpha": np.radians(ref["ATTACK"]), "beta": np.radians(ref["SSLIP"]),
           "ua_x": nan, "ua_y": nan, "ua_z": nan, "p_s": ref["PSXC"] * 100.0, "q_c": ref["QCXC"] * 100.0,
           "T_s": ref["ATX"] + 273.15}
    cols = air_to_columns(air)
    return {"/ncar/wind": cols["/wind"], "/ncar/air_data/flow": cols["/air_data/flow"]}


def import_ncar(path, out, compression="zstd"):
    """Write the NCAR file's inputs on the contract topics and NCAR's solution on /ncar/*."""
    from wind_node.bag import BagWriter
    from wind_node.importers.ncar import read_ncar_netcdf
    streams, ref, attrs = read_ncar_netcdf(path)
    cols = streams_to_columns(streams)
    n = 0
    with BagWriter(out, compression=compression) as w:
        for topic, c in cols.items():
            n += w.write_columns(topic, c)
        for topic, c in ncar_reference_columns(ref).items():
            w.add_topic(topic, NCAR_REFERENCE_TOPICS[topic], frame_id="enu" if "wind" in topic else "base_link")
            n += w.write_columns(topic, c)
    return n, attrs


def main(args):
    if args.format == "ncar-netcdf":
        n, attrs = import_ncar(args.file, args.out, args.compression)
        print(f"imported {attrs.get('Platform', '?')} {attrs.get('ProjectName', '')} "
              f"{attrs.get('FlightNumber', '')}: {n} messages -> {args.out}")
    return 0
