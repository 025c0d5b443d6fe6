"""Air data: moist-air gas properties, Mach number, static temperature and true airspeed.

Pure functions on numpy arrays (any shape). Pressures in Pa, temperatures in K, speeds in m/s.
The moist-air mixture follows NCAR nimbus (tas.c, gas_const.c): with the vapour mole fraction
x = e/p, R = R_d / (1 + (M_w/M_d - 1) x), c_v = c_vd (R/R_d)(1 + x/5), c_p = c_pd (R/R_d)(1 + x/7)
(dry air diatomic, vapour triatomic), kappa = c_p / c_v.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from wind_node.physics.constants import (
    BOLTON_A_PA,
    BOLTON_B,
    BOLTON_C_DEGC,
    BOLTON_C_K,
    CP_DRY,
    CV_DRY,
    G0,
    KAPPA_DRY,
    MW_OVER_MD,
    R_DRY,
    T0_C,
)

__all__ = [
    "CP_DRY",
    "CV_DRY",
    "KAPPA_DRY",
    "MW_OVER_MD",
    "R_DRY",
    "T0_C",
    "dew_point",
    "dynamic_pressure_from_tas",
    "hydrostatic_pressure",
    "mach",
    "moist_gas",
    "saturation_vapour_pressure",
    "static_temperature",
    "true_airspeed",
]


def saturation_vapour_pressure(T: ArrayLike) -> np.ndarray:
    """Saturation vapour pressure over water, Pa (Bolton 1980), T in K."""
    return BOLTON_A_PA * np.exp(BOLTON_B * (T - T0_C) / (T - BOLTON_C_K))


def dew_point(e: ArrayLike) -> np.ndarray:
    """Dew point over water, K, of the vapour pressure ``e`` (Pa): the inverse of
    :func:`saturation_vapour_pressure` (Bolton 1980; 29.65 K above is 243.5 degC below T0_C)."""
    ln = np.log(e / BOLTON_A_PA)
    return T0_C + BOLTON_C_DEGC * ln / (BOLTON_B - ln)


def moist_gas(rh: ArrayLike, T_s: ArrayLike, p_s: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Gas constant R (J/(kg K)) and kappa = c_p/c_v of moist air.

    rh: relative humidity 0..1 (w.r.t. water); T_s static temperature K; p_s static pressure Pa.
    """
    x = np.minimum(np.maximum(rh, 0.0), 1.5) * saturation_vapour_pressure(T_s) / p_s
    R = R_DRY / (1.0 + (MW_OVER_MD - 1.0) * x)
    kappa = KAPPA_DRY * (1.0 + x / 7.0) / (1.0 + x / 5.0)
    return R, kappa


def mach(q_c: ArrayLike, p_s: ArrayLike, kappa: ArrayLike = KAPPA_DRY) -> np.ndarray:
    """Mach number from dynamic (impact) pressure q_c and static pressure p_s (subsonic)."""
    ratio = np.maximum(1.0 + q_c / p_s, 1.0)
    return np.sqrt(2.0 / (kappa - 1.0) * (ratio ** ((kappa - 1.0) / kappa) - 1.0))


def static_temperature(
    T_total: ArrayLike, mach_number: ArrayLike, kappa: ArrayLike = KAPPA_DRY, recovery: ArrayLike = 1.0
) -> np.ndarray:
    """Static air temperature T_s (K) from the probe's total temperature T_total (K).

    T_total = T_s (1 + r (kappa-1)/2 Ma^2), r the housing's recovery factor.
    """
    return T_total / (1.0 + recovery * 0.5 * (kappa - 1.0) * mach_number * mach_number)


def true_airspeed(
    q_c: ArrayLike, p_s: ArrayLike, T_s: ArrayLike, R: ArrayLike = R_DRY, kappa: ArrayLike = KAPPA_DRY
) -> np.ndarray:
    """True airspeed, m/s (Mallaun et al. 2015, Eq. 2)."""
    ratio = np.maximum(1.0 + q_c / p_s, 1.0)
    return np.sqrt(2.0 * kappa / (kappa - 1.0) * R * T_s * (ratio ** ((kappa - 1.0) / kappa) - 1.0))


def dynamic_pressure_from_tas(
    tas: ArrayLike, p_s: ArrayLike, T_s: ArrayLike, R: ArrayLike = R_DRY, kappa: ArrayLike = KAPPA_DRY
) -> np.ndarray:
    """Inverse of :func:`true_airspeed`: impact pressure q_c (Pa) for a TAS (m/s)."""
    return p_s * (
        (1.0 + tas * tas * (kappa - 1.0) / (2.0 * kappa * R * T_s)) ** (kappa / (kappa - 1.0)) - 1.0
    )


def hydrostatic_pressure(p0: ArrayLike, dh: ArrayLike, T_v: ArrayLike, g: float = G0) -> np.ndarray:
    """Reference pressure at a height dh (m) above a point of pressure p0 (Mallaun Eq. 12)."""
    return p0 * np.exp(-g * dh / (R_DRY * T_v))
