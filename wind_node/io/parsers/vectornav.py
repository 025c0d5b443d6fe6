"""VectorNav VN-100/200/300 ASCII output (serial-formats.md §3).

Sentences ``$VNxxx,<fields>*XX\\r\\n``: the checksum is ``*XX`` = 8-bit XOR (as
NMEA) or ``*XXXX`` = CRC-16/XMODEM (poly 0x1021, init 0) over the characters
between ``$`` and ``*`` (vnproglib ``error_detection.cpp``). A literal ``*XX``
(command echo, "skip checking") is accepted only with ``accept_unchecked=True``.

- ``$VNINS`` -> :class:`VnINS` (vnproglib ``Packet::parseVNINS`` field order).
  The status field is kept raw (``status_raw``) and parsed as **hex**
  (``status``; vnproglib uses atoi, the vendor shows a hex bit field [UNCONFIRMED]).
- ``$VNYMR`` -> :class:`VnYMR` (``Packet::parseVNYMR``). Units deg, Gauss, m/s²,
  rad/s on the wire [UNCONFIRMED from vendor text]; records are SI (rad, T).
- ``$VNRRG`` / ``$VNWRG`` / ``$VNERR`` replies: counted ``non_data`` (returned as
  :class:`VnReply` with ``emit_replies=True``).
- other ``$VN...`` async outputs: ``unknown_ids``.

Frames: attitude is yaw/pitch/roll (aerospace ZYX Euler of the sensor body
frame, x forward, y right, z down, relative to local NED); velocities NED;
body vectors in the sensor frame. ``t_sample`` of VNINS is GPS time of week (s).
A value outside its physical range (``wind_node.physics.limits``) is NaN in the record
(``out_of_range``); a GPS week outside it rejects the frame.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from wind_node.io.parsers.framing import (
    LineParser,
    OutOfRange,
    crc16_xmodem,
    fmt_num,
    fnum,
    frad,
    nmea_wrap,
    range_checks,
    xor8,
)
from wind_node.io.parsers.stamping import GPS_WEEK_S, SampleClock
from wind_node.physics.limits import value_in_range

__all__ = ["VectorNavParser", "VnINS", "VnYMR", "VnReply", "encode_vnins", "encode_vnymr", "GAUSS"]

GAUSS = 1e-4  #: tesla per gauss


class VnINS(NamedTuple):
    """$VNINS INS solution."""

    t_rx: float  #: host receive time, s
    t_sample: float  #: GPS time of week, s
    week: int  #: GPS week
    status_raw: str  #: status field as sent
    status: int  #: status parsed as hex (-1 if not hex)
    yaw: float  #: heading, rad
    pitch: float  #: rad
    roll: float  #: rad
    lat: float  #: deg
    lon: float  #: deg
    alt: float  #: m (altitude as the sensor gives it; WGS-84 ellipsoid per VN docs [UNCONFIRMED])
    v_n: float  #: m/s
    v_e: float  #: m/s
    v_d: float  #: m/s
    att_unc: float  #: attitude uncertainty, rad
    pos_unc: float  #: position uncertainty, m
    vel_unc: float  #: velocity uncertainty, m/s


class VnYMR(NamedTuple):
    """$VNYMR yaw/pitch/roll, magnetic, acceleration, angular rate (sensor frame FRD)."""

    t_rx: float
    t_sample: float  #: always NaN (no time in VNYMR)
    yaw: float  #: rad
    pitch: float  #: rad
    roll: float  #: rad
    mag_x: float  #: T
    mag_y: float  #: T
    mag_z: float  #: T
    a_x: float  #: specific force, m/s²
    a_y: float
    a_z: float
    p: float  #: angular rate about x, rad/s
    q: float
    r: float


class VnReply(NamedTuple):
    """Register read/write reply or error (only with ``emit_replies``)."""

    t_rx: float
    command: str  #: "RRG", "WRG" or "ERR"
    fields: tuple  #: the remaining comma-separated fields (str)

    non_data = True  # returned, but not counted as a data frame


class VectorNavParser(LineParser):
    """VectorNav ASCII parser: ``feed(bytes) -> [VnINS | VnYMR | VnReply]``."""

    max_len = 256
    decoders = {"VNINS": "_ins", "VNYMR": "_ymr", "VNRRG": "_reply", "VNWRG": "_reply", "VNERR": "_reply"}

    def __init__(
        self, max_len: int | None = None, accept_unchecked: bool = False, emit_replies: bool = False
    ) -> None:
        super().__init__(max_len)
        self.accept_unchecked = bool(accept_unchecked)
        self.emit_replies = bool(emit_replies)

    @staticmethod
    def make_sample_clock(**kw: float | None) -> SampleClock:
        """SampleClock for GPS time of week."""
        kw.setdefault("wrap_s", GPS_WEEK_S)
        return SampleClock(**kw)

    def _key(self, address: str) -> str:
        return address

    def _verify(self, body: bytes, cs: bytes) -> bool:
        try:
            if len(cs) == 2:
                if cs == b"XX":
                    return self.accept_unchecked
                return int(cs, 16) == xor8(body)
            if len(cs) == 4:
                return int(cs, 16) == crc16_xmodem(body)
        except ValueError:
            pass
        return False

    def _ins(self, f: list[str], t_rx: float):
        if len(f) != 16:
            self.counters["length_errors"] += 1
            return None
        raw = f[3]
        week = int(f[2])
        if not value_in_range("gps_week", week):
            raise OutOfRange("week", week)
        try:
            status = int(raw, 16)
        except ValueError:
            status = -1
        return VnINS(
            t_rx,
            fnum(f[1]),
            week,
            raw,
            status,
            frad(f[4]),
            frad(f[5]),
            frad(f[6]),
            fnum(f[7]),
            fnum(f[8]),
            fnum(f[9]),
            fnum(f[10]),
            fnum(f[11]),
            fnum(f[12]),
            frad(f[13]),
            fnum(f[14]),
            fnum(f[15]),
        )

    def _ymr(self, f: list[str], t_rx: float):
        if len(f) != 13:
            self.counters["length_errors"] += 1
            return None
        return VnYMR(
            t_rx,
            math.nan,
            frad(f[1]),
            frad(f[2]),
            frad(f[3]),
            fnum(f[4]) * GAUSS,
            fnum(f[5]) * GAUSS,
            fnum(f[6]) * GAUSS,
            fnum(f[7]),
            fnum(f[8]),
            fnum(f[9]),
            fnum(f[10]),
            fnum(f[11]),
            fnum(f[12]),
        )

    def _reply(self, f: list[str], t_rx: float):
        self.counters["non_data"] += 1
        return VnReply(t_rx, f[0][2:], tuple(f[1:])) if self.emit_replies else None


range_checks(
    VnINS,
    {
        "yaw": "heading",
        "pitch": "pitch",
        "roll": "roll",
        "lat": "lat",
        "lon": "lon",
        "alt": "alt",
        "v_n": "v_n",
        "v_e": "v_e",
        "v_d": "v_d",
        "att_unc": "sigma_angle",
        "pos_unc": "sigma_length",
        "vel_unc": "sigma_velocity",
    },
)
range_checks(
    VnYMR,
    {
        "yaw": "heading",
        "pitch": "pitch",
        "roll": "roll",
        "mag_x": "mag",
        "mag_y": "mag",
        "mag_z": "mag",
        "a_x": "accel",
        "a_y": "accel",
        "a_z": "accel",
        "p": "p",
        "q": "q",
        "r": "r",
    },
)


# -- encoders ----------------------------------------------------------------------------
def _s(x: float, width: int, decimals: int) -> str:
    """VectorNav style signed fixed width: +013.639."""
    if x != x:
        return ""
    return f"{x:+0{width + 1}.{decimals}f}"


def _u(x: float, decimals: int) -> str:
    """Unsigned, at least 4 characters: 02.5, 0.20."""
    return "" if x != x else f"{x:04.{decimals}f}"


def _sd(x: float, width: int, decimals: int) -> str:
    return _s(math.degrees(x), width, decimals) if x == x else ""


def encode_vnins(
    t_sample: float,
    week: int,
    status: int,
    yaw: float,
    pitch: float,
    roll: float,
    lat: float,
    lon: float,
    alt: float,
    v_n: float,
    v_e: float,
    v_d: float,
    att_unc: float = 0.0,
    pos_unc: float = 0.0,
    vel_unc: float = 0.0,
    crc16: bool = False,
) -> bytes:
    """$VNINS sentence from SI values (units as :class:`VnINS`); status as 4 hex digits.
    Resolution: tow 1 µs, angles 0.001 deg, lat/lon 1e-8 deg, alt/vel 1 mm(/s)."""
    body = ",".join(
        [
            "VNINS",
            fmt_num(t_sample, 6),
            str(int(week)),
            f"{int(status) & 0xFFFF:04X}",
            _sd(yaw, 7, 3),
            _sd(pitch, 7, 3),
            _sd(roll, 7, 3),
            _s(lat, 11, 8),
            _s(lon, 12, 8),
            _s(alt, 9, 3),
            _s(v_n, 7, 3),
            _s(v_e, 7, 3),
            _s(v_d, 7, 3),
            _u(math.degrees(att_unc), 1),
            _u(pos_unc, 1),
            _u(vel_unc, 2),
        ]
    )
    return nmea_wrap(body, crc16=crc16)


def encode_vnymr(
    yaw: float,
    pitch: float,
    roll: float,
    mag_x: float,
    mag_y: float,
    mag_z: float,
    a_x: float,
    a_y: float,
    a_z: float,
    p: float,
    q: float,
    r: float,
    crc16: bool = False,
) -> bytes:
    """$VNYMR sentence from SI values (units as :class:`VnYMR`). Resolution: angles
    0.001 deg, mag 1e-4 G, acc 1e-3 m/s², rates 1e-6 rad/s."""
    body = ",".join(
        [
            "VNYMR",
            _sd(yaw, 7, 3),
            _sd(pitch, 7, 3),
            _sd(roll, 7, 3),
            _s(mag_x / GAUSS, 7, 4),
            _s(mag_y / GAUSS, 7, 4),
            _s(mag_z / GAUSS, 7, 4),
            _s(a_x, 6, 3),
            _s(a_y, 6, 3),
            _s(a_z, 6, 3),
            _s(p, 9, 6),
            _s(q, 9, 6),
            _s(r, 9, 6),
        ]
    )
    return nmea_wrap(body, crc16=crc16)
