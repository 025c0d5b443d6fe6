"""Import an NCAR RAF netCDF file (nimbus output, e.g. the GV RAFdata excerpt) as contract streams.

Mapping (units converted to SI; see ../shared/data/README.md for the variables):
- probe: PSXC -> p_si, QCXC -> q_ci, ADIFR -> dp_alpha, BDIFR -> dp_beta (hPa -> Pa). PSXC and
  QCXC are already corrected for the static source error, so the GV installation has none.
- temperature: RTH1 (recovery temperature, HARCO deiced) -> T_total.
- humidity: EWX (ambient vapour pressure) over the saturation pressure at ATX -> rh, so that the
  estimator's moist-air path sees NCAR's vapour pressure.
- attitude: ROLL, PITCH, THDG (deg) -> rad; body rates from the Euler-angle rates (central
  differences, heading unwrapped through 360 deg) converted with the kinematic relations.
- velocity: GGVEW, GGVNS, GGVSPD (reference GPS ground velocity) -> NED.
- fix: LATC, LONC, GGALT (GGALT is MSL, not ellipsoidal: the file has no geoid undulation).
NCAR's own solution is returned beside: wind (u = -WSC sin WDC, v = -WSC cos WDC, no vertical:
WIC is not in this file), TASX, ATTACK, SSLIP.
"""
from __future__ import annotations

import numpy as np

from wind_node.physics import airdata, frames

EPOCH_ATTR = "seconds since "


class ImportError_(ValueError):
    """The file is not an NCAR RAF netCDF file with the variables needed (one-line message)."""


REQUIRED = ("Time", "PSXC", "QCXC", "ADIFR", "BDIFR", "RTH1", "ATX", "EWX", "ROLL", "PITCH", "THDG",
            "GGVEW", "GGVNS", "GGVSPD", "GGALT", "LATC", "LONC")


def _epoch_seconds(units: str) -> float:
    import datetime as dt
    if not units.startswith(EPOCH_ATTR):
        raise ImportError_(f"Time units {units!r} are not 'seconds since ...'")
    stamp = units[len(EPOCH_ATTR):].strip()
    parts = stamp.split()
    text = " ".join(parts[:2])
    try:
        t0 = dt.datetime.strptime(text, "%Y-%m-%d %H:%M:%S").replace(tzinfo=dt.timezone.utc)
    except ValueError:
        raise ImportError_(f"cannot read the Time epoch {stamp!r}") from None
    if len(parts) > 2 and parts[2] not in ("+0000", "UTC", "Z"):
        raise ImportError_(f"Time epoch {stamp!r} is not UTC")
    return t0.timestamp()


def read_ncar_netcdf(path):
    """(streams, reference) from an NCAR RAF netCDF file; ImportError_ with a one-line reason."""
    from scipy.io import netcdf_file
    try:
        f = netcdf_file(path, "r", mmap=False)
    except FileNotFoundError:
        raise ImportError_(f"{path}: no such file") from None
    except (TypeError, ValueError, OSError) as exc:
        raise ImportError_(f"{path}: not a netCDF-3 file ({exc})") from None
    with f:
        missing = [k for k in REQUIRED if k not in f.variables]
        if missing:
            raise ImportError_(f"{path}: not an NCAR RAF wind file, missing variables {', '.join(missing)}")

        def var(name):
            v = f.variables[name]
            data = np.asarray(v.data, dtype=float)
            fill = getattr(v, "_FillValue", None)
            if fill is not None:
                data = np.where(data == float(fill), np.nan, data)
            return data

        units = f.variables["Time"].units
        units = units.decode() if isinstance(units, bytes) else str(units)
        t = var("Time") + _epoch_seconds(units)
        hpa = 100.0
        T_amb = var("ATX") + airdata.T0_C
        rh = var("EWX") * hpa / airdata.saturation_vapour_pressure(T_amb)
        roll, pitch = np.radians(var("ROLL")), np.radians(var("PITCH"))
        heading_unwrapped = np.unwrap(np.radians(var("THDG")))
        droll, dpitch, dhead = (np.gradient(x, t) for x in (roll, pitch, heading_unwrapped))
        p, q, r = frames.euler_rates_to_body(roll, pitch, droll, dpitch, dhead)
        streams = {
            "probe": {"t": t, "p_si": var("PSXC") * hpa, "q_ci": var("QCXC") * hpa,
                      "dp_alpha": var("ADIFR") * hpa, "dp_beta": var("BDIFR") * hpa},
            "temperature": {"t": t, "T_total": var("RTH1") + airdata.T0_C},
            "humidity": {"t": t, "rh": rh},
            "attitude": {"t": t, "roll": roll, "pitch": pitch, "heading": np.mod(heading_unwrapped, 2 * np.pi),
                         "p": p, "q": q, "r": r},
            "velocity": {"t": t, "v_n": var("GGVNS"), "v_e": var("GGVEW"), "v_d": -var("GGVSPD")},
            "fix": {"t": t, "lat": var("LATC"), "lon": var("LONC"), "alt": var("GGALT")},
        }
        streams["probe"]["t_ns"] = np.round(t * 1e9).astype(np.int64)
        ref = {"t": t}
        for name in ("TASX", "ATTACK", "SSLIP", "WDC", "WSC", "ATX", "PSXC", "QCXC"):
            if name in f.variables:
                ref[name] = var(name)
        wd, ws = np.radians(ref["WDC"]), ref["WSC"]
        ref["u"] = -ws * np.sin(wd)
        ref["v"] = -ws * np.cos(wd)
        attrs = {k: (v.decode() if isinstance(v, bytes) else str(v)) for k, v in f._attributes.items()}
    return streams, ref, attrs
