"""Quantities the display derives from published values (pure math, no ROS).

Wind components u (east), v (north) in m/s; directions in degrees true, FROM.
"""

from __future__ import annotations

import math

from wind_node.physics import airdata, wind
from wind_node.physics.constants import G0 as _G
from wind_node.physics.constants import ISA_LAPSE_K_PER_M as _LAPSE
from wind_node.physics.constants import ISA_P0_PA as _P0
from wind_node.physics.constants import ISA_P11_PA as _P11
from wind_node.physics.constants import ISA_R as _R
from wind_node.physics.constants import ISA_T0_K as _T0
from wind_node.physics.constants import ISA_T11_K as _T11

_FT = 0.3048  # m per ft


def finite(x: object) -> float | None:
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
    """Direction the wind blows FROM, degrees true in [0, 360); NaN for calm or NaN input
    (``physics.wind.wind_direction_from_deg`` of one sample)."""
    return float(wind.wind_direction_from_deg(u, v))


def wind_uncertainty(
    u: float, v: float, cov_uu: float, cov_vv: float, cov_ww: float, cov_uv: float
) -> dict[str, float]:
    """1-sigma of u, v, w (m/s), of the speed (m/s) and direction (deg), first-order.

    Covariances in m²/s² (rows 0–2 of /wind); a negative or NaN variance means unknown → NaN.
    """

    def sd(var):
        return math.sqrt(var) if math.isfinite(var) and var >= 0.0 else math.nan

    out = {
        'sigma_u': sd(cov_uu),
        'sigma_v': sd(cov_vv),
        'sigma_w': sd(cov_ww),
        'sigma_speed': math.nan,
        'sigma_dir_deg': math.nan,
    }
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
_A0 = math.sqrt(airdata.KAPPA_DRY * airdata.R_DRY * _T0)  # ISA sea-level speed of sound, m/s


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
    return float(airdata.dew_point(e)) - airdata.T0_C


def sun_position(t: float) -> tuple[float, float, float]:
    """The Sun's apparent declination and right ascension (deg) and the Greenwich mean sidereal
    time (deg) at ``t`` (epoch s, UTC): the low-precision solar coordinates of Meeus,
    Astronomical Algorithms (2nd ed.), ch. 25 (about 0.01 deg), GMST by his Eq. 12.4; UT is used
    for TD (the ~70 s between them move the Sun by 0.001 deg)."""
    jd = t / 86400.0 + 2440587.5
    T = (jd - 2451545.0) / 36525.0
    L0 = 280.46646 + T * (36000.76983 + 0.0003032 * T)
    M = math.radians(357.52911 + T * (35999.05029 - 0.0001537 * T))
    C = (
        math.sin(M) * (1.914602 - T * (0.004817 + 0.000014 * T))
        + math.sin(2 * M) * (0.019993 - 0.000101 * T)
        + math.sin(3 * M) * 0.000289
    )
    omega = math.radians(125.04 - 1934.136 * T)
    lam = math.radians(L0 + C - 0.00569 - 0.00478 * math.sin(omega))
    eps0 = 23.0 + (26.0 + (21.448 - T * (46.8150 + T * (0.00059 - 0.001813 * T))) / 60.0) / 60.0
    eps = math.radians(eps0 + 0.00256 * math.cos(omega))
    dec = math.degrees(math.asin(math.sin(eps) * math.sin(lam)))
    ra = math.degrees(math.atan2(math.cos(eps) * math.sin(lam), math.cos(lam))) % 360.0
    gmst = (
        280.46061837 + 360.98564736629 * (jd - 2451545.0) + 0.000387933 * T * T - T**3 / 38710000.0
    ) % 360.0
    return dec, ra, gmst


def solar_zenith_azimuth(t: float, lat: float, lon: float) -> tuple[float, float]:
    """Solar zenith angle and azimuth (deg; azimuth clockwise from true north, [0, 360)) seen from
    ``lat``, ``lon`` (deg, east +) at ``t`` (epoch s, UTC); geometric (no refraction). NaN for
    a missing position."""
    if not (math.isfinite(t) and math.isfinite(lat) and math.isfinite(lon)):
        return math.nan, math.nan
    dec, ra, gmst = sun_position(t)
    h = math.radians(gmst + lon - ra)  # local hour angle, + west of the meridian
    phi, d = math.radians(lat), math.radians(dec)
    cos_z = math.sin(phi) * math.sin(d) + math.cos(phi) * math.cos(d) * math.cos(h)
    zen = math.degrees(math.acos(max(-1.0, min(1.0, cos_z))))
    az = (
        math.degrees(
            math.atan2(
                -math.cos(d) * math.sin(h),
                math.sin(d) * math.cos(phi) - math.cos(d) * math.cos(h) * math.sin(phi),
            )
        )
        % 360.0
    )
    return zen, (0.0 if az >= 360.0 else az)
