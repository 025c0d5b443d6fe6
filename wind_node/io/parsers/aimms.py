"""Aventech AIMMS-20 real-time binary output (second serial port, 19200 8N1).

Frame (serial-formats.md §1.2, manual p.34)::

    SOH=0x01 | ID | ~ID (=255-ID) | N | data[N] (little-endian) | checksum uint16 LE

Checksum: the manual says it covers SOH..last data byte but not the algorithm.
Default ``'sum'`` = ``sum(frame[0:4+N]) & 0xFFFF`` (the AIMMS-30 module's rule,
masked) [CROSS-REF]; alternatives ``'twos_complement'`` (-sum & 0xFFFF) and
``'sum_without_soh'`` (sum(frame[1:4+N]) & 0xFFFF) [UNCONFIRMED] for real
captures that fail: :func:`count_checksum_variants` tells which one a capture
uses. Resync: hunt SOH, require ``~ID``, wait for N+6 bytes, verify, on failure
drop one byte and hunt again.

Packets decoded:

- ID 0 met (§1.3, N = 18) -> :class:`AimmsMet`. Wind N/E as the packet gives
  them (the vector the wind blows **to**: N = ENU y, E = ENU x); direction
  is meteorological (**from**), radians true.
- ID 1 aircraft state -> :class:`AimmsState`, layout from a field table
  (default :data:`AIMMS30_STATE_TABLE`, the AIMMS-30 layout of §1.4, N = 35,
  [CROSS-REF], signs [UNCONFIRMED]). N must equal the table size, else
  ``length_errors``.
- other IDs: ``unknown_ids`` (or :class:`AimmsUnknown` records with
  ``emit_unknown=True``).

A value outside its physical range (``wind_node.physics.limits``) is NaN in the record and
counted ``out_of_range``. The UTC is whole seconds (1 s resolution at up to 20 Hz): stamp with
``SampleClock(wrap_s=86400, resolution_s=1)`` (:meth:`AimmsParser.make_sample_clock`).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from typing import NamedTuple

from wind_node.io.parsers.framing import StreamParser, range_checks
from wind_node.io.parsers.stamping import UTC_DAY_S, SampleClock
from wind_node.physics.constants import DEG as _DEG
from wind_node.physics.constants import T0_C

__all__ = [
    "AimmsParser",
    "AimmsMet",
    "AimmsState",
    "AimmsUnknown",
    "AIMMS30_STATE_TABLE",
    "CHECKSUM_VARIANTS",
    "aimms_checksum",
    "encode_frame",
    "encode_met",
    "encode_state",
    "count_checksum_variants",
    "MET_ID",
    "STATE_ID",
    "STATUS_WIND_VALID",
    "STATUS_PURGE_ON",
    "STATUS_GPS_GOOD",
]

SOH = 0x01
MET_ID = 0
STATE_ID = 1
MET_LEN = 18
CHECKSUM_VARIANTS = ("sum", "twos_complement", "sum_without_soh")

STATUS_WIND_VALID = 0x01
STATUS_PURGE_ON = 0x02
STATUS_GPS_GOOD = 0x04

_MET = struct.Struct("<BBBhHHhhhHB")
assert _MET.size == MET_LEN


class AimmsMet(NamedTuple):
    """Met packet (ID 0). SI units; resolution in brackets."""

    t_rx: float  #: host receive time, s
    t_sample: float  #: UTC seconds of day, whole seconds (h*3600+m*60+s)
    temperature: float  #: air temperature, K [0.01 K]
    rh: float  #: relative humidity, 0..1 [0.001]
    p_static: float  #: static pressure, Pa [2 Pa]
    wind_n: float  #: wind vector north component (toward), m/s [0.01]
    wind_e: float  #: wind vector east component (toward), m/s [0.01]
    wind_speed: float  #: 20-point moving average, m/s [0.01]
    wind_dir: float  #: direction the wind blows FROM, rad true [1e-4 deg]
    status: int  #: raw status byte

    @property
    def wind_valid(self) -> bool:
        return bool(self.status & STATUS_WIND_VALID)

    @property
    def purge_on(self) -> bool:
        return bool(self.status & STATUS_PURGE_ON)

    @property
    def gps_good(self) -> bool:
        return bool(self.status & STATUS_GPS_GOOD)


class AimmsState(NamedTuple):
    """Aircraft-state packet (ID 1). Fields absent from the layout table are NaN.
    Frames/signs as the packet gives them ([UNCONFIRMED] for the AIMMS-20)."""

    t_rx: float  #: host receive time, s
    t_sample: float  #: UTC seconds of day, whole seconds
    lat: float = math.nan  #: deg
    lon: float = math.nan  #: deg
    alt: float = math.nan  #: m
    v_n: float = math.nan  #: ground velocity north, m/s
    v_e: float = math.nan  #: ground velocity east, m/s
    v_d: float = math.nan  #: ground velocity down, m/s
    roll: float = math.nan  #: rad
    pitch: float = math.nan  #: rad
    heading: float = math.nan  #: yaw/heading, rad
    tas: float = math.nan  #: true airspeed, m/s
    w_wind: float = math.nan  #: vertical wind, m/s (sign unconfirmed)
    sideslip: float = math.nan  #: rad
    aoa_ratio: float = math.nan  #: AoA differential pressure ratio (non-dim.)
    sideslip_ratio: float = math.nan  #: sideslip differential pressure ratio (non-dim.)


class AimmsUnknown(NamedTuple):
    """A valid frame of an ID without a decoder (only with ``emit_unknown``)."""

    t_rx: float
    packet_id: int
    payload: bytes


# Field table: (name, struct code, scale); SI value = raw * scale. Names must be
# AimmsState fields, "utc_hour"/"utc_minute"/"utc_second", or "" (skipped bytes).
StateTable = Sequence[tuple[str, str, float]]

#: AIMMS-30 ``_PositionData`` layout (serial-formats.md §1.4), N = 35.
AIMMS30_STATE_TABLE: tuple[tuple[str, str, float], ...] = (
    ("utc_hour", "B", 1.0),
    ("utc_minute", "B", 1.0),
    ("utc_second", "B", 1.0),
    ("lat", "f", 1.0),
    ("lon", "f", 1.0),
    ("alt", "h", 1.0),
    ("v_n", "h", 0.01),
    ("v_e", "h", 0.01),
    ("v_d", "h", 0.01),
    ("roll", "h", 0.01 * _DEG),
    ("pitch", "h", 0.01 * _DEG),
    ("heading", "h", 0.02 * _DEG),
    ("tas", "h", 0.01),
    ("w_wind", "h", 0.01),
    ("sideslip", "h", 0.01 * _DEG),
    ("aoa_ratio", "h", 1e-4),
    ("sideslip_ratio", "h", 1e-4),
)

_UTC_NAMES = ("utc_hour", "utc_minute", "utc_second")
_VALUE_CODES = "bBhHiIqQfd"


class _Layout:
    """Compiled state field table."""

    def __init__(self, table: StateTable) -> None:
        names = []
        codes = []
        scales = []
        allowed = set(AimmsState._fields) - {"t_rx", "t_sample"}
        seen = set()
        for entry in table:
            try:
                name, code, scale = entry
            except (TypeError, ValueError):
                raise ValueError(
                    f"state table entry must be (name, struct code, scale), got {entry!r}"
                ) from None
            if name and name not in allowed and name not in _UTC_NAMES:
                raise ValueError(
                    f"unknown state field {name!r}; allowed: {sorted(allowed) + list(_UTC_NAMES)}"
                )
            if name and name in seen:
                raise ValueError(f"state field {name!r} appears twice")
            seen.add(name)
            try:
                struct.calcsize("<" + code)
            except struct.error:
                raise ValueError(f"bad struct code {code!r} for state field {name!r}") from None
            if name and code not in _VALUE_CODES:
                raise ValueError(f"struct code {code!r} of {name!r} must be one of {_VALUE_CODES!r}")
            names.append(name)
            codes.append(code)
            scales.append(float(scale))
        self.names = tuple(names)
        self.codes = tuple(codes)
        self.scales = tuple(scales)
        # Skipped fields ("" name) are read as pad bytes.
        fmt = "<" + "".join(f"{struct.calcsize('<' + c)}x" if not n else c for n, c in zip(names, codes))
        self.struct = struct.Struct(fmt)
        self.size = self.struct.size
        if self.size > 255:
            raise ValueError(f"state table is {self.size} bytes, more than a frame holds (255)")
        self.value_names = tuple(n for n in names if n)
        self.value_scales = tuple(s for n, s in zip(names, scales) if n)
        self.value_codes = tuple(c for n, c in zip(names, codes) if n)


def aimms_checksum(frame_head: bytes, variant: str = "sum") -> int:
    """Checksum of SOH..last data byte (``frame[0:4+N]``) for ``variant``."""
    if variant == "sum":
        return sum(frame_head) & 0xFFFF
    if variant == "twos_complement":
        return -sum(frame_head) & 0xFFFF
    if variant == "sum_without_soh":
        return sum(frame_head[1:]) & 0xFFFF
    raise ValueError(f"unknown AIMMS checksum variant {variant!r}; one of {CHECKSUM_VARIANTS}")


def encode_frame(packet_id: int, payload: bytes, variant: str = "sum") -> bytes:
    """Frame ``payload`` as packet ``packet_id`` (0..255, payload <= 255 bytes)."""
    if not 0 <= packet_id <= 255:
        raise ValueError(f"packet id must be 0..255, got {packet_id}")
    if len(payload) > 255:
        raise ValueError(f"payload of {len(payload)} bytes exceeds 255")
    head = bytes((SOH, packet_id, 255 - packet_id, len(payload))) + bytes(payload)
    return head + struct.pack("<H", aimms_checksum(head, variant))


def _hms(utc_s: float) -> tuple[int, int, int]:
    if not 0 <= utc_s < UTC_DAY_S:
        raise ValueError(f"UTC seconds of day must be in [0, 86400), got {utc_s}")
    t = int(utc_s)
    return t // 3600, (t // 60) % 60, t % 60


def _q(x: float, scale: float, code: str, name: str) -> int:
    """Quantise a physical value to the raw integer of a field (ValueError if it
    does not fit)."""
    if x != x or math.isinf(x):
        raise ValueError(f"{name} = {x} cannot be encoded")
    raw = round(x / scale)
    bits = 8 * struct.calcsize(code)
    lo, hi = (0, (1 << bits) - 1) if code.isupper() else (-(1 << (bits - 1)), (1 << (bits - 1)) - 1)
    if not lo <= raw <= hi:
        raise ValueError(f"{name} = {x} out of range for its field ({lo * scale}..{hi * scale})")
    return raw


def encode_met(
    utc_s: float,
    temperature: float,
    rh: float,
    p_static: float,
    wind_n: float,
    wind_e: float,
    wind_speed: float | None = None,
    wind_dir: float | None = None,
    status: int = STATUS_WIND_VALID | STATUS_GPS_GOOD,
    variant: str = "sum",
) -> bytes:
    """Met packet frame from SI values (units as :class:`AimmsMet`; speed and
    direction default to those of the N/E vector)."""
    if wind_speed is None:
        wind_speed = math.hypot(wind_n, wind_e)
    if wind_dir is None:  # from-direction of a to-vector
        wind_dir = math.atan2(-wind_e, -wind_n) % (2 * math.pi)
    h, m, s = _hms(utc_s)
    dir_raw = _q(math.degrees(wind_dir), 0.01, "H", "wind_dir")
    payload = _MET.pack(
        h,
        m,
        s,
        _q(temperature - T0_C, 0.01, "h", "temperature"),
        _q(rh, 0.001, "H", "rh"),
        _q(p_static, 2.0, "H", "p_static"),
        _q(wind_n, 0.01, "h", "wind_n"),
        _q(wind_e, 0.01, "h", "wind_e"),
        _q(wind_speed, 0.01, "h", "wind_speed"),
        dir_raw % 36000,
        int(status) & 0xFF,
    )
    return encode_frame(MET_ID, payload, variant)


def encode_state(
    utc_s: float,
    table: StateTable = AIMMS30_STATE_TABLE,
    variant: str = "sum",
    **values: float,
) -> bytes:
    """Aircraft-state frame from SI values (names/units of :class:`AimmsState`).
    Fields of the table not given are encoded as 0."""
    layout = table if isinstance(table, _Layout) else _Layout(table)
    h, m, s = _hms(utc_s)
    utc = {"utc_hour": h, "utc_minute": m, "utc_second": s}
    unknown = set(values) - set(layout.value_names)
    if unknown:
        raise ValueError(f"fields not in the state table: {sorted(unknown)}")
    raw = []
    for name, code, scale in zip(layout.value_names, layout.value_codes, layout.value_scales):
        if name in utc:
            raw.append(utc[name])
        elif code in "fd":
            raw.append(float(values.get(name, 0.0)) / scale)
        else:
            raw.append(_q(float(values.get(name, 0.0)), scale, code, name))
    return encode_frame(STATE_ID, layout.struct.pack(*raw), variant)


class AimmsParser(StreamParser):
    """AIMMS-20 frame parser: ``feed(bytes) -> [AimmsMet | AimmsState | AimmsUnknown]``.

    ``checksum`` one of :data:`CHECKSUM_VARIANTS`; ``state_table`` the ID 1
    layout; ``emit_unknown`` emits valid frames of other IDs as raw records.
    """

    sync = b"\x01"

    def __init__(
        self,
        checksum: str = "sum",
        state_table: StateTable = AIMMS30_STATE_TABLE,
        emit_unknown: bool = False,
    ) -> None:
        if checksum not in CHECKSUM_VARIANTS:
            raise ValueError(f"unknown AIMMS checksum variant {checksum!r}; one of {CHECKSUM_VARIANTS}")
        super().__init__()
        self.checksum = checksum
        self.layout = _Layout(state_table)
        self.emit_unknown = bool(emit_unknown)
        self._cs_skip = 1 if checksum == "sum_without_soh" else 0
        self._cs_neg = checksum == "twos_complement"

    @staticmethod
    def make_sample_clock(**kw: float | None) -> SampleClock:
        """SampleClock for the AIMMS whole-second UTC."""
        kw.setdefault("wrap_s", UTC_DAY_S)
        kw.setdefault("resolution_s", 1.0)
        return SampleClock(**kw)

    def _scan(self, buf: bytearray, out: list, t_rx: float) -> None:
        c = self.counters
        n = len(buf)
        skip = self._cs_skip
        neg = self._cs_neg
        while True:
            pos = self._pos
            i = buf.find(b"\x01", pos)
            if i < 0:
                c["resync_bytes"] += n - pos
                self._pos = n
                return
            if i > pos:
                c["resync_bytes"] += i - pos
                self._pos = pos = i
            if n - pos < 4:
                return
            pid = buf[pos + 1]
            if buf[pos + 2] != 255 - pid:
                c["resync_bytes"] += 1
                self._pos = pos + 1
                continue
            ln = buf[pos + 3]
            end = pos + ln + 6
            if end > n:
                return
            cs = sum(buf[pos + skip : end - 2]) & 0xFFFF
            if neg:
                cs = -cs & 0xFFFF
            if cs != buf[end - 2] | (buf[end - 1] << 8):
                c["checksum_errors"] += 1
                c["resync_bytes"] += 1
                self._pos = pos + 1
                continue
            self._pos = end
            self._decode(pid, ln, buf, pos + 4, out, t_rx)

    def _decode(self, pid: int, ln: int, buf: bytearray, off: int, out: list, t_rx: float) -> None:
        c = self.counters
        if pid == MET_ID:
            if ln != MET_LEN:
                c["length_errors"] += 1
                return
            h, m, s, t, rh, p, wn, we, ws, wd, st = _MET.unpack_from(buf, off)
            if h > 23 or m > 59 or s > 60:
                c["parse_errors"] += 1
                return
            rec = AimmsMet(
                t_rx,
                float(h * 3600 + m * 60 + s),
                t / 100.0 + T0_C,
                rh / 1000.0,
                p * 2.0,
                wn / 100.0,
                we / 100.0,
                ws / 100.0,
                math.radians(wd / 100.0),
                st,
            )
        elif pid == STATE_ID:
            lay = self.layout
            if ln != lay.size:
                c["length_errors"] += 1
                return
            vals = dict(
                zip(
                    lay.value_names,
                    (r * k for r, k in zip(lay.struct.unpack_from(buf, off), lay.value_scales)),
                )
            )
            h = vals.pop("utc_hour", 0)
            m = vals.pop("utc_minute", 0)
            s = vals.pop("utc_second", 0)
            if h > 23 or m > 59 or s > 60:
                c["parse_errors"] += 1
                return
            rec = AimmsState(t_rx, float(h * 3600 + m * 60 + s), **vals)
        else:
            c["unknown_ids"] += 1
            if self.emit_unknown:
                out.append(AimmsUnknown(t_rx, pid, bytes(buf[off : off + ln])))
            return
        c["frames_ok"] += 1
        out.append(self._ranged(rec))


range_checks(
    AimmsMet,
    {
        "temperature": "T_air",
        "rh": "rh",
        "p_static": "p_si",
        "wind_n": "wind",
        "wind_e": "wind",
        "wind_speed": "wind_speed",
        "wind_dir": "heading",
    },
)
range_checks(
    AimmsState,
    {
        "lat": "lat",
        "lon": "lon",
        "alt": "alt",
        "v_n": "v_n",
        "v_e": "v_e",
        "v_d": "v_d",
        "roll": "roll",
        "pitch": "pitch",
        "heading": "heading",
        "tas": "tas",
        "w_wind": "w_wind",
        "sideslip": "flow_angle",
        "aoa_ratio": "dp_ratio",
        "sideslip_ratio": "dp_ratio",
    },
)


def count_checksum_variants(data: bytes) -> dict[str, int]:
    """Frames passing each checksum variant in a raw byte stream (e.g. a capture),
    to find which algorithm a real AIMMS uses."""
    result = {}
    for v in CHECKSUM_VARIANTS:
        p = AimmsParser(checksum=v, emit_unknown=True)
        p.feed(data, 0.0)
        result[v] = p.counters["frames_ok"] + p.counters["unknown_ids"] + p.counters["length_errors"]
    return result
