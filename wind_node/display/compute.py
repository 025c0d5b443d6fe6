"""Quantities the display derives from published values (pure math, no ROS).

Wind components u (east), v (north) in m/s; directions in degrees true, FROM.
"""

from __future__ import annotations

import math

from wind_node.physics import airdata

# ISA (ICAO Doc 7488) constants for pressure altitude.
_P0 = 101325.0          # Pa
_T0 = 288.15            # K
_LAPSE = 0.0065         # K/m
_R = 287.05287          # J/(kg K), ISA dry air
_G = 9.80665            # m/s^2
_P11 = 22632.06         # Pa at 11 km
_T11 = 216.65           # K
_FT = 0.3048            # m per ft


def finite(x) -> float | None:
    """x as float, or None when missing/NaN/inf (JSON-safe)."""
    if x is None:
        return None
    try:
        x = float(x)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def wind_speed(u: float, v: float) -> float:
    """Horizontal wind speed (m/s)."""
    return math.hypot(u, v)


def wind_direction_from_deg(u: float, v: float) -> float:
    """Direction the wind blows FROM, degrees true in [0, 360); NaN for calm or NaN input."""
    if not (math.isfinite(u) and math.isfinite(v)) or (u == 0.0 and v == 0.0):
        return math.nan
    d = math.degrees(math.atan2(-u, -v)) % 360.0
    return 0.0 if d >= 360.0 else d


def wind_uncertainty(u: float, v: float, cov_uu: float, cov_vv: float, cov_ww: float,
                     cov_uv: float) -> dict[str, float]:
    """1-sigma of u, v, w (m/s), of the speed (m/s) and direction (deg), first-order.

    Covariances in m²/s² (rows 0–2 of /wind); a negative or NaN variance means unknown → NaN.
    """
    def sd(var):
        return math.sqrt(var) if math.isfinite(var) and var >= 0.0 else math.nan

    out = {'sigma_u': sd(cov_uu), 'sigma_v': sd(cov_vv), 'sigma_w': sd(cov_ww),
           'sigma_speed': math.nan, 'sigma_dir_deg': math.nan}
    s2 = u * u + v * v
    if not (math.isfinite(s2) and s2 > 0.0) or math.isnan(out['sigma_u'] + out['sigma_v']):
        return out
    cuv = cov_uv if math.isfinite(cov_uv) else 0.0
    # d|V|/du = u/S, d|V|/dv = v/S; dD/du = -v/S², dD/dv = u/S² (sign irrelevant for variance
    # except in the cross term).
    var_s = (u * u * cov_uu + v * v * cov_vv + 2.0 * u * v * cuv) / s2
    var_d = (v * v * cov_uu + u * u * cov_vv - 2.0 * u * v * cuv) / (s2 * s2)
    out['sigma_speed'] = math.sqrt(max(var_s, 0.0))
    out['sigma_dir_deg'] = math.degrees(math.sqrt(max(var_d, 0.0)))
    return out


def pressure_altitude_m(p_pa: float) -> float:
    """ISA pressure altitude (m) from static pressure (Pa); valid to 20 km; NaN if p <= 0."""
    if not (math.isfinite(p_pa) and p_pa > 0.0):
        return math.nan
    if p_pa >= _P11:
        return _T0 / _LAPSE * (1.0 - (p_pa / _P0) ** (_R * _LAPSE / _G))
    return 11000.0 + _R * _T11 / _G * math.log(_P11 / p_pa)


def pressure_altitude_ft(p_pa: float) -> float:
    """ISA pressure altitude in feet (IWG1 field 7)."""
    return pressure_altitude_m(p_pa) / _FT


_KNOT = 1852.0 / 3600.0  # m/s per knot
_A0 = math.sqrt(airdata.KAPPA_DRY * airdata.R_DRY * _T0)   # ISA sea-level speed of sound, m/s


def indicated_airspeed_kn(q_c_pa: float) -> float:
    """Indicated airspeed in knots (IWG1 field 11) from the dynamic (impact) pressure, Pa.

    The airspeed indicator's law (subsonic, compressible): the speed at which ISA sea-level air
    (p0, T0) gives this impact pressure, i.e. ``a0 * Mach(q_c, p0)``. From the corrected q_c
    this is the calibrated airspeed, the best value of what the indicator should show.
    NaN for q_c < 0 or NaN.
    """
    if not (math.isfinite(q_c_pa) and q_c_pa >= 0.0):
        return math.nan
    return float(airdata.mach(q_c_pa, _P0)) * _A0 / _KNOT


def dew_point_c(rh: float, T_s_c: float) -> float:
    """Dew point (°C, over water) from relative humidity (0..1, over water, at the static
    temperature, as the wind node's moist-air gas uses it) and the static temperature (°C):
    the inverse of ``airdata.saturation_vapour_pressure`` (Bolton 1980). NaN for rh <= 0."""
    if not (math.isfinite(rh) and math.isfinite(T_s_c) and rh > 0.0):
        return math.nan
    e = rh * float(airdata.saturation_vapour_pressure(T_s_c + airdata.T0_C))
    ln = math.log(e / 611.2)
    return 243.5 * ln / (17.67 - ln)
