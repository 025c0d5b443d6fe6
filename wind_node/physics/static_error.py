"""Static source error and the consistent solution of the probe's pressures.

The probe indicates p_si (static port) and q_ci (centre port minus static). With the static source
error dps = p_si - p_s and total pressure conserved (Mallaun Eq. 11), p_s = p_si - dps and
q_c = q_ci + dps. The installation's stagnation loss s reduces the centre-port reading off-axis:
q_ci = (q_c - dps)(1 - s (alpha_i^2 + beta_i^2)) (angles in radians). The error is

    dps = sum c_i q_c^i + sum b_i beta_i^i + sum a_i alpha_i^i  [+ C_p q_ci for the Aventech model]

with q_c the *corrected* dynamic pressure, so dps, q_c, the Mach number (through K), the moist-air
kappa and the static temperature depend on each other: :func:`solve_air_data` solves them together
(a warm-started Newton step on dps inside outer passes; each pass shrinks the error by the small
slopes d(dps)/dq_c, dK/dMa and dkappa/dT_s, and the passes stop once one moved dps by < 1e-3 Pa
and T_s by < 1e-3 K everywhere, which leaves TAS within 1e-4 m/s of the exact solution).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from wind_node.physics import airdata, flow_angles
from wind_node.physics.constants import DEG

if TYPE_CHECKING:
    from wind_node.physics.installation import Installation


def polyval(coeffs: Sequence[float], x: ArrayLike) -> np.ndarray:
    """sum c_i x^i (coefficients in increasing power)."""
    out = np.zeros_like(x) + coeffs[-1]
    for c in coeffs[-2::-1]:
        out = out * x + c
    return out


def polyder_val(coeffs: Sequence[float], x: ArrayLike) -> np.ndarray:
    """Derivative of :func:`polyval` with respect to x."""
    der = [i * c for i, c in enumerate(coeffs)][1:]
    return polyval(der, x) if der else np.zeros_like(x)


def static_source_error(
    q_c: ArrayLike, alpha_i_deg: ArrayLike, beta_i_deg: ArrayLike, inst: Installation
) -> np.ndarray:
    """dps (Pa) of the polynomial model for corrected q_c (Pa) and indicated angles (deg)."""
    return (
        polyval(inst.static_error_poly, q_c)
        + polyval(inst.static_error_beta_poly, beta_i_deg)
        + polyval(inst.static_error_alpha_poly, alpha_i_deg)
    )


def _poly_or_none(coeffs):
    """The coefficients, or None when every one is zero (the term is skipped)."""
    return tuple(coeffs) if any(c != 0.0 for c in coeffs) else None


def solve_air_data(
    p_si: ArrayLike,
    q_ci: ArrayLike,
    dp_alpha: ArrayLike,
    dp_beta: ArrayLike,
    T_total: ArrayLike,
    rh: ArrayLike,
    inst: Installation,
    passes: int = 2,
    max_passes: int = 6,
    tol_pa: float = 1e-3,
    tol_k: float = 1e-3,
) -> dict[str, np.ndarray]:
    """Corrected pressures, indicated angles, Mach, static temperature and TAS from probe readings.

        Inputs: Pa, Pa, Pa, Pa, K, 0..1 (arrays of one shape). Returns a dict of arrays: p_s, q_c, dps
        (Pa), alpha_i, beta_i (deg), mach, T_s (K), R (J/(kg K)), kappa, tas (m/s).

        With X = (1 + q_c/p_s)^((kappa-1)/kappa) - 1 the Mach relation is (kappa-1)/2 Ma^2 = X, so the
        recovery relation is T_s = T_total / (1 + r X) and Eq. 2 is TAS^2 = 2 kappa/(kappa-1) R T_s X:
        one power per pass serves Mach, temperature and TAS. At least ``passes`` passes are made, more
        (up to ``max_passes``) while dps still moves by more than ``tol_pa`` or the static temperature
    behind the moist-air kappa by more than ``tol_k`` somewhere in the block.
    """
    poly = tuple(inst.static_error_poly)
    cubic = any(c != 0.0 for c in poly[2:])
    beta_poly = _poly_or_none(inst.static_error_beta_poly)
    alpha_poly = _poly_or_none(inst.static_error_alpha_poly)
    aventech = inst.flow_angle_model == "aventech"
    s = inst.stagnation_loss
    r_rec = inst.temperature_recovery
    p_s, q_c = p_si, q_ci
    dps = None
    kappa = airdata.KAPPA_DRY
    R = airdata.R_DRY
    T_prev = None
    for k in range(max_passes):
        dps_prev = dps
        X = (1.0 + q_c / p_s) ** ((kappa - 1.0) / kappa) - 1.0
        ma = np.sqrt((2.0 / (kappa - 1.0)) * X)
        T_s = T_total / (1.0 + r_rec * X)
        if inst.moist_air:
            R, kappa = airdata.moist_gas(rh, T_s, p_s)
        alpha_i, beta_i = flow_angles.indicated_angles(dp_alpha, dp_beta, q_ci, ma, inst)
        q_pitot = q_ci
        if s != 0.0:
            q_pitot = q_ci / (1.0 - s * DEG * DEG * (alpha_i * alpha_i + beta_i * beta_i))
        extra = poly[0]
        if beta_poly:
            extra = extra + polyval(beta_poly, beta_i)
        if alpha_poly:
            extra = extra + polyval(alpha_poly, alpha_i)
        if aventech:
            extra = extra + flow_angles.aventech_pressure_coefficient(dp_alpha, dp_beta, q_ci, inst) * q_ci
        # dps = c0 + c1 q_c + c2 q_c^2 + c3 q_c^3 + extra with q_c = q_pitot + dps
        if not cubic:
            dps = (extra + poly[1] * q_pitot) / (1.0 - poly[1])
        else:
            if dps is None:
                dps = (extra + poly[1] * q_pitot) / (1.0 - poly[1])
            x = q_pitot + dps  # one Newton step a pass, warm-started
            dps = dps - (dps - polyval(poly, x) - (extra - poly[0])) / (1.0 - polyder_val(poly, x))
        q_c = q_pitot + dps
        p_s = p_si - dps
        if k + 1 >= passes and dps_prev is not None:
            with np.errstate(invalid="ignore"):
                moved = (
                    np.fmax.reduce(np.abs(dps - dps_prev) - tol_pa)
                    if np.ndim(dps)
                    else abs(dps - dps_prev) - tol_pa
                )
                if inst.moist_air and T_prev is not None:  # kappa follows T_s one pass late
                    moved = max(moved, np.fmax.reduce(np.abs(T_s - T_prev)) - tol_k)
            if not moved > 0:  # NaN-safe: all-NaN blocks stop too
                break
        T_prev = T_s
    X = (1.0 + q_c / p_s) ** ((kappa - 1.0) / kappa) - 1.0
    T_s = T_total / (1.0 + r_rec * X)
    tas = np.sqrt((2.0 * kappa / (kappa - 1.0)) * R * T_s * X)
    ma = np.sqrt((2.0 / (kappa - 1.0)) * X)
    if np.ndim(dps) == 0:
        dps = np.full_like(p_si, dps)
    return {
        "p_s": p_s,
        "q_c": q_c,
        "dps": dps,
        "alpha_i": alpha_i,
        "beta_i": beta_i,
        "mach": ma,
        "T_s": T_s,
        "R": R,
        "kappa": kappa,
        "tas": tas,
    }
