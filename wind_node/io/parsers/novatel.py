"""NovAtel OEM6/OEM7 SPAN ASCII logs (serial-formats.md §4): INSPVA and RAWIMUS.

Framing: ``#NAME,<long header>;<body>*xxxxxxxx`` (long header, 10 fields incl.
the name) or ``%NAMEA,<week>,<seconds>;<body>*xxxxxxxx`` (short header), CR LF.
Checksum: 8 hex digits, NovAtel CRC-32 = reflected poly 0xEDB88320, **init 0,
no final XOR** over the characters strictly between ``#``/``%`` and ``*``
(not ``zlib.crc32``; computed with zlib through the init/xor identity).

Decoded:

- ``INSPVAA`` / ``INSPVASA`` -> :class:`NovatelINSPVA`. Velocity is **north,
  east, up** (not NED). Roll, pitch, azimuth as NovAtel defines them
  (azimuth clockwise from north), converted to radians.
- ``RAWIMUSA`` (and ``RAWIMUA``) -> :class:`NovatelRawImu`: raw counts as sent
  (scale factors depend on the IMU model; axis order z, -y, x [UNCONFIRMED]).

A ``%`` or ``#`` inside a line (e.g. in a header field) starts no new frame when the line around
it holds its CRC (``starts_inside_lines``). A value outside its physical range
(``wind_node.physics.limits``) is NaN in the record (``out_of_range``); a GPS week outside it
rejects the frame. The binary form (``AA 44 12``) is not handled here. ``t_sample`` is GPS
seconds of week: stamp with :meth:`NovatelParser.make_sample_clock`.
"""

from __future__ import annotations

import math
import zlib
from typing import NamedTuple

from wind_node.io.parsers.framing import LineParser, OutOfRange, fnum, range_checks
from wind_node.io.parsers.stamping import GPS_WEEK_S, SampleClock
from wind_node.physics.constants import DEG as _RAD
from wind_node.physics.limits import value_in_range

__all__ = ["NovatelParser", "NovatelINSPVA", "NovatelRawImu", "novatel_crc32", "encode_inspvasa"]


def novatel_crc32(data: bytes) -> int:
    """NovAtel CRC-32 (reflected 0xEDB88320, init 0, no final XOR)."""
    # zlib.crc32(d, v) = ~U(~v, d); with v = 0xFFFFFFFF this is ~U(0, d).
    return zlib.crc32(data, 0xFFFFFFFF) ^ 0xFFFFFFFF


class NovatelINSPVA(NamedTuple):
    """INSPVA INS position, velocity, attitude."""

    t_rx: float  #: host receive time, s
    t_sample: float  #: GPS seconds of week (body), s
    week: int  #: GPS week (body)
    lat: float  #: deg
    lon: float  #: deg
    height: float  #: ellipsoidal height, m
    v_n: float  #: m/s north
    v_e: float  #: m/s east
    v_u: float  #: m/s UP (not down)
    roll: float  #: rad (NovAtel definition)
    pitch: float  #: rad (NovAtel definition)
    azimuth: float  #: rad, clockwise from north
    status: str  #: INS status, e.g. "INS_SOLUTION_GOOD"


class NovatelRawImu(NamedTuple):
    """RAWIMU raw IMU counts, in the order sent."""

    t_rx: float
    t_sample: float  #: GPS seconds of week of the IMU sample
    week: int
    imu_status: int  #: status bit field (hex)
    accel_counts: tuple  #: (z, -y, x) counts [UNCONFIRMED order]
    gyro_counts: tuple  #: (z, -y, x) counts


class NovatelParser(LineParser):
    """NovAtel ASCII parser: ``feed(bytes) -> [NovatelINSPVA | NovatelRawImu]``."""

    starts = b"#%"
    starts_inside_lines = True
    max_len = 512
    decoders = {"INSPVAA": "_inspva", "INSPVASA": "_inspva", "RAWIMUA": "_rawimu", "RAWIMUSA": "_rawimu"}

    @staticmethod
    def make_sample_clock(**kw: float | None) -> SampleClock:
        """SampleClock for GPS seconds of week."""
        kw.setdefault("wrap_s", GPS_WEEK_S)
        return SampleClock(**kw)

    def _verify(self, body: bytes, cs: bytes) -> bool:
        if len(cs) != 8:
            return False
        try:
            return int(cs, 16) == novatel_crc32(body)
        except ValueError:
            return False

    def _key(self, address: str) -> str:
        return address

    def _fields(self, text: str) -> list:
        # [name, body fields...]; the header (after the name) is not needed.
        head, sep, body = text.partition(";")
        if not sep:
            raise ValueError("no ';' between header and body")
        return [head.split(",", 1)[0]] + body.split(",")

    def _inspva(self, f: list, t_rx: float):
        if len(f) != 13:
            self.counters["length_errors"] += 1
            return None
        week = _week(f[1])
        return NovatelINSPVA(
            t_rx,
            fnum(f[2]),
            week,
            fnum(f[3]),
            fnum(f[4]),
            fnum(f[5]),
            fnum(f[6]),
            fnum(f[7]),
            fnum(f[8]),
            fnum(f[9]) * _RAD,
            fnum(f[10]) * _RAD,
            fnum(f[11]) * _RAD,
            f[12],
        )

    def _rawimu(self, f: list, t_rx: float):
        if len(f) != 10:
            self.counters["length_errors"] += 1
            return None
        return NovatelRawImu(
            t_rx,
            fnum(f[2]),
            _week(f[1]),
            int(f[3], 16),
            tuple(int(x) for x in f[4:7]),
            tuple(int(x) for x in f[7:10]),
        )


def _week(s: str) -> int:
    w = int(s)
    if not value_in_range("gps_week", w):
        raise OutOfRange("week", w)
    return w


range_checks(
    NovatelINSPVA,
    {
        "lat": "lat",
        "lon": "lon",
        "height": "alt",
        "v_n": "v_n",
        "v_e": "v_e",
        "v_u": "v_d",
        "roll": "roll",
        "pitch": "pitch",
        "azimuth": "heading",
    },
)


def encode_inspvasa(
    week: int,
    t_sample: float,
    lat: float,
    lon: float,
    height: float,
    v_n: float,
    v_e: float,
    v_u: float,
    roll: float,
    pitch: float,
    azimuth: float,
    status: str = "INS_SOLUTION_GOOD",
) -> bytes:
    """``%INSPVASA`` short-header log from SI values (units of :class:`NovatelINSPVA`).
    Resolution: 1 ms header time, 1e-9 s body time, 1e-11 deg, 0.1 mm, 1e-9 deg."""
    body = (
        f"INSPVASA,{int(week)},{t_sample:.3f};{int(week)},{t_sample:.9f},{lat:.11f},{lon:.11f},{height:.4f},"
        f"{v_n:.4f},{v_e:.4f},{v_u:.4f},{math.degrees(roll):.9f},{math.degrees(pitch):.9f},"
        f"{math.degrees(azimuth):.9f},{status}"
    ).encode("ascii")
    return b"%" + body + b"*%08x\r\n" % novatel_crc32(body)
