"""Physical constants of the package, each written once (SI units in the comments).

Every module that needs one imports it from here; the compiled kernel gets them through its
parameter array (``kernel.pack``), so that numba's on-disk cache never holds a stale copy.
"""

from __future__ import annotations

import math

DEG = math.pi / 180.0  # rad per degree

# Dry air (NCAR nimbus gas_const.c; the brief's 287.05)
R_DRY = 287.05  # J/(kg K), gas constant of dry air
CP_DRY = 1004.67  # J/(kg K), specific heat at constant pressure
CV_DRY = CP_DRY - R_DRY  # J/(kg K), at constant volume
KAPPA_DRY = CP_DRY / CV_DRY  # c_p / c_v, ~1.4
MW_OVER_MD = 18.01528 / 28.9645  # molar mass of water vapour over that of dry air

T0_C = 273.15  # K at 0 degC
G0 = 9.80665  # m/s^2, standard gravity

# Bolton (1980): e_s = A exp(B (T - T0_C) / (T - C)), T in K
BOLTON_A_PA = 611.2  # Pa, e_s at 0 degC
BOLTON_B = 17.67  # dimensionless
BOLTON_C_K = 29.65  # K; T - C = T_c + 243.5 with T_c in degC
BOLTON_C_DEGC = 243.5  # degC, the same offset for a temperature in degC

# ICAO standard atmosphere (Doc 7488) for pressure altitude: sea level and the 11 km tropopause
ISA_P0_PA = 101325.0  # Pa
ISA_T0_K = 288.15  # K
ISA_LAPSE_K_PER_M = 0.0065  # K/m, temperature decrease with height in the troposphere
ISA_P11_PA = 22632.06  # Pa at 11 km
ISA_T11_K = 216.65  # K at 11 km
ISA_R = 287.05287  # J/(kg K), Doc 7488's gas constant of air (not the estimator's R_DRY)
