"""Static source error and the consistent solution of the probe's pressures.

The probe indicates p_si (static port) and q_ci (centre port minus static). With the static source
error dps = p_si - p_s and total pressure conserved (Mallaun Eq. 11), p_s = p_si - dps and
q_c = q_ci + dps. The installation's stagnation loss s reduces the centre-port reading off-axis:
q_ci = (q_c - dps)(1 - s (alpha_i^2 + beta_i^2)) (angles in radians). The error is

    dps = sum c_i q_c^i + sum b_i beta_i^i + sum a_i alpha_i^i  [+ C_p q_ci for the Aventech model]

with q_c the *corrected* dynamic pressure, so dps, q_c, the Mach number (through K), the moist-air
kappa and the static temperature depend on each other: :func:`solve_air_data` solves them together
(a Newton step on dps inside a few outer passes; each pass reduces the error by the small slopes
d(dps)/dq_c and dK/dMa, so three passes reach far below a millipascal).
"""
from __future__ import annotations

import numpy as np

from . import airdata, flow_angles

DEG = np.pi / 180.0


def polyval(coeffs, x):
    """sum c_i x^i (coefficients in increasing power)."""
    out = np.zeros_like(x) + coeffs[-1]
    for c in coeffs[-2::-1]:
        out = out * x + c
    return out


def polyder_val(coeffs, x):
    """Derivative of :func:`polyval` with respect to x."""
    der = [i * c for i, c in enumerate(coeffs)][1:]
    return polyval(der, x) if der else np.zeros_like(x)


def static_source_error(q_c, alpha_i_deg, beta_i_deg, inst):
    """dps (Pa) of the polynomial model for corrected q_c (Pa) and indicated angles (deg)."""
    return (polyval(inst.static_error_poly, q_c) + polyval(inst.static_error_beta_poly, beta_i_deg)
            + polyval(inst.static_error_alpha_poly, alpha_i_deg))


def solve_air_data(p_si, q_ci, dp_alpha, dp_beta, T_total, rh, inst, passes=3):
    """Corrected pressures, indicated angles, Mach, static temperature and TAS from probe readings.

    Inputs: Pa, Pa, Pa, Pa, K, 0..1 (arrays of one shape). Returns a dict of arrays: p_s, q_c, dps
    (Pa), alpha_i, beta_i (deg), mach, T_s (K), R (J/(kg K)), kappa, tas (m/s).
    """
    poly = tuple(inst.static_error_poly)
    has_poly = any(c != 0.0 for c in poly[1:])
    s = inst.stagnation_loss
    p_s = p_si
    q_c = q_ci
    dps = np.zeros_like(p_si)
    kappa = np.full_like(p_si, airdata.KAPPA_DRY)
    R = np.full_like(p_si, airdata.R_DRY)
    for _ in range(passes):
        ma = airdata.mach(q_c, p_s, kappa)
        T_s = airdata.static_temperature(T_total, ma, kappa, inst.temperature_recovery)
        if inst.moist_air:
            R, kappa = airdata.moist_gas(rh, T_s, p_s)
            ma = airdata.mach(q_c, p_s, kappa)
        alpha_i, beta_i = flow_angles.indicated_angles(dp_alpha, dp_beta, q_ci, ma, inst)
        q_pitot = q_ci
        if s != 0.0:
            q_pitot = q_ci / (1.0 - s * ((alpha_i * DEG) ** 2 + (beta_i * DEG) ** 2))
        extra = (polyval(inst.static_error_beta_poly, beta_i)
                 + polyval(inst.static_error_alpha_poly, alpha_i))
        if inst.flow_angle_model == "aventech":
            extra = extra + flow_angles.aventech_pressure_coefficient(dp_alpha, dp_beta, q_ci, inst) * q_ci
        if has_poly:
            for _newton in range(2):
                x = q_pitot + dps
                dps = dps - (dps - polyval(poly, x) - extra) / (1.0 - polyder_val(poly, x))
        else:
            dps = poly[0] + extra
        q_c = q_pitot + dps
        p_s = p_si - dps
    ma = airdata.mach(q_c, p_s, kappa)
    T_s = airdata.static_temperature(T_total, ma, kappa, inst.temperature_recovery)
    tas = airdata.true_airspeed(q_c, p_s, T_s, R, kappa)
    return {"p_s": p_s, "q_c": q_c, "dps": dps, "alpha_i": alpha_i, "beta_i": beta_i,
            "mach": ma, "T_s": T_s, "R": R, "kappa": kappa, "tas": tas}
