"""``windcomp import FORMAT FILE --out BAG``: other recordings -> a contract recording
(wind_node.io.importers.recordings: NCAR RAF netCDF, AIMMS-20 captures;
wind_node.io.importers.serial_capture: any raw serial capture, ``--format``)."""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import shutil
from collections.abc import Iterator

from wind_node.physics.limits import LIMITS, value_in_range

FORMATS = ("ncar-netcdf", "aimms-capture", "serial-capture")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``windcomp import``."""
    from wind_node.io.importers.serial_capture import FORMATS as SERIAL_FORMATS

    p = parser
    p.add_argument(
        "format",
        choices=FORMATS,
        help="ncar-netcdf (NCAR RAF nimbus netCDF), aimms-capture (a raw capture of the AIMMS-20 port) "
        "or serial-capture (a raw capture of any serial port, with --format)",
    )
    p.add_argument("file", help="the file to import")
    p.add_argument("--out", required=True, help="output bag directory (must not exist)")
    p.add_argument("--compression", default="zstd", choices=("zstd", "lz4", "none"))
    p.add_argument(
        "--aimms-checksum",
        default="sum",
        choices=("sum", "twos_complement", "sum_without_soh"),
        help="AIMMS frame checksum variant (the algorithm is not confirmed by Aventech)",
    )
    # serial-capture's own options
    p.add_argument(
        "--format", dest="serial_format", choices=SERIAL_FORMATS, help="serial-capture: the capture's format"
    )
    p.add_argument(
        "--epoch",
        type=float,
        default=None,
        help="serial-capture of a plain file: UTC seconds added to the device's time of day "
        "(NMEA, AIMMS-20) or power-up clock (pscan)",
    )
    p.add_argument(
        "--geoid-separation",
        type=float,
        default=0.0,
        help="serial-capture, NMEA: geoid separation (m) for a GGA without one (0: its MSL altitude)",
    )


# the options of one kind of import: given to another they would be ignored, silently
_ONLY_FOR = {
    "serial_format": ("--format", ("serial-capture",)),
    "epoch": ("--epoch", ("serial-capture",)),
    "geoid_separation": ("--geoid-separation", ("serial-capture",)),
    "aimms_checksum": ("--aimms-checksum", ("serial-capture", "aimms-capture")),
}
_DEFAULTS = {"serial_format": None, "epoch": None, "geoid_separation": 0.0, "aimms_checksum": "sum"}
# and within serial-capture, the capture formats each applies to (VectorNav and NovAtel stamp by
# GPS week and seconds: no epoch)
_SERIAL_ONLY_FOR = {
    "epoch": ("--epoch", ("nmea", "pscan", "aimms")),
    "geoid_separation": ("--geoid-separation", ("nmea",)),
    "aimms_checksum": ("--aimms-checksum", ("aimms",)),
}


def main(args: argparse.Namespace) -> int:
    """Import the file into the bag ``--out``; exit status 0 (bad input: one line, exit 2)."""
    for dest, (option, kinds) in _ONLY_FOR.items():
        if args.format not in kinds and getattr(args, dest, _DEFAULTS[dest]) != _DEFAULTS[dest]:
            raise ValueError(f"{option} applies to import {' and '.join(kinds)}, not to import {args.format}")
    if args.epoch is not None and not (math.isfinite(args.epoch) and 0.0 <= args.epoch < 4e9):
        # ROS stamps are unsigned seconds since 1970 (int32 in rosbag2's messages: to 2038)
        raise ValueError(f"--epoch {args.epoch}: not UTC seconds since 1970 (0 to 4e9)")
    if not value_in_range("geoid_separation", args.geoid_separation):  # the NMEA parser's range
        lim = LIMITS["geoid_separation"]
        raise ValueError(
            f"--geoid-separation {args.geoid_separation} m: not a geoid separation ({lim.lo:g}..{lim.hi:g} m)"
        )
    if args.format == "serial-capture":
        from wind_node.io.importers.serial_capture import FORMATS as SERIAL_FORMATS
        from wind_node.io.importers.serial_capture import import_serial_capture

        fmt = getattr(args, "serial_format", None)
        if fmt is None:
            raise ValueError("import serial-capture needs --format " + "|".join(SERIAL_FORMATS))
        for dest, (option, fmts) in _SERIAL_ONLY_FOR.items():
            if fmt not in fmts and getattr(args, dest) != _DEFAULTS[dest]:
                raise ValueError(f"{option} applies to serial-capture --format {'|'.join(fmts)}, not {fmt}")
        with _whole_or_none(args.file, args.out):
            line = import_serial_capture(
                args.file,
                args.out,
                fmt,
                args.compression,
                args.epoch,
                args.geoid_separation,
                args.aimms_checksum,
            )
        print(line)
        return 0
    with _whole_or_none(args.file, args.out):
        return _import_recording(args)


@contextlib.contextmanager
def _whole_or_none(source: str, out: str) -> Iterator[None]:
    """An import that fails leaves no output behind (a re-run would be refused: "exists"), and its
    one line names the file it was importing."""
    existed = os.path.lexists(out)
    try:
        yield
    except (ValueError, OSError) as exc:
        if not existed and os.path.isdir(out):
            shutil.rmtree(out, ignore_errors=True)
        elif not existed and os.path.lexists(out):
            os.remove(out)
        msg = str(exc)
        if source not in msg:
            raise ValueError(f"{source}: {msg}") from None
        raise


def _import_recording(args: argparse.Namespace) -> int:
    from wind_node.io.importers.recordings import import_aimms_capture, import_ncar, ncar_summary

    if args.format == "ncar-netcdf":
        n, r = import_ncar(args.file, args.out, args.compression)
        print(f"imported {ncar_summary(r)}: {n} messages -> {args.out}")
    elif args.format == "aimms-capture":
        n, n_met, n_state, counters, reader = import_aimms_capture(
            args.file, args.out, args.compression, args.aimms_checksum
        )
        bad = ", ".join(f"{k} {v}" for k, v in counters.items() if v and k not in ("bytes_rx", "frames_ok"))
        cut = "; the capture ends in a truncated record" if reader.truncated else ""
        print(
            f"imported AIMMS-20 capture: {n_met} met and {n_state} state packets, {n} messages -> "
            f"{args.out} (rejected: {bad or 'none'}){cut}"
        )
    return 0
