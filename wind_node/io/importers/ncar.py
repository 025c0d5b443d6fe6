"""Import an NCAR RAF netCDF file (nimbus output: 1 Hz or high rate) as contract streams.

Layout (NCAR-RAF netCDF conventions, as nimbus writes them): one record a second along ``Time``
("seconds since ..." UTC, the start of the second); a variable is ``(Time)`` at 1 Hz or
``(Time, spsN)`` at N samples a second (``(Time, sps1)`` is 1 Hz too). Sample j of record i
stands for the interval [Time_i + j/N, Time_i + (j+1)/N) (nimbus's 1-Hz value is the mean of the
second that starts at Time_i; Ranadu expands high-rate records to Time_i + j/N). Every variable
keeps its own rate; a sample is stamped at the middle of its interval less half a sample of the
fastest variable imported, so the fastest samples sit on Time_i + j/N (Ranadu's stamps) and a
1-Hz file keeps the stamps Time_i. Several variables in one stream (the four probe pressures,
the attitude, the velocity, the fix) take the stream's fastest rate; slower members are
interpolated linearly in time (angles unwrapped) onto those stamps.

Variable names: ``QUANTITIES`` below, one table: for each quantity the names tried in order
(other years and projects, other sensors); the first present with at least one valid value is
used (if none has one, the first present, which then gives NaN and flags). The names used are
reported by ``windcomp import``. Units are read from each variable's ``units`` attribute
(``UNITS``; NCAR's unit assumed when there is none) and converted to SI.

Mapping to the contract's streams:
- probe: corrected static and dynamic pressure (PSXC, QCXC: nimbus has already removed the static
  source error, so the GV installation file has none), radome ADIFR, BDIFR.
- temperature: recovery temperature (RTX or a named sensor, HARCO RTH1 on the GV) -> T_total.
- humidity: vapour pressure (EWX ...) or dew point (DPXC ...: e = e_s(DP) over water) over the
  saturation pressure at the ambient temperature (ATX ...), or RHUM -> rh, so that the estimator's
  moist-air path sees NCAR's vapour pressure. None in the file: no humidity stream (the estimator
  then flags ``humidity_assumed``, RH 0.5 as nimbus).
- attitude: ROLL, PITCH, THDG (deg) -> rad; body rates from the Euler-angle rates (central
  differences at the attitude's rate, heading unwrapped through 360 deg), kinematic relations.
- velocity: GGVEW, GGVNS (reference GPS), GGVSPD or VSPD (up) -> NED.
- fix: LATC, LONC, GGALT; GGALT is MSL: where the file has the geoid height GGEOIDHT (geoid above
  the WGS-84 ellipsoid) it is added, giving the contract's ellipsoidal altitude.
Values outside ``wind_node.physics.limits`` are rejected (NaN, counted) where they enter.

NCAR's own solution, when present, is returned beside (``ref``, NCAR's units and names, on one
time base): TASX, ATTACK, SSLIP (deg), ATX (deg C), PSXC, QCXC (hPa), WDC/WSC -> u = -WSC sin WDC,
v = -WSC cos WDC (or UIC, VIC), WIC -> w.

Readers: netCDF-3 (classic, 64-bit offset) through scipy (it detects truncated files); netCDF-4
(HDF5) and CDF-5 through the netCDF4 package.
"""

from __future__ import annotations

import os
import re
import warnings
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from wind_node.physics import airdata, frames, limits

EPOCH_ATTR = "seconds since "


class ImportError_(ValueError):
    """The file is not an NCAR RAF netCDF file with the variables needed (one-line message)."""


class Quantity(NamedTuple):
    key: str
    kind: str  # unit kind (UNITS)
    alternatives: tuple  # tuples of variable names used together, in order of preference
    required: bool
    what: str


# The alias table (README "Importing NCAR RAF files"). Order = preference.
QUANTITIES = (
    Quantity(
        "p_si",
        "pressure",
        (("PSXC",), ("PSFDC",), ("PSFC",)),
        True,
        "static pressure, corrected for the static source error",
    ),
    Quantity(
        "q_ci", "pressure", (("QCXC",), ("QCFC",), ("QCRC",), ("QCFRC",)), True, "dynamic pressure, corrected"
    ),
    Quantity("dp_alpha", "pressure", (("ADIFR",),), True, "radome vertical differential pressure"),
    Quantity("dp_beta", "pressure", (("BDIFR",),), True, "radome horizontal differential pressure"),
    Quantity(
        "T_total",
        "temperature",
        (("RTX",), ("RTH1",), ("RTH2",), ("RTHL1",), ("RTHL2",), ("RTRL",), ("RTF1",)),
        True,
        "recovery (total) air temperature",
    ),
    Quantity(
        "attitude",
        "angle",
        (
            ("ROLL", "PITCH", "THDG"),
            ("ROLL_IRS2", "PITCH_IRS2", "THDG_IRS2"),
            ("ROLL_IRS3", "PITCH_IRS3", "THDG_IRS3"),
        ),
        True,
        "roll, pitch, true heading",
    ),
    Quantity(
        "v_horizontal",
        "speed",
        (("GGVEW", "GGVNS"), ("GGVEW_NVTL", "GGVNS_NVTL"), ("VEWC", "VNSC"), ("VEW", "VNS")),
        True,
        "ground velocity east, north",
    ),
    Quantity(
        "v_up", "speed", (("GGVSPD",), ("GGVSPD_NVTL",), ("VSPD_A",), ("VSPD",)), True, "vertical speed, up"
    ),
    Quantity(
        "position",
        "angle",
        (("LATC", "LONC"), ("GGLAT", "GGLON"), ("LAT", "LON")),
        True,
        "latitude, longitude",
    ),
    Quantity(
        "altitude",
        "length",
        (("GGALT",), ("GGALT_NVTL",), ("ALT_A",), ("ALT",)),
        True,
        "altitude, MSL (GPS; IRS ALT last)",
    ),
    Quantity("geoid", "length", (("GGEOIDHT",),), False, "geoid height above WGS-84 (added to GGALT only)"),
    Quantity(
        "T_ambient",
        "temperature",
        (("ATX",), ("ATH1",), ("ATH2",), ("ATHL1",), ("ATHL2",), ("ATRL",), ("ATF1",)),
        False,
        "ambient (static) temperature, for the relative humidity",
    ),
    Quantity(
        "e_vapour",
        "pressure",
        (("EWX",), ("EW_DPR",), ("EW_DPL",), ("EW_DPB",), ("EW_DPT",), ("EW_VXL",), ("EW_UVH",)),
        False,
        "water vapour pressure",
    ),
    Quantity(
        "dew_point",
        "temperature",
        (("DPXC",), ("DP_DPR",), ("DP_DPL",), ("DP_DPB",), ("DP_DPT",), ("DP_VXL",), ("DP_UVH",)),
        False,
        "dew/frost point (used when no vapour pressure)",
    ),
    Quantity("rh_percent", "percent", (("RHUM",),), False, "relative humidity (used when neither above)"),
    # NCAR's own solution (optional)
    Quantity("TASX", "speed", (("TASX",), ("TASF",), ("TASR",)), False, "NCAR true airspeed"),
    Quantity("ATTACK", "angle", (("ATTACK",), ("AKRD",)), False, "NCAR attack angle"),
    Quantity("SSLIP", "angle", (("SSLIP",), ("SSRD",)), False, "NCAR sideslip angle"),
    Quantity("wind_dir_speed", "angle_speed", (("WDC", "WSC"),), False, "NCAR wind from-direction, speed"),
    Quantity("wind_uv", "speed", (("UIC", "VIC"),), False, "NCAR wind east, north (when no WDC/WSC)"),
    Quantity("WIC", "speed", (("WIC",),), False, "NCAR vertical wind"),
)
QUANTITY = {q.key: q for q in QUANTITIES}

_C = ("C", 1.0, airdata.T0_C)
# unit kind -> {units attribute: (canonical, factor, offset)}: value_SI = factor * value + offset
UNITS = {
    "pressure": {
        "hPa": ("hPa", 100.0, 0.0),
        "mbar": ("hPa", 100.0, 0.0),
        "mb": ("hPa", 100.0, 0.0),
        "millibar": ("hPa", 100.0, 0.0),
        "Pa": ("Pa", 1.0, 0.0),
        "kPa": ("kPa", 1000.0, 0.0),
    },
    "temperature": {
        "deg_C": _C,
        "degC": _C,
        "C": _C,
        "Celsius": _C,
        "degree_C": _C,
        "degrees_C": _C,
        "K": ("K", 1.0, 0.0),
        "degK": ("K", 1.0, 0.0),
        "Kelvin": ("K", 1.0, 0.0),
    },
    # angles stay in degrees here (latitude and longitude are published in degrees)
    "angle": {
        u: ("degree", 1.0, 0.0)
        for u in (
            "degree",
            "degrees",
            "deg",
            "degree_T",
            "degrees_T",
            "degree_N",
            "degree_E",
            "degrees_north",
            "degrees_east",
            "degree_north",
            "degree_east",
        )
    }
    | {u: ("rad", 180.0 / np.pi, 0.0) for u in ("rad", "radian", "radians")},
    "speed": {
        "m/s": ("m/s", 1.0, 0.0),
        "m s-1": ("m/s", 1.0, 0.0),
        "m s^-1": ("m/s", 1.0, 0.0),
        "meter/second": ("m/s", 1.0, 0.0),
        "m/sec": ("m/s", 1.0, 0.0),
        "knot": ("knot", 1852.0 / 3600.0, 0.0),
        "knots": ("knot", 1852.0 / 3600.0, 0.0),
    },
    "length": {
        "m": ("m", 1.0, 0.0),
        "meter": ("m", 1.0, 0.0),
        "meters": ("m", 1.0, 0.0),
        "metre": ("m", 1.0, 0.0),
        "ft": ("ft", 0.3048, 0.0),
        "feet": ("ft", 0.3048, 0.0),
    },
    "percent": {"%": ("%", 0.01, 0.0), "percent": ("%", 0.01, 0.0)},
}
# NCAR's unit, assumed when a variable has no units attribute
DEFAULT_UNIT = {
    "pressure": "hPa",
    "temperature": "deg_C",
    "angle": "degree",
    "speed": "m/s",
    "length": "m",
    "percent": "%",
}

_SPS = re.compile(r"^sps(\d+)$")
_HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"


@dataclass
class NcarImport:
    """What :func:`read_ncar` read: the streams, NCAR's solution and how they were found."""

    streams: dict
    ref: dict
    attrs: dict
    records: int
    file_format: str
    names: dict = field(default_factory=dict)  # quantity -> variable names used
    rates: dict = field(default_factory=dict)  # stream -> samples per second
    rejected: dict = field(default_factory=dict)  # stream column -> values outside the physical range
    notes: list = field(default_factory=list)
    has_solution: bool = False  # any of NCAR's wind, TAS, flow angles present


# ---------------------------------------------------------------- readers: one small interface
class _Var(NamedTuple):
    dims: tuple
    shape: tuple
    attrs: dict
    read: object  # () -> ndarray (raw, as stored)


def _text(v):
    if isinstance(v, bytes):
        return v.decode("utf-8", "replace")
    if isinstance(v, np.ndarray) and v.dtype.kind in "SU":
        return "".join(x.decode("utf-8", "replace") if isinstance(x, bytes) else str(x) for x in v.ravel())
    return v


def _sniff(path):
    """'netcdf3', 'cdf5' or 'hdf5' from the file's signature; ImportError_ otherwise."""
    try:
        size = os.path.getsize(path)
        with open(path, "rb") as fh:
            head = fh.read(8)
            if head[:3] == b"CDF" and head[3:4] in (b"\x01", b"\x02"):
                return "netcdf3"
            if head[:4] == b"CDF\x05":
                return "cdf5"
            if head == _HDF5_MAGIC:
                return "hdf5"
            off = 512  # an HDF5 file may start after a user block of 512, 1024, 2048 ... bytes
            while off + 8 <= size and off <= 1 << 20:
                fh.seek(off)
                if fh.read(8) == _HDF5_MAGIC:
                    return "hdf5"
                off *= 2
    except FileNotFoundError:
        raise ImportError_(f"{path}: no such file") from None
    except IsADirectoryError:
        raise ImportError_(f"{path}: is a directory, not a netCDF file") from None
    except OSError as exc:
        raise ImportError_(f"{path}: cannot read ({exc.strerror or exc})") from None
    if size == 0:
        raise ImportError_(f"{path}: not a netCDF file (empty)")
    raise ImportError_(f"{path}: not a netCDF file (no netCDF-3 or netCDF-4/HDF5 signature)")


class _Scipy3:
    """netCDF-3 through scipy (memory-mapped: only what is used is read; truncation is detected)."""

    fmt = "netCDF-3"

    def __init__(self, path):
        from scipy.io import netcdf_file

        msg = None
        with warnings.catch_warnings():
            # a half-read file is freed with its traceback at the end of the except clause; its
            # mmap may still be referenced then, which scipy warns about
            warnings.simplefilter("ignore")
            try:
                self.f = netcdf_file(path, "r", mmap=True)
            except Exception as exc:  # scipy raises TypeError/ValueError/IndexError/struct.error on garbage
                msg = f"{path}: not a readable netCDF-3 file, truncated or corrupt ({exc})"
        if msg:
            raise ImportError_(msg)
        self.dims = {k: (v if v is not None else self.f._recs) for k, v in self.f.dimensions.items()}
        self.attrs = {k: _text(v) for k, v in self.f._attributes.items()}
        self.vars = {}
        for name, v in self.f.variables.items():
            self.vars[name] = _Var(
                tuple(v.dimensions),
                tuple(v.shape),
                {k: _text(a) for k, a in v._attributes.items()},
                (lambda v=v: np.array(v.data)),
            )

    def close(self):
        self.vars = {}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            self.f.close()


class _NetCDF4:
    """netCDF-4 (HDF5) and CDF-5 through the netCDF4 package (root group)."""

    fmt = "netCDF-4"

    def __init__(self, path, kind):
        try:
            import netCDF4
        except ImportError:
            what = "netCDF-4 (HDF5)" if kind == "hdf5" else "CDF-5 (64-bit data)"
            raise ImportError_(
                f"{path}: a {what} file needs the netCDF4 package, which is not installed "
                f"(pip install netCDF4)"
            ) from None
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                self.f = netCDF4.Dataset(path, "r")
        except Exception as exc:
            raise ImportError_(
                f"{path}: not a readable netCDF-4 file, truncated or corrupt ({exc})"
            ) from None
        self.fmt = self.f.data_model
        self.f.set_auto_maskandscale(False)
        self.dims = {k: len(d) for k, d in self.f.dimensions.items()}
        self.attrs = {k: _text(self.f.getncattr(k)) for k in self.f.ncattrs()}
        self.vars = {}
        for name, v in self.f.variables.items():
            self.vars[name] = _Var(
                tuple(v.dimensions),
                tuple(v.shape),
                {k: _text(v.getncattr(k)) for k in v.ncattrs()},
                (lambda v=v: np.asarray(v[:])),
            )

    def close(self):
        self.f.close()


def _open(path):
    kind = _sniff(path)
    return _Scipy3(path) if kind == "netcdf3" else _NetCDF4(path, kind)


# ---------------------------------------------------------------- time
def _epoch_seconds(units: str) -> float:
    """The epoch of "seconds since YYYY-MM-DD HH:MM:SS [+0000|UTC|Z]" (or ISO 8601), UTC, in s."""
    import datetime as dt

    if not units.startswith(EPOCH_ATTR):
        raise ImportError_(f"Time units {units!r} are not 'seconds since ...'")
    stamp = units[len(EPOCH_ATTR) :].strip()
    parts = stamp.split()
    try:
        t0 = dt.datetime.strptime(" ".join(parts[:2]), "%Y-%m-%d %H:%M:%S")
        zone = parts[2] if len(parts) > 2 else "UTC"
        utc = zone in ("+0000", "UTC", "Z", "+00:00", "00:00", "GMT")
    except ValueError:
        try:  # ISO 8601 forms: 2013-10-01T00:00:00Z, ...+00:00
            t0 = dt.datetime.fromisoformat(stamp.replace("Z", "+00:00"))
        except ValueError:
            raise ImportError_(f"cannot read the Time epoch {stamp!r}") from None
        utc = t0.tzinfo is None or t0.utcoffset() == dt.timedelta(0)
    if not utc:
        raise ImportError_(f"Time epoch {stamp!r} is not UTC")
    return t0.replace(tzinfo=dt.UTC).timestamp()


# ---------------------------------------------------------------- the reader
class _File:
    """Variables of one open file as (records, rate) arrays in SI units."""

    def __init__(self, path, rd):
        self.path, self.rd = path, rd
        self.nrec = 0
        self.keep = None  # records kept (Time valid)
        self.cache = {}

    def fail(self, msg):
        raise ImportError_(f"{self.path}: {msg}")

    def rate(self, name):
        v = self.rd.vars[name]
        if not v.dims or v.dims[0] != "Time":
            self.fail(
                f"variable {name} has dimensions ({', '.join(v.dims)}), expected (Time) or (Time, spsN)"
            )
        if len(v.dims) == 1:
            return 1
        m = _SPS.match(v.dims[1])
        if len(v.dims) != 2 or m is None:
            self.fail(
                f"variable {name} has dimensions ({', '.join(v.dims)}), expected (Time) or (Time, spsN)"
            )
        n = int(m.group(1))
        if n < 1 or v.shape[1] != n:
            self.fail(f"variable {name}: dimension {v.dims[1]} has length {v.shape[1]}, not {n}")
        return n

    def has_data(self, name):
        try:
            return bool(np.any(np.isfinite(self.raw(name))))
        except ImportError_:
            return True  # let the load say what is wrong with it

    def raw(self, name):
        """Values as float64 (records, rate), fill values and missing values NaN, scale/offset applied."""
        if name in self.cache:
            return self.cache[name]
        v = self.rd.vars[name]
        rate = self.rate(name)
        if v.shape[0] != self.nrec:
            self.fail(f"variable {name} has {v.shape[0]} records, Time has {self.nrec}")
        try:
            data = v.read()
        except Exception as exc:
            self.fail(f"cannot read variable {name} ({exc})")
        if data.dtype.kind not in "fiu":
            self.fail(f"variable {name} is of type {data.dtype}, not numeric")
        x = np.array(data, dtype=float).reshape(self.nrec, rate)
        try:
            for key in ("_FillValue", "missing_value"):
                fill = v.attrs.get(key)
                if fill is not None:
                    for f in np.atleast_1d(np.asarray(fill, dtype=float)):
                        x[x == f] = np.nan
            scale, offset = v.attrs.get("scale_factor"), v.attrs.get("add_offset")
            if scale is not None:
                x *= float(np.asarray(scale, dtype=float).ravel()[0])
            if offset is not None:
                x += float(np.asarray(offset, dtype=float).ravel()[0])
        except (TypeError, ValueError, IndexError) as exc:
            self.fail(f"variable {name}: unusable _FillValue/missing_value/scale_factor/add_offset ({exc})")
        x = x[self.keep]
        if name != "Time":
            self.cache[name] = x
        return x

    def si(self, name, kind):
        """(values in SI (angles in degrees), rate)."""
        units = str(self.rd.vars[name].attrs.get("units", DEFAULT_UNIT[kind])).strip()
        conv = UNITS[kind].get(units)
        if conv is None:
            self.fail(f"variable {name} has units {units!r}; expected one of {', '.join(UNITS[kind])}")
        _, factor, offset = conv
        return self.raw(name) * factor + offset, self.rate(name)


def _choose(f, q):
    """The names of the first alternative of ``q`` in the file with data (or present without)."""
    present = [alt for alt in q.alternatives if all(n in f.rd.vars for n in alt)]
    for alt in present:
        if all(f.has_data(n) for n in alt):
            return alt
    return present[0] if present else None


def _unwrap(x):
    """np.unwrap (radians) over the finite values only (a NaN would poison everything after it)."""
    x = np.array(x, dtype=float)
    ok = np.isfinite(x)
    x[ok] = np.unwrap(x[ok])
    return x


class _Clock:
    """Stamps of samples at N per second: the middle of each interval less half a sample of the
    fastest variable imported (integer nanoseconds)."""

    def __init__(self, t_rec_ns, fastest):
        self.t_rec_ns, self.fastest = t_rec_ns, fastest

    def ns(self, rate):
        j = np.arange(rate)
        off = np.round(((j + 0.5) / rate - 0.5 / self.fastest) * 1e9).astype(np.int64)
        return (self.t_rec_ns[:, None] + off[None, :]).ravel()


def _assemble(clock, cols, angles=(), rejected=None, limit_of=None):
    """One stream from {column: (values (records, rate), rate)}: (t_ns, {column: 1-D}) at the
    fastest member's rate, slower members interpolated in time (angles, in radians, unwrapped),
    NaN outside a slower member's first and last samples (never extrapolated). With
    ``rejected``, each member is range-checked at its own rate first (``_reject_values``;
    ``limit_of``: {column: (LIMITS name, factor[, offset]) to its unit}, else the column's own name), so an
    impossible value is never interpolated into its neighbours."""
    rate = max(r for _, r in cols.values())
    t_ns = clock.ns(rate)
    t0 = t_ns[0]
    t = (t_ns - t0) * 1e-9
    out = {}
    for name, (x, r) in cols.items():
        y = np.array(x, dtype=float).ravel()  # a copy: rejection writes NaN into it
        if rejected is not None:
            key, *unit = (limit_of or {}).get(name, (name, 1.0))
            _reject_values(key, y, rejected, name, *unit)
        if name in angles:
            y = _unwrap(y)
        if r != rate:
            ts = (clock.ns(r) - t0) * 1e-9
            y = np.interp(t, ts, y, left=np.nan, right=np.nan)
        out[name] = y
    return t_ns, out


def _reject_values(key, x, rejected, counted_as, factor=1.0, offset=0.0):
    """NaN in ``x`` where ``x * factor + offset`` is outside LIMITS[key] (infinities too; a
    missing value, NaN, is not counted), counted under ``counted_as``."""
    if key not in limits.LIMITS:
        return
    with np.errstate(invalid="ignore", over="ignore"):
        bad = ~limits.in_range(key, x * factor + offset) & ~np.isnan(x)
    if bad.any():
        rejected[counted_as] = rejected.get(counted_as, 0) + int(bad.sum())
        x[bad] = np.nan


def _reject(stream, rejected):
    """Values outside the physical range become NaN where they enter (counted)."""
    for name, x in stream.items():
        if name not in ("t", "t_ns"):
            _reject_values(name, x, rejected, name)


def _with_t(t_ns, cols):
    return {"t": t_ns * 1e-9, "t_ns": t_ns, **cols}


def read_ncar(path: str | os.PathLike) -> NcarImport:
    """Read an NCAR RAF netCDF file (any year's or project's names, 1 Hz or high rate) into the
    contract streams (``README`` "Internal data model", SI, physics frames) and NCAR's solution.

    Raises ImportError_ (a ValueError) with a one-line reason naming the file for anything it cannot
    use: not netCDF, truncated, too few records, required quantities missing, wrong shapes, units.
    """
    path = os.fspath(path)
    rd = _open(path)
    try:
        return _read(path, rd)
    finally:
        rd.close()


def _read(path, rd):
    f = _File(path, rd)
    if "Time" not in rd.vars:
        f.fail("not an NCAR RAF file: no Time variable")
    tv = rd.vars["Time"]
    if tv.dims != ("Time",):
        f.fail(f"Time has dimensions ({', '.join(tv.dims)}), expected (Time)")
    units = str(tv.attrs.get("units", ""))
    try:
        epoch = _epoch_seconds(units)
    except ImportError_ as exc:
        f.fail(str(exc))
    f.nrec = tv.shape[0]
    f.keep = slice(None)
    time = f.raw("Time").ravel()
    good = np.isfinite(time)
    if f.nrec < 2 or good.sum() < 2:
        f.fail(f"{int(good.sum())} valid record(s) along Time: at least 2 are needed")
    f.keep = good
    time = time[good]
    if np.any(np.diff(time) <= 0):
        i = int(np.argmax(np.diff(time) <= 0))
        f.fail(f"Time does not increase (record {i + 1}: {time[i]:g} then {time[i + 1]:g})")
    n_dropped = int((~good).sum())

    # choose the variables
    names, missing = {}, []
    for q in QUANTITIES:
        alt = _choose(f, q)
        if alt is not None:
            names[q.key] = alt
        elif q.required:
            missing.append(f"{q.what} ({' or '.join('/'.join(a) for a in q.alternatives)})")
    if missing:
        f.fail("not an NCAR RAF wind file, missing " + "; ".join(missing))

    def load(key, i=0):
        q = QUANTITY[key]
        kind = q.kind if q.kind != "angle_speed" else ("angle", "speed")[i]
        return f.si(names[key][i], kind)

    used = [n for alt in names.values() for n in alt]
    f.cache = {k: v for k, v in f.cache.items() if k in used}  # candidates not chosen: memory back
    fastest = max(f.rate(n) for n in used)
    if fastest > 1 and float(np.min(np.diff(time))) < 1.0 - 1e-6:
        # a (Time, spsN) record holds the N samples of its second: records closer than 1 s would
        # interleave their samples into one series (ADIFR alternating between records)
        i = int(np.argmin(np.diff(time)))
        f.fail(
            f"records {time[i + 1] - time[i]:g} s apart (record {i + 1}) with {fastest}-per-second "
            f"variables: a high-rate record holds one second"
        )
    t_rec_ns = np.round((time + epoch) * 1e9).astype(np.int64)
    clock = _Clock(t_rec_ns, fastest)
    out = NcarImport(streams={}, ref={}, attrs=dict(rd.attrs), records=int(time.size), file_format=rd.fmt)
    if n_dropped:
        out.notes.append(f"{n_dropped} record(s) without a valid Time skipped")
    rej = out.rejected

    # probe
    t_ns, pr = _assemble(clock, {k: load(k) for k in ("p_si", "q_ci", "dp_alpha", "dp_beta")}, rejected=rej)
    out.streams["probe"] = _with_t(t_ns, pr)

    # temperature
    t_ns, tt = _assemble(clock, {"T_total": load("T_total")}, rejected=rej)
    out.streams["temperature"] = _with_t(t_ns, tt)

    # humidity: vapour pressure, else dew point (both with the ambient temperature), else RHUM; the
    # first of them with data
    T_amb = load("T_ambient") if "T_ambient" in names else None
    sources = [k for k in ("e_vapour", "dew_point") if k in names and T_amb is not None]
    sources += [k for k in ("rh_percent",) if k in names]
    key = ([k for k in sources if f.has_data(names[k][0])] or sources or [None])[0]
    for k in ("e_vapour", "dew_point", "rh_percent"):
        if k != key:
            names.pop(k, None)
    if key is None:
        out.notes.append(
            "no humidity (vapour pressure, dew point with ambient temperature, or RHUM): "
            "the estimator assumes RH 0.5 and flags humidity_assumed"
        )
    else:
        if key == "rh_percent":
            t_h, h = _assemble(clock, {"rh": load(key)}, rejected=rej)
        else:
            dew = {"x": ("T_air", 1.0)} if key == "dew_point" else {}
            t_h, h = _assemble(
                clock, {"x": load(key), "T": T_amb}, rejected=rej, limit_of={"T": ("T_air", 1.0), **dew}
            )
            # a dew point gives e = e_s(DP) over water, as nimbus's EWX from DPXC (the GV file: within
            # 0.6-1.1 % at DP -50 to -60 C, Bolton against nimbus's formula; 6e-5 m/s in TAS)
            e = h["x"] if key == "e_vapour" else airdata.saturation_vapour_pressure(h["x"])
            with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
                h = {"rh": e / airdata.saturation_vapour_pressure(h["T"])}
        _reject(h, rej)
        out.streams["humidity"] = _with_t(t_h, h)

    # attitude and body rates
    raw = {k: f.si(n, "angle") for k, n in zip(("roll", "pitch", "heading"), names["attitude"])}
    raw = {k: (np.radians(x), r) for k, (x, r) in raw.items()}
    _reject({k: x for k, (x, _) in raw.items()}, rej)  # the angles as read, before unwrapping
    t_ns, att = _assemble(clock, raw, angles=("heading",))
    bad_h = ~np.isfinite(att["heading"])
    tt_s = (t_ns - t_ns[0]) * 1e-9
    droll, dpitch, dhead = (np.gradient(x, tt_s) for x in (att["roll"], att["pitch"], att["heading"]))
    p, q, r = frames.euler_rates_to_body(att["roll"], att["pitch"], droll, dpitch, dhead)
    heading = np.mod(att["heading"], 2 * np.pi)
    heading[bad_h] = np.nan
    a = {"roll": att["roll"], "pitch": att["pitch"], "heading": heading, "p": p, "q": q, "r": r}
    _reject(a, rej)
    out.streams["attitude"] = _with_t(t_ns, a)

    # velocity
    t_ns, v = _assemble(
        clock,
        {"v_e": load("v_horizontal", 0), "v_n": load("v_horizontal", 1), "v_up": load("v_up")},
        rejected=rej,
        limit_of={"v_up": ("v_d", -1.0)},
    )
    vel = {"v_n": v["v_n"], "v_e": v["v_e"], "v_d": -v["v_up"]}  # each checked as it entered
    out.streams["velocity"] = _with_t(t_ns, vel)

    # fix
    cols = {"lat": load("position", 0), "lon": load("position", 1), "alt": load("altitude")}
    geoid = names.get("geoid") is not None and names["altitude"] == ("GGALT",)
    if geoid:
        cols["geoid"] = load("geoid")
    else:
        names.pop("geoid", None)
    t_ns, fx = _assemble(clock, cols, rejected=rej, limit_of={"geoid": ("geoid_separation", 1.0)})
    if geoid:
        fx["alt"] = fx["alt"] + fx.pop("geoid")
        out.notes.append("altitude: GGALT + GGEOIDHT (ellipsoidal)")
    else:
        out.notes.append(f"altitude: {names['altitude'][0]} (MSL: no geoid height in the file)")
    _reject(fx, rej)
    out.streams["fix"] = _with_t(t_ns, fx)

    out.rates = {s: _rate(d["t_ns"], out.records) for s, d in out.streams.items()}
    out.ref = _solution(f, names, clock, T_amb, out)
    out.names = names
    empty = [n for alt in names.values() for n in alt if not f.has_data(n)]
    if empty:
        out.notes.append(f"no valid value in {', '.join(empty)}")
    return out


def _rate(t_ns, records):
    return int(round(t_ns.size / records))


def _solution(f, names, clock, T_amb, out):
    """NCAR's own solution (those of its variables that are present), on one time base."""
    cols, angles = {}, ()
    for key in ("TASX", "ATTACK", "SSLIP", "WIC"):
        if key in names:
            x, r = f.si(names[key][0], QUANTITY[key].kind)
            cols[key] = (x, r)
    if "wind_dir_speed" in names:
        wd, r = f.si(names["wind_dir_speed"][0], "angle")
        cols["WDC"] = (np.radians(wd), r)
        cols["WSC"] = f.si(names["wind_dir_speed"][1], "speed")
        angles = ("WDC",)
        names.pop("wind_uv", None)
    elif "wind_uv" in names:
        cols["u"] = f.si(names["wind_uv"][0], "speed")
        cols["v"] = f.si(names["wind_uv"][1], "speed")
    if T_amb is not None:
        cols["ATX"] = (T_amb[0] - airdata.T0_C, T_amb[1])
    for key, name in (("PSXC", "p_si"), ("QCXC", "q_ci")):
        x, r = f.si(names[name][0], "pressure")
        cols[key] = (x / 100.0, r)
    solution = any(k in cols for k in ("TASX", "ATTACK", "SSLIP", "WDC", "u", "WIC"))
    if not solution:
        out.notes.append("no NCAR solution (TASX, ATTACK, SSLIP, WDC/WSC, WIC) in the file")
    # NCAR's own values are range-checked as ours (degrees, hPa and degC in the file's units)
    checks = {
        "TASX": ("tas", 1.0),
        "ATTACK": ("flow_angle", np.pi / 180.0),
        "SSLIP": ("flow_angle", np.pi / 180.0),
        "WIC": ("w_wind", 1.0),
        "WSC": ("wind_speed", 1.0),
        "u": ("wind", 1.0),
        "v": ("wind", 1.0),
        "PSXC": ("p_si", 100.0),
        "QCXC": ("q_ci", 100.0),
        "ATX": ("T_air", 1.0, airdata.T0_C),
    }
    t_ns, ref = _assemble(clock, cols, angles=angles, rejected=out.rejected, limit_of=checks)

    ref = {"t": t_ns * 1e-9, "t_ns": t_ns, **ref}
    if "WDC" in ref:
        wd = ref["WDC"]
        ref["WDC"] = np.degrees(np.mod(wd, 2 * np.pi))
        ref["u"], ref["v"] = -ref["WSC"] * np.sin(wd), -ref["WSC"] * np.cos(wd)
    if "WIC" in ref:
        ref["w"] = ref["WIC"]
    out.has_solution = solution
    return ref


def read_ncar_netcdf(
    path: str | os.PathLike,
) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, np.ndarray], dict]:
    """(streams, reference, global attributes) of :func:`read_ncar`; ImportError_ with a one-line
    reason."""
    r = read_ncar(path)
    return r.streams, r.ref, r.attrs
