"""The 3-D wind equation (Mallaun et al. 2015, Eq. 1; Lenschow 1986).

    v_wind = gs - R_nb tas_b + R_nb (omega_b x L_b)

gs: ground velocity of the INS reference point (NED, m/s); tas_b = TAS/D (1, tan beta, tan alpha),
D = sqrt(1 + tan^2 alpha + tan^2 beta): the aircraft's velocity relative to the air in body FRD
(Mallaun Eq. 3); omega_b: body angular rates (p, q, r), FRD rad/s; L_b: probe position relative
to the INS reference point, FRD m. The lever-arm term is the probe's extra ground velocity from the
rotation, in any direction of L (not only along x as in nimbus/Ranadu).

Results are meteorological: u toward east, v toward north, w upward (m/s).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from wind_node.physics.frames import body_to_ned


def air_velocity_body(
    tas: ArrayLike, alpha: ArrayLike, beta: ArrayLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Aircraft velocity relative to the air in body FRD (m/s), Mallaun Eq. 3; angles in rad."""
    ta = np.tan(alpha)
    tb = np.tan(beta)
    u = tas / np.sqrt(1.0 + ta * ta + tb * tb)
    return u, u * tb, u * ta


def lever_arm_velocity_body(
    p: ArrayLike, q: ArrayLike, r: ArrayLike, lever_arm: Sequence[float]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """omega_b x L_b: the probe's velocity relative to the INS point from rotation, body FRD m/s."""
    lx, ly, lz = (float(c) for c in lever_arm)
    return q * lz - r * ly, r * lx - p * lz, p * ly - q * lx


def wind_met(
    tas: ArrayLike,
    alpha: ArrayLike,
    beta: ArrayLike,
    roll: ArrayLike,
    pitch: ArrayLike,
    heading: ArrayLike,
    v_n: ArrayLike,
    v_e: ArrayLike,
    v_d: ArrayLike,
    p: ArrayLike,
    q: ArrayLike,
    r: ArrayLike,
    lever_arm: Sequence[float],
    body_air: bool = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Wind (u east, v north, w up; m/s) from air data, attitude, INS velocity and body rates.

    tas m/s; alpha, beta, roll, pitch, heading rad (heading true, clockwise from north);
    v_n, v_e, v_d NED m/s of the INS reference point; p, q, r body FRD rad/s; lever_arm FRD m.
    body_air: the caller's (u_a, v_a, w_a) of :func:`air_velocity_body`, to avoid computing it twice.
    """
    ua, va, wa = air_velocity_body(tas, alpha, beta) if body_air is None else body_air
    if any(float(c) != 0.0 for c in lever_arm):
        lx, ly, lz = lever_arm_velocity_body(p, q, r, lever_arm)
        bx, by, bz = lx - ua, ly - va, lz - wa
    else:
        bx, by, bz = -ua, -va, -wa
    n, e, d = body_to_ned(bx, by, bz, roll, pitch, heading)
    return v_e + e, v_n + n, -(v_d + d)


def wind_met_euler_rates(
    tas: ArrayLike,
    alpha: ArrayLike,
    beta: ArrayLike,
    roll: ArrayLike,
    pitch: ArrayLike,
    heading: ArrayLike,
    v_n: ArrayLike,
    v_e: ArrayLike,
    v_d: ArrayLike,
    roll_rate: ArrayLike,
    pitch_rate: ArrayLike,
    heading_rate: ArrayLike,
    lever_arm: Sequence[float],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The same wind with the lever-arm term built from Euler-angle rates (Lenschow 1972 form).

    This is the stepwise form used for wing probes (Delene & Kruse Eqs. 4-7): the earth-frame
    angular velocity Omega_i = psi' z + theta' (Rz y) + phi' (Rz Ry x) crossed with the rotated lever
    arm R_i = R_nb L_b. It equals :func:`wind_met` when the rates are consistent with the attitude.
    (D&K print Omega_i,z = psi' - theta' sin(theta); the correct term is psi' - phi' sin(theta).)
    """
    ua, va, wa = air_velocity_body(tas, alpha, beta)
    an, ae, ad = body_to_ned(-ua, -va, -wa, roll, pitch, heading)
    lx, ly, lz = (float(c) for c in lever_arm)
    zero = np.zeros_like(np.asarray(roll, dtype=float))
    rn, re, rd = body_to_ned(zero + lx, zero + ly, zero + lz, roll, pitch, heading)
    ss, cs = np.sin(heading), np.cos(heading)
    st, ct = np.sin(pitch), np.cos(pitch)
    wn = -pitch_rate * ss + roll_rate * cs * ct
    we = pitch_rate * cs + roll_rate * ss * ct
    wd = heading_rate - roll_rate * st
    cn = we * rd - wd * re
    ce = wd * rn - wn * rd
    cd = wn * re - we * rn
    return v_e + ae + ce, v_n + an + cn, -(v_d + ad + cd)


def wind_direction_from_deg(u: np.ndarray | float, v: np.ndarray | float) -> np.ndarray:
    """Meteorological wind direction (where the wind blows FROM, INTERFACE.md), degrees true in
    [0, 360), from u (east) and v (north), m/s. NaN where the wind is calm (u = v = 0: no
    direction) or an input is not finite."""
    u = np.asarray(u, dtype=float)
    v = np.asarray(v, dtype=float)
    with np.errstate(invalid="ignore"):
        d = np.mod(np.degrees(np.arctan2(-u, -v)), 360.0)
    d = np.where(d >= 360.0, 0.0, d)  # mod of a tiny negative rounds up to 360
    return np.where(np.isfinite(u) & np.isfinite(v) & ((u != 0.0) | (v != 0.0)), d, np.nan)
