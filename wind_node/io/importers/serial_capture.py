"""Any raw serial capture -> a recording (``windcomp import serial-capture --format
nmea|vectornav|novatel|pscan|aimms FILE --out BAG``: wind_node.commands.importer).

Through the live drivers' parsers, sample-clock stamping
and record assembly (``wind_node.io.parsers``: the same records, stamps and messages as the driver
nodes would publish from the same bytes):

- ``nmea``, ``vectornav``, ``novatel``: ``/ins/imu``, ``/ins/velocity``, ``/ins/fix``
  (``wind_node.io.parsers.ins_assembly``; a VectorNav capture without ``$VNYMR`` as the driver's
  ``imu_source: vnins``; body rates from the attitude series where the source gives none);
- ``pscan``: the four ``/probe/*`` topics, ``/air/total_temperature``, ``/air/relative_humidity``;
- ``aimms``: the AIMMS-20's topics, by ``windcomp import aimms-capture`` itself.

FILE is a windcomp raw capture (``.wcap``: every chunk with its host receive time, as the drivers'
``capture_dir`` writes it) or a plain byte file (a terminal log, gpsd's test logs). A plain file
has no receive times: each chunk is given the device time of the first sample completed in it
(GPS week and seconds for VectorNav and NovAtel; UTC time of day plus ``--epoch`` for NMEA and the
AIMMS-20, where ``--epoch`` defaults to the midnight of the first valid RMC's or ZDA's date, else
1970-01-01;
seconds since power-up plus ``--epoch`` for the probe scan), so the stamps are the device's own
sample times.
"""

from __future__ import annotations

import calendar
import math
import os
import tempfile

import numpy as np

from msgs_adapters.convert import streams_to_columns
from wind_node.io.parsers import PARSERS
from wind_node.io.parsers.capture import MAGIC, CaptureReader, CaptureWriter, parse_capture
from wind_node.io.parsers.ins_assembly import (
    ATTITUDE_COLUMNS,
    FIX_COLUMNS,
    VELOCITY_COLUMNS,
    InsAssembler,
    ins_message_columns,
)
from wind_node.io.parsers.nmea import NmeaRMC, NmeaZDA
from wind_node.io.parsers.probe_scan import scan_record
from wind_node.io.parsers.stamping import GPS_WEEK_S, UTC_DAY_S, stamp_to_ns
from wind_node.io.parsers.vectornav import VnYMR

FORMATS = ("nmea", "vectornav", "novatel", "pscan", "aimms")
GPS_EPOCH_UNIX = 315964800.0
GPS_LEAP_S = 18.0  # GPS - UTC since 2017
PLAIN_CHUNK = 64  # bytes a read when a plain file is fed


def is_capture(path: str) -> bool:
    with open(path, "rb") as fh:
        return fh.read(len(MAGIC)) == MAGIC


def _device_time(fmt: str, r, epoch: float) -> float:
    """Absolute device time (UTC s) of a record, NaN if it has none."""
    t = getattr(r, "t_sample", math.nan)
    if t != t:
        return math.nan
    if fmt in ("vectornav", "novatel"):
        week = getattr(r, "week", -1)
        if week is None or week < 0:
            return math.nan
        return GPS_EPOCH_UNIX + week * GPS_WEEK_S + t - GPS_LEAP_S
    return epoch + t


def _first_date(data: bytes) -> float:
    """UTC midnight of the first valid RMC's (ddmmyy) or ZDA's date, 0 if none."""
    p = PARSERS["nmea"]()
    for r in p.feed(data, 0.0):
        if isinstance(r, NmeaRMC) and r.valid and len(r.date) == 6 and r.date.isdigit():
            d, m, y = int(r.date[:2]), int(r.date[2:4]), int(r.date[4:])
            y += 2000 if y < 80 else 1900
        elif isinstance(r, NmeaZDA) and min(r.day, r.month, r.year) > 0:
            d, m, y = r.day, r.month, r.year
        else:
            continue
        if 1 <= m <= 12 and 1 <= d <= 31:
            return float(calendar.timegm((y, m, d, 0, 0, 0)))
    return 0.0


def plain_to_capture(path: str, fmt: str, out: str, epoch: float | None) -> float:
    """Write a plain byte file as a capture whose receive times are the device times of its
    samples (see the module docstring); returns the epoch used."""
    with open(path, "rb") as fh:
        data = fh.read()
    if not data:
        raise ValueError(f"{path}: empty file")
    if epoch is None:
        epoch = _first_date(data) if fmt == "nmea" else 0.0
    parser = PARSERS[fmt]()
    wrap = UTC_DAY_S if fmt in ("nmea", "aimms") else None
    t_rx, days, last = epoch, 0, None
    with CaptureWriter(out, meta={"source": fmt, "from_plain_file": os.path.basename(path)}) as w:
        for i in range(0, len(data), PLAIN_CHUNK):
            chunk = data[i : i + PLAIN_CHUNK]
            for r in parser.feed(chunk, 0.0):
                t = _device_time(fmt, r, epoch)
                if t == t and 0.0 <= t < 4e9:
                    if wrap is not None:  # time of day: count midnights
                        if last is not None and t < last - 0.5 * wrap:
                            days += 1
                        last = t
                        t += days * wrap
                    t_rx = max(t_rx, t)  # receive times never go back
                    break
            w.write(chunk, t_rx + i * 1e-9)
    return epoch


def _stamp(clock, t_sample: float, t_rx: float):
    """The drivers' ``stamping: sample_clock`` (``SerialDriver.stamp_ns``), offline."""
    s = t_rx if clock is None else clock.stamp(t_sample, t_rx)
    return stamp_to_ns(s)


def _arrays(rows, names) -> dict:
    cols = dict(zip(names, map(list, zip(*rows))))
    return {
        k: np.asarray(v, dtype=np.int64 if k in ("t_ns", "known_rates", "known_vd") else float)
        for k, v in cols.items()
    }


def capture_columns(
    path: str, fmt: str, geoid_separation_m: float = 0.0
) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, int], dict[str, int], CaptureReader]:
    """(message columns by topic, parser counters, stamping and assembly counters, reader) of a
    ``.wcap`` capture of an INS/GNSS or probe-scan port."""
    parser = PARSERS[fmt](geoid_separation_m=geoid_separation_m) if fmt == "nmea" else PARSERS[fmt]()
    records, reader = parse_capture(path, parser)
    if fmt == "pscan":
        clock = parser.make_sample_clock()
        t_ns = [_stamp(clock, r.t_sample, r.t_rx) for r in records]
        kept = [(t, r) for t, r in zip(t_ns, records) if t is not None]
        scan = scan_record([t for t, _ in kept], [r for _, r in kept])
        streams = {
            "probe": {
                k: np.asarray(scan[k], dtype=np.int64 if k == "t_ns" else float)
                for k in ("t_ns", "p_si", "q_ci", "dp_alpha", "dp_beta")
            }
        }
        for name in ("temperature", "humidity"):
            if name in scan:
                streams[name] = {
                    k: np.asarray(v, dtype=np.int64 if k == "t_ns" else float) for k, v in scan[name].items()
                }
        cols = streams_to_columns(streams) if kept else {}
        return cols, dict(parser.counters), dict(clock.counters), reader
    # a VectorNav that sends no $VNYMR is configured for $VNINS alone (the driver's
    # imu_source: vnins): its attitude comes from the $VNINS, else there would be none
    only_ins = fmt == "vectornav" and not any(isinstance(r, VnYMR) for r in records)
    asm = InsAssembler(fmt, _stamp, imu_source="vnins" if only_ins else "vnymr")
    att, vel, fix = asm.rows(records)
    streams, known_rates, known_vd = {}, None, None
    if att:
        streams["attitude"] = _arrays(att, ATTITUDE_COLUMNS)
        known_rates = streams["attitude"].pop("known_rates")
    if vel:
        streams["velocity"] = _arrays(vel, VELOCITY_COLUMNS)
        known_vd = streams["velocity"].pop("known_vd")
    if fix:
        streams["fix"] = _arrays(fix, FIX_COLUMNS)
    cols = ins_message_columns(streams, known_rates, known_vd) if streams else {}
    extra = dict(asm.clock.counters)
    extra.update({k: v for k, v in asm.extra.items() if v})
    return cols, dict(parser.counters), extra, reader


def import_serial_capture(
    path: str,
    out: str,
    fmt: str,
    compression: str = "zstd",
    epoch: float | None = None,
    geoid_separation_m: float = 0.0,
    aimms_checksum: str = "sum",
) -> str:
    """Import ``path`` (a ``.wcap`` capture or a plain byte file) into the bag ``out``; returns
    the summary line."""
    if fmt not in FORMATS:
        raise ValueError(f"unknown serial format {fmt!r}; one of {', '.join(FORMATS)}")
    if not os.path.isfile(path):
        raise ValueError(f"{path}: {'is a directory' if os.path.isdir(path) else 'no such file'}")
    with tempfile.TemporaryDirectory(prefix="windcomp-import-") as tmp:
        src, note = path, ""
        if not is_capture(path):
            src = os.path.join(tmp, "plain.wcap")
            used = plain_to_capture(path, fmt, src, epoch)
            note = f"; a plain file: stamped by the device clock (epoch {used:.0f} s)"
        if fmt == "aimms":
            from wind_node.io.importers.recordings import import_aimms_capture

            try:
                n, n_met, n_state, counters, reader = import_aimms_capture(
                    src, out, compression, aimms_checksum
                )
            except ValueError as exc:
                raise ValueError(str(exc).replace(src, path)) from None
            return (
                f"imported aimms capture {path}: {n_met} met and {n_state} state packets, {n} messages -> {out} "
                f"(rejected: {_bad(counters)}){note}"
            )
        cols, counters, extra, reader = capture_columns(src, fmt, geoid_separation_m)
        if not cols:
            raise ValueError(f"{path}: no valid {fmt} frame in the capture ({_bad(counters)})")
        from wind_node.io.bag import BagWriter

        n = 0
        with BagWriter(out, compression=compression) as w:
            for topic, c in cols.items():
                n += w.write_columns(topic, c)
    per = ", ".join(f"{t} {len(c['stamp_ns'])}" for t, c in cols.items())
    cut = "; the capture ends in a truncated record" if reader.truncated else ""
    more = ", ".join(f"{k} {v}" for k, v in extra.items() if v and k != "stamped")
    return (
        f"imported {fmt} capture {path}: {counters['frames_ok']} frames, {n} messages ({per}) -> {out} "
        f"(rejected: {_bad(counters)}; stamping and assembly: {more or 'nothing to report'}){note}{cut}"
    )


def _bad(counters: dict) -> str:
    bad = ", ".join(f"{k} {v}" for k, v in counters.items() if v and k not in ("bytes_rx", "frames_ok"))
    return bad or "none"
