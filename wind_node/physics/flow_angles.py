"""Flow angles from the probe's differential pressures.

Three models (``Installation.flow_angle_model``), each giving the *indicated* angles in degrees:
- ``k_factor`` (Mallaun Eqs. 13-14): alpha_i = dp_alpha / (K q_ci), K = k0 + k1 Ma, per degree.
- ``aventech`` (Delene & Kruse Eqs. 1-2): alpha = a0 + a_a r_a + a_b r_b, beta = b0 + b_a r_a + b_b r_b
  with r_a = dp_alpha / q_ci and r_b = dp_beta / q_ci.
- ``radome`` (NCAR akrd.c / ssrd.c form): alpha_i = a0 + r_a (a1 + a2 Ma), beta_i = b0 + r_b (b1 + b2 Ma).
Then the installation correction (Mallaun Eq. 5 with the upwash/sidewash gains):
alpha = alpha_gain alpha_i + alpha_offset_deg, beta = beta_gain beta_i + beta_offset_deg.
Signs: alpha > 0 flow from below, beta > 0 flow from the right (starboard).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from wind_node.physics.constants import DEG

if TYPE_CHECKING:
    from wind_node.physics.installation import Installation


def indicated_angles(
    dp_alpha: ArrayLike, dp_beta: ArrayLike, q_ci: ArrayLike, mach_number: ArrayLike, inst: Installation
) -> tuple[np.ndarray, np.ndarray]:
    """Indicated (alpha_i, beta_i) in degrees for the installation's flow-angle model."""
    with np.errstate(divide="ignore", invalid="ignore"):
        r_a = dp_alpha / q_ci
        r_b = dp_beta / q_ci
    model = inst.flow_angle_model
    if model == "k_factor":
        k0, k1 = inst.k_factor
        K = k0 + k1 * mach_number
        return r_a / K, r_b / K
    if model == "aventech":
        a0, aa, ab, b0, ba, bb = inst.aventech_coefficients[:6]
        return a0 + aa * r_a + ab * r_b, b0 + ba * r_a + bb * r_b
    if model == "radome":
        a0, a1, a2 = inst.radome_alpha
        b0, b1, b2 = inst.radome_beta
        return a0 + r_a * (a1 + a2 * mach_number), b0 + r_b * (b1 + b2 * mach_number)
    raise ValueError(f"unknown flow_angle_model {model!r}")


def aventech_pressure_coefficient(
    dp_alpha: ArrayLike, dp_beta: ArrayLike, q_ci: ArrayLike, inst: Installation
) -> np.ndarray:
    """Static pressure error coefficient C_p of Delene & Kruse Eq. 3 (dimensionless)."""
    c0, ca, cb = inst.aventech_coefficients[6:9]
    with np.errstate(divide="ignore", invalid="ignore"):
        return c0 + ca * dp_alpha / q_ci + cb * dp_beta / q_ci


def corrected_angles(
    alpha_i_deg: ArrayLike, beta_i_deg: ArrayLike, inst: Installation
) -> tuple[np.ndarray, np.ndarray]:
    """True (alpha, beta) in radians from the indicated angles in degrees (upwash, sidewash, offsets)."""
    alpha = (inst.alpha_gain * alpha_i_deg + inst.alpha_offset_deg) * DEG
    beta = (inst.beta_gain * beta_i_deg + inst.beta_offset_deg) * DEG
    return alpha, beta
