"""NMEA 0183 sentences from GNSS receivers / INS (serial-formats.md §2).

Framing ``$<address>,<fields>*hh\\r\\n``; ``hh`` = XOR of the characters between
``$`` and ``*`` (two hex digits). A line without a checksum is invalid
(``checksum_errors``), as in nmea_navsat_driver. Maximum length: NMEA says 82
characters, but receivers exceed it (the NOAA RHB GGA sample of §6 is 86 with CR LF), so
the default is 128 (``max_len``).

Decoded, independent of the talker (GP, GN, GL, IN, HE, HC, ...):

- GGA -> :class:`NmeaGGA` (position; ellipsoidal height = MSL altitude + geoid separation; a GGA
  without the separation field (e.g. OxTS RT) takes ``geoid_separation_m`` (default 0: the MSL
  altitude is carried as the height, ``undulation_assumed`` set, counted ``no_geoid_separation``)
- RMC -> :class:`NmeaRMC` (time, position, course and speed over ground, date)
- VTG -> :class:`NmeaVTG` (course/speed over ground; the short form ``$GPVTG,,T,,M,0.00,N`` of a
  receiver at rest decodes to speed 0 and course NaN)
- ZDA -> :class:`NmeaZDA` (UTC time and date)
- HDT -> :class:`NmeaHDT` (true heading, e.g. dual-antenna moving baseline)
- HDG -> :class:`NmeaHDG` (magnetic sensor heading, deviation, variation; true heading =
  sensor heading + deviation + variation (east positive), NaN when the variation is empty)
- GST -> :class:`NmeaGST` (position error statistics)
- PASHR (NovAtel/Trimble roll-pitch form) -> :class:`NmeaPASHR`
- PASHR,ATT (Ashtech/Spectra attitude, ProFlex 800 reference manual p.514)
  -> :class:`NmeaPashrAtt`; other ``$PASHR,<word>`` replies count ``unknown_ids``.

Other sentences (GSA, GSV, GLL, ...) count ``unknown_ids``. Empty fields decode to
NaN (ints to -1). Angles in radians, heights m, speeds m/s, lat/lon deg. A value outside its
physical range (``wind_node.physics.limits``) is NaN in the record and counted ``out_of_range``.
``t_sample`` is UTC seconds of day (PASHR,ATT: GPS seconds of week); stamp
with :meth:`NmeaParser.make_sample_clock`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from wind_node.io.parsers.framing import NAN, LineParser, fmt_num, fnum, frad, inum, nmea_wrap, range_checks
from wind_node.io.parsers.stamping import GPS_WEEK_S, UTC_DAY_S, SampleClock
from wind_node.physics.limits import value_in_range

__all__ = [
    "NmeaParser",
    "NmeaGGA",
    "NmeaVTG",
    "NmeaHDT",
    "NmeaHDG",
    "NmeaRMC",
    "NmeaZDA",
    "NmeaGST",
    "NmeaPASHR",
    "NmeaPashrAtt",
    "encode_gga",
    "encode_vtg",
    "encode_hdt",
    "encode_hdg",
    "encode_gst",
    "encode_pashr",
    "parse_utc",
    "KNOT",
]

KNOT = 1852.0 / 3600.0  #: m/s per knot


class NmeaGGA(NamedTuple):
    """GGA fix. Position of the antenna (or INS reference point)."""

    t_rx: float  #: host receive time, s
    t_sample: float  #: UTC seconds of day, s
    talker: str  #: e.g. "GP", "GN", "IN"
    lat: float  #: deg, + north
    lon: float  #: deg, + east
    alt: float  #: ellipsoidal height, m (= alt_msl + undulation; NaN if either missing)
    alt_msl: float  #: antenna altitude above mean sea level (geoid), m
    undulation: float  #: geoid separation (geoid - ellipsoid), m
    quality: int  #: 0 invalid, 1 SPS, 2 DGPS, 4 RTK fixed, 5 RTK float, 6 DR, ... (-1 empty)
    n_sat: int  #: satellites used (-1 empty)
    hdop: float  #: horizontal dilution of precision
    age: float  #: age of differential corrections, s
    station: str  #: differential reference station ID ("" if none)
    undulation_assumed: bool = False  #: the sentence had no geoid separation: ``undulation`` is the parser's


class NmeaRMC(NamedTuple):
    """RMC recommended minimum data: time, position, course and speed over ground."""

    t_rx: float
    t_sample: float  #: UTC seconds of day
    talker: str
    valid: bool  #: status "A" (a "V" sentence's values are not a fix)
    lat: float  #: deg
    lon: float  #: deg
    speed: float  #: speed over ground, m/s
    course: float  #: course over ground, true, rad [0, 2pi)
    date: str  #: ddmmyy as sent ("" if empty)
    magvar: float  #: magnetic variation, rad, east positive


class NmeaVTG(NamedTuple):
    """VTG course and speed over ground."""

    t_rx: float
    t_sample: float  #: always NaN (VTG has no time)
    talker: str
    course: float  #: course over ground, true, rad [0, 2pi)
    course_mag: float  #: course over ground, magnetic, rad
    speed: float  #: speed over ground, m/s (from knots; from km/h if knots empty)
    mode: str  #: A autonomous, D differential, E estimated, N not valid ("" if absent)


class NmeaZDA(NamedTuple):
    """ZDA UTC time and date."""

    t_rx: float
    t_sample: float  #: UTC seconds of day
    talker: str
    day: int  #: -1 empty
    month: int
    year: int


class NmeaHDT(NamedTuple):
    """HDT true heading."""

    t_rx: float
    t_sample: float  #: always NaN
    talker: str
    heading: float  #: rad from true north, clockwise


class NmeaHDG(NamedTuple):
    """HDG magnetic heading with deviation and variation (a magnetic compass or a gyro talker)."""

    t_rx: float
    t_sample: float  #: always NaN
    talker: str
    heading_sensor: float  #: magnetic sensor heading, rad
    deviation: float  #: rad, east positive (an empty field: 0, the sensor is compensated)
    variation: float  #: rad, east positive (NaN if empty)
    heading: float  #: true heading, rad [0, 2pi): sensor + deviation + variation; NaN without variation


class NmeaGST(NamedTuple):
    """GST pseudorange error statistics (1-sigma, m)."""

    t_rx: float
    t_sample: float  #: UTC seconds of day
    talker: str
    rms: float  #: RMS of the pseudorange residuals, m
    semi_major: float  #: error ellipse semi-major axis sigma, m
    semi_minor: float  #: error ellipse semi-minor axis sigma, m
    orientation: float  #: semi-major axis orientation, rad from true north
    lat_sigma: float  #: m
    lon_sigma: float  #: m
    alt_sigma: float  #: m


class NmeaPASHR(NamedTuple):
    """PASHR attitude (NovAtel OEM7 / Trimble form). Roll/pitch signs as the
    vendor sends them ([UNCONFIRMED], vary by vendor)."""

    t_rx: float
    t_sample: float  #: UTC seconds of day
    heading: float  #: rad
    heading_true: bool  #: field 3 == "T"
    roll: float  #: rad
    pitch: float  #: rad
    heave: float  #: m (NaN on Trimble: reserved)
    roll_sigma: float  #: rad
    pitch_sigma: float  #: rad
    heading_sigma: float  #: rad
    gnss_quality: int  #: -1 empty
    ins_status: int  #: -1 absent (NovAtel firmware < 7.03)


class NmeaPashrAtt(NamedTuple):
    """Ashtech ``$PASHR,ATT`` attitude (GPS seconds of week, not UTC)."""

    t_rx: float
    t_sample: float  #: GPS seconds of week
    heading: float  #: true heading, rad
    pitch: float  #: rad
    roll: float  #: rad
    mrms: float  #: carrier measurement RMS error, m
    brms: float  #: baseline RMS error, m
    reset: int  #: 0 fixed/good, > 0 float or reacquired (-1 empty)


def parse_utc(s: str) -> float:
    """``hhmmss[.sss]`` -> seconds of day; empty -> NaN."""
    if not s:
        return NAN
    if len(s) < 6 or not s[:6].isdigit():
        raise ValueError(f"bad UTC field {s!r}")
    h = int(s[0:2])
    m = int(s[2:4])
    sec = float(s[4:])
    if h > 23 or m > 59 or not 0.0 <= sec < 61.0:
        raise ValueError(f"bad UTC field {s!r}")
    return h * 3600 + m * 60 + sec


def _latlon(v: str, hemi: str, neg: str, pos: str) -> float:
    if not v:
        return NAN
    dot = v.find(".")
    if dot < 0:
        dot = len(v)
    if dot < 3:
        raise ValueError(f"bad lat/lon field {v!r}")
    deg = int(v[: dot - 2])
    minutes = float(v[dot - 2 :])
    if not 0.0 <= minutes < 60.0:
        raise ValueError(f"bad minutes in {v!r}")
    x = deg + minutes / 60.0
    if hemi == neg:
        return -x
    if hemi == pos:
        return x
    raise ValueError(f"bad hemisphere {hemi!r}")


def _wrap(x: float) -> float:
    """An angle into [0, 2pi); an impossible one (beyond +-360 deg) is left for the range check."""
    return x % (2 * math.pi) if abs(x) <= 2 * math.pi else x


def _signed(v: str, hemi: str) -> float:
    """A deviation or variation field (deg) with its E/W letter -> rad, east positive."""
    x = frad(v)
    if hemi == "W":
        return -x
    if hemi in ("E", ""):
        return x
    raise ValueError(f"bad E/W letter {hemi!r}")


class NmeaParser(LineParser):
    """NMEA 0183 parser: ``feed(bytes) -> [NmeaGGA | NmeaVTG | NmeaHDT | NmeaGST | NmeaPASHR | NmeaPashrAtt]``."""

    max_len = 128
    decoders = {
        "GGA": "_gga",
        "RMC": "_rmc",
        "ZDA": "_zda",
        "VTG": "_vtg",
        "HDT": "_hdt",
        "HDG": "_hdg",
        "GST": "_gst",
        "PASHR": "_pashr",
    }
    extra_counters = ("no_geoid_separation",)

    def __init__(self, max_len: int | None = None, geoid_separation_m: float = 0.0) -> None:
        """``geoid_separation_m``: the geoid separation (geoid - ellipsoid, m) used for a GGA
        whose separation field is empty (0: its MSL altitude is carried as the height)."""
        super().__init__(max_len)
        g = float(geoid_separation_m)
        if not abs(g) <= 150.0:
            raise ValueError(f"geoid_separation_m must be within +-150 m, got {geoid_separation_m}")
        self.geoid_separation_m = g

    @staticmethod
    def make_sample_clock(week_seconds: bool = False, **kw: float | None) -> SampleClock:
        """SampleClock for UTC seconds of day (wraps at midnight), or with
        ``week_seconds`` for GPS seconds of week (NmeaPashrAtt: use its own clock)."""
        kw.setdefault("wrap_s", GPS_WEEK_S if week_seconds else UTC_DAY_S)
        return SampleClock(**kw)

    def _gga(self, f: list[str], t_rx: float):
        if len(f) < 12:
            raise ValueError("GGA needs at least 11 fields")
        f = f + [""] * (15 - len(f))  # age and station are often omitted
        alt_msl = fnum(f[9])
        und = fnum(f[11])
        assumed = not f[11]
        if assumed:
            und = self.geoid_separation_m
            if f[9]:
                self.counters["no_geoid_separation"] += 1
        lat = _latlon(f[2], f[3], "S", "N")
        lon = _latlon(f[4], f[5], "W", "E")
        # the height from in-range parts only: an impossible separation (500 m) or MSL altitude
        # is NaN in the record (range_checks) and must not move the sum that passes its own check
        ok = value_in_range("geoid_separation", und) and value_in_range("alt", alt_msl)
        return NmeaGGA(
            t_rx,
            parse_utc(f[1]),
            f[0][:2],
            lat,
            lon,
            alt_msl + und if ok else math.nan,
            alt_msl,
            und,
            inum(f[6]),
            inum(f[7]),
            fnum(f[8]),
            fnum(f[13]),
            f[14],
            assumed,
        )

    def _rmc(self, f: list[str], t_rx: float):
        if len(f) < 10:
            raise ValueError("RMC needs 9 fields")
        if f[2] not in ("A", "V", ""):
            raise ValueError(f"bad RMC status {f[2]!r}")
        var = frad(f[10]) if len(f) > 10 else NAN
        if len(f) > 11 and f[11] == "W":
            var = -var
        return NmeaRMC(
            t_rx,
            parse_utc(f[1]),
            f[0][:2],
            f[2] == "A",
            _latlon(f[3], f[4], "S", "N"),
            _latlon(f[5], f[6], "W", "E"),
            fnum(f[7]) * KNOT,
            _wrap(frad(f[8])),
            f[9],
            var,
        )

    def _zda(self, f: list[str], t_rx: float):
        if len(f) < 5:
            raise ValueError("ZDA needs 4 fields")
        day, month, year = inum(f[2]), inum(f[3]), inum(f[4])
        if not (day == -1 or 1 <= day <= 31) or not (month == -1 or 1 <= month <= 12):
            raise ValueError(f"bad ZDA date {f[2:5]!r}")
        return NmeaZDA(t_rx, parse_utc(f[1]), f[0][:2], day, month, year)

    def _vtg(self, f: list[str], t_rx: float):
        # NMEA 2.3 has 9 fields; older receivers end after the knots (7): "$GPVTG,,T,,M,0.00,N"
        if len(f) < 7:
            raise ValueError("VTG needs at least 6 fields")
        f = f + [""] * (10 - len(f))
        if f[5]:
            speed = float(f[5]) * KNOT
        elif f[7]:
            speed = float(f[7]) / 3.6
        else:
            speed = NAN
        return NmeaVTG(t_rx, NAN, f[0][:2], _wrap(frad(f[1])), frad(f[3]), speed, f[9])

    def _hdt(self, f: list[str], t_rx: float):
        if len(f) < 2:
            raise ValueError("HDT needs a heading")
        return NmeaHDT(t_rx, NAN, f[0][:2], frad(f[1]))

    def _hdg(self, f: list[str], t_rx: float):
        if len(f) < 6:
            raise ValueError("HDG needs 5 fields")
        sensor = frad(f[1])
        dev = _signed(f[2], f[3]) if f[2] else 0.0
        var = _signed(f[4], f[5])
        true = NAN
        lim = 2 * math.pi
        if abs(sensor) <= lim and abs(dev) <= lim and abs(var) <= lim:  # else the checks reject them
            true = (sensor + dev + var) % lim
        return NmeaHDG(t_rx, NAN, f[0][:2], sensor, dev, var, true)

    def _gst(self, f: list[str], t_rx: float):
        if len(f) < 9:
            raise ValueError("GST needs 8 fields")
        return NmeaGST(
            t_rx,
            parse_utc(f[1]),
            f[0][:2],
            fnum(f[2]),
            fnum(f[3]),
            fnum(f[4]),
            frad(f[5]),
            fnum(f[6]),
            fnum(f[7]),
            fnum(f[8]),
        )

    def _pashr(self, f: list[str], t_rx: float):
        if len(f) > 1 and f[1][:1].isalpha():  # Ashtech "$PASHR,<word>,..." replies
            if f[1] == "ATT":
                if len(f) < 8:
                    raise ValueError("PASHR,ATT needs 7 fields")
                return NmeaPashrAtt(
                    t_rx,
                    fnum(f[2]),
                    frad(f[3]),
                    frad(f[4]),
                    frad(f[5]),
                    fnum(f[6]),
                    fnum(f[7]),
                    inum(f[8]) if len(f) > 8 else -1,
                )
            self.counters["unknown_ids"] += 1
            return None
        if len(f) < 11:
            raise ValueError("PASHR needs 10 fields")
        return NmeaPASHR(
            t_rx,
            parse_utc(f[1]),
            frad(f[2]),
            f[3] == "T",
            frad(f[4]),
            frad(f[5]),
            fnum(f[6]),
            frad(f[7]),
            frad(f[8]),
            frad(f[9]),
            inum(f[10]),
            inum(f[11]) if len(f) > 11 else -1,
        )


# Physical ranges of the decoded values (wind_node.physics.limits): out of range -> NaN, counted.
range_checks(
    NmeaGGA,
    {
        "lat": "lat",
        "lon": "lon",
        "alt": "alt",
        "alt_msl": "alt",
        "undulation": "geoid_separation",
        "hdop": "dop",
    },
)
range_checks(NmeaRMC, {"lat": "lat", "lon": "lon", "speed": "speed", "course": "course", "magvar": "heading"})
range_checks(NmeaVTG, {"course": "course", "course_mag": "course", "speed": "speed"})
range_checks(NmeaHDT, {"heading": "heading"})
range_checks(NmeaHDG, {"heading_sensor": "heading", "deviation": "heading", "variation": "heading"})
range_checks(
    NmeaGST,
    {
        "rms": "sigma_length",
        "semi_major": "sigma_length",
        "semi_minor": "sigma_length",
        "orientation": "course",
        "lat_sigma": "sigma_length",
        "lon_sigma": "sigma_length",
        "alt_sigma": "sigma_length",
    },
)
range_checks(
    NmeaPASHR,
    {
        "heading": "heading",
        "roll": "roll",
        "pitch": "pitch",
        "heave": "heave",
        "roll_sigma": "sigma_angle",
        "pitch_sigma": "sigma_angle",
        "heading_sigma": "sigma_angle",
    },
)
range_checks(
    NmeaPashrAtt,
    {"heading": "heading", "pitch": "pitch", "roll": "roll", "mrms": "sigma_length", "brms": "sigma_length"},
)


# -- encoders ----------------------------------------------------------------------------
def fmt_utc(t: float, decimals: int = 2) -> str:
    """Seconds of day -> ``hhmmss.ss`` (wrapped into [0, 86400))."""
    if t != t:
        return ""
    q = round(t % UTC_DAY_S, decimals)
    if q >= UTC_DAY_S:
        q = 0.0
    h = int(q // 3600)
    m = int(q // 60) % 60
    s = q - 3600 * h - 60 * m
    w = 3 + decimals if decimals else 2
    return f"{h:02d}{m:02d}{s:0{w}.{decimals}f}"


def _fmt_latlon(x: float, deg_digits: int, hemis: str, decimals: int) -> tuple[str, str]:
    if x != x:
        return "", ""
    a = abs(x)
    # Round in minutes first so 59.9999995 does not print as 60.
    total_min = round(a * 60.0, decimals)
    deg = int(total_min // 60)
    minutes = total_min - 60 * deg
    return f"{deg:0{deg_digits}d}{minutes:0{3 + decimals}.{decimals}f}", hemis[1] if x < 0 else hemis[0]


def _deg(x: float, decimals: int) -> str:
    return fmt_num(math.degrees(x), decimals) if x == x else ""


def encode_gga(
    t_sample: float,
    lat: float,
    lon: float,
    alt: float,
    undulation: float = 0.0,
    quality: int = 1,
    n_sat: int = 10,
    hdop: float = 1.0,
    age: float = NAN,
    station: str = "",
    talker: str = "GP",
    latlon_decimals: int = 8,
) -> bytes:
    """GGA sentence; ``alt`` ellipsoidal (m), written as MSL = alt - undulation."""
    la, ns = _fmt_latlon(lat, 2, "NS", latlon_decimals)
    lo, ew = _fmt_latlon(lon, 3, "EW", latlon_decimals)
    body = ",".join(
        [
            f"{talker}GGA",
            fmt_utc(t_sample),
            la,
            ns,
            lo,
            ew,
            str(int(quality)),
            f"{int(n_sat):02d}",
            fmt_num(hdop, 1),
            fmt_num(alt - undulation, 3),
            "M",
            fmt_num(undulation, 3),
            "M",
            fmt_num(age, 1),
            station,
        ]
    )
    return nmea_wrap(body)


def encode_vtg(
    course: float, speed: float, course_mag: float = NAN, mode: str = "A", talker: str = "GP"
) -> bytes:
    """VTG sentence: course (rad true), speed (m/s)."""
    body = ",".join(
        [
            f"{talker}VTG",
            _deg(course % (2 * math.pi), 2),
            "T",
            _deg(course_mag, 2),
            "M",
            fmt_num(speed / KNOT, 3),
            "N",
            fmt_num(speed * 3.6, 3),
            "K",
            mode,
        ]
    )
    return nmea_wrap(body)


def encode_hdt(heading: float, talker: str = "GP") -> bytes:
    """HDT sentence: heading (rad true), 0.01 deg resolution."""
    return nmea_wrap(f"{talker}HDT,{_deg(heading % (2 * math.pi), 2)},T")


def encode_hdg(
    heading_sensor: float, deviation: float = NAN, variation: float = NAN, talker: str = "HC"
) -> bytes:
    """HDG sentence: magnetic sensor heading, deviation and variation (rad, east positive; NaN
    = empty field), 0.1 deg resolution."""

    def ew(x: float) -> tuple[str, str]:
        return ("", "") if x != x else (f"{abs(math.degrees(x)):.1f}", "E" if x >= 0 else "W")

    d, dh = ew(deviation)
    v, vh = ew(variation)
    return nmea_wrap(f"{talker}HDG,{_deg(heading_sensor % (2 * math.pi), 1)},{d},{dh},{v},{vh}")


def encode_gst(
    t_sample: float,
    rms: float,
    semi_major: float,
    semi_minor: float,
    orientation: float,
    lat_sigma: float,
    lon_sigma: float,
    alt_sigma: float,
    talker: str = "GP",
) -> bytes:
    """GST sentence (sigmas m, orientation rad)."""
    body = ",".join(
        [
            f"{talker}GST",
            fmt_utc(t_sample),
            fmt_num(rms, 3),
            fmt_num(semi_major, 3),
            fmt_num(semi_minor, 3),
            _deg(orientation, 2),
            fmt_num(lat_sigma, 3),
            fmt_num(lon_sigma, 3),
            fmt_num(alt_sigma, 3),
        ]
    )
    return nmea_wrap(body)


def encode_pashr(
    t_sample: float,
    heading: float,
    roll: float,
    pitch: float,
    heave: float = 0.0,
    roll_sigma: float = NAN,
    pitch_sigma: float = NAN,
    heading_sigma: float = NAN,
    gnss_quality: int = 1,
    ins_status: int | None = 1,
) -> bytes:
    """PASHR (NovAtel form): angles rad (0.01 deg), sigmas rad (0.001 deg), heave m."""

    def sgn(x: float, d: int) -> str:
        return "" if x != x else f"{math.degrees(x):+.{d}f}"

    fields = [
        "PASHR",
        fmt_utc(t_sample, 3),
        _deg(heading % (2 * math.pi), 2),
        "T",
        sgn(roll, 2),
        sgn(pitch, 2),
        "" if heave != heave else f"{heave:+.2f}",
        _deg(roll_sigma, 3),
        _deg(pitch_sigma, 3),
        _deg(heading_sigma, 3),
        str(int(gnss_quality)),
    ]
    if ins_status is not None:
        fields.append(str(int(ins_status)))
    return nmea_wrap(",".join(fields))
