"""Rotations between the body frame and the earth frame, elementwise on numpy arrays.

Inside the physics the aerospace frames are used: earth NED (x north, y east, z down) and body
FRD (x forward, y right, z down), attitude as ZYX Euler angles (heading psi from true north
clockwise, pitch theta nose up, roll phi right wing down), all in radians. The ROS frames (ENU,
FLU, quaternions) are met only in the conversion functions at the end of this file, which the
message adapters call; nothing else in the project converts frames.

Rotation matrices are never materialised as (N, 3, 3) arrays: for N = 10^7 that would cost 720 MB.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

TWO_PI = 2.0 * np.pi


def sincos(angle: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """(sin, cos) of an array via the half-angle tangent.

    numpy's float64 sin and cos cost ~10 ns an element here against ~2 ns for tan, and the
    estimator needs three pairs a sample; the identities are exact to rounding (|error| < 3e-16).
    """
    t = np.tan(0.5 * np.asarray(angle, dtype=float))
    t2 = t * t
    inv = 1.0 / (1.0 + t2)
    return 2.0 * t * inv, (1.0 - t2) * inv


def body_to_ned(
    x: ArrayLike, y: ArrayLike, z: ArrayLike, roll: ArrayLike, pitch: ArrayLike, heading: ArrayLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rotate a body-FRD vector (x, y, z) into NED with R_nb = Rz(psi) Ry(theta) Rx(phi).

    Returns (north, east, down) with the units of the input.
    """
    return rotate(body_to_ned_matrix(roll, pitch, heading), x, y, z)


def body_to_ned_matrix(roll: ArrayLike, pitch: ArrayLike, heading: ArrayLike) -> tuple[np.ndarray, ...]:
    """The nine elements (row by row) of R_nb = Rz(psi) Ry(theta) Rx(phi), each an array like the
    angles (rad): for rotating many vectors with one attitude (:func:`rotate`)."""
    sp, cp = sincos(roll)
    st, ct = sincos(pitch)
    ss, cs = sincos(heading)
    return (
        ct * cs,
        sp * st * cs - cp * ss,
        cp * st * cs + sp * ss,
        ct * ss,
        sp * st * ss + cp * cs,
        cp * st * ss - sp * cs,
        -st,
        sp * ct,
        cp * ct,
    )


def rotate(
    m: Sequence[np.ndarray], x: ArrayLike, y: ArrayLike, z: ArrayLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``m`` (nine elements of :func:`body_to_ned_matrix`) times the vector (x, y, z)."""
    return (m[0] * x + m[1] * y + m[2] * z, m[3] * x + m[4] * y + m[5] * z, m[6] * x + m[7] * y + m[8] * z)


def ned_to_body(
    n: ArrayLike, e: ArrayLike, d: ArrayLike, roll: ArrayLike, pitch: ArrayLike, heading: ArrayLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rotate an NED vector into body FRD (the transpose of :func:`body_to_ned`)."""
    sp, cp = sincos(roll)
    st, ct = sincos(pitch)
    ss, cs = sincos(heading)
    x = ct * cs * n + ct * ss * e - st * d
    y = (sp * st * cs - cp * ss) * n + (sp * st * ss + cp * cs) * e + sp * ct * d
    z = (cp * st * cs + sp * ss) * n + (cp * st * ss - sp * cs) * e + cp * ct * d
    return x, y, z


def euler_rates_to_body(
    roll: ArrayLike, pitch: ArrayLike, roll_rate: ArrayLike, pitch_rate: ArrayLike, heading_rate: ArrayLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Body rates (p, q, r), FRD rad/s, from Euler-angle rates (phi', theta', psi') rad/s."""
    sp, cp = np.sin(roll), np.cos(roll)
    st, ct = np.sin(pitch), np.cos(pitch)
    p = roll_rate - heading_rate * st
    q = pitch_rate * cp + heading_rate * ct * sp
    r = heading_rate * ct * cp - pitch_rate * sp
    return p, q, r


def body_to_euler_rates(
    roll: ArrayLike, pitch: ArrayLike, p: ArrayLike, q: ArrayLike, r: ArrayLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Euler-angle rates (phi', theta', psi') from body rates (p, q, r); singular at pitch +-90 deg."""
    sp, cp = np.sin(roll), np.cos(roll)
    ct, tt = np.cos(pitch), np.tan(pitch)
    roll_rate = p + (q * sp + r * cp) * tt
    pitch_rate = q * cp - r * sp
    heading_rate = (q * sp + r * cp) / ct
    return roll_rate, pitch_rate, heading_rate


def _quat_nb(roll: ArrayLike, pitch: ArrayLike, heading: ArrayLike) -> tuple[np.ndarray, ...]:
    """(w, x, y, z) of R_nb = Rz(psi) Ry(theta) Rx(phi) (Hamilton: v_ned = q v_frd q*)."""
    sr, cr = np.sin(0.5 * np.asarray(roll, float)), np.cos(0.5 * np.asarray(roll, float))
    sp, cp = np.sin(0.5 * np.asarray(pitch, float)), np.cos(0.5 * np.asarray(pitch, float))
    sy, cy = np.sin(0.5 * np.asarray(heading, float)), np.cos(0.5 * np.asarray(heading, float))
    return (
        cy * cp * cr + sy * sp * sr,
        cy * cp * sr - sy * sp * cr,
        cy * sp * cr + sy * cp * sr,
        sy * cp * cr - cy * sp * sr,
    )


def body_rates_over_step(
    dt_s: ArrayLike,
    roll0: ArrayLike,
    pitch0: ArrayLike,
    heading0: ArrayLike,
    roll1: ArrayLike,
    pitch1: ArrayLike,
    heading1: ArrayLike,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Body rates (p, q, r), FRD rad/s, that turn the attitude (roll0, pitch0, heading0) into
    (roll1, pitch1, heading1) (ZYX Euler angles, rad) in ``dt_s`` seconds: the rotation vector of
    R_nb0^T R_nb1 over dt, exact for body rates constant over the step (dC/dt = C [omega]x),
    whatever the angles' wrapping, and without the Euler rates' singularity at pitch +-90 deg.
    For an attitude series it is the mean rate of each step, i.e. half a step behind the later
    sample. NaN where dt is not positive or an angle is not finite."""
    w0, x0, y0, z0 = _quat_nb(roll0, pitch0, heading0)
    w1, x1, y1, z1 = _quat_nb(roll1, pitch1, heading1)
    # dq = conj(q0) (x) q1: the step in the body axes of sample 0
    w = w0 * w1 + x0 * x1 + y0 * y1 + z0 * z1
    x = w0 * x1 - x0 * w1 - y0 * z1 + z0 * y1
    y = w0 * y1 + x0 * z1 - y0 * w1 - z0 * x1
    z = w0 * z1 - x0 * y1 + y0 * x1 - z0 * w1
    sign = np.where(w < 0.0, -1.0, 1.0)  # the shorter of the two rotations
    w, x, y, z = w * sign, x * sign, y * sign, z * sign
    s = np.sqrt(x * x + y * y + z * z)
    with np.errstate(divide='ignore', invalid='ignore'):
        # angle / sin(angle / 2), -> 2 for a vanishing step
        scale = np.where(s > 1e-12, 2.0 * np.arctan2(s, w) / np.where(s > 1e-12, s, 1.0), 2.0 / w)
        dt = np.asarray(dt_s, dtype=float)
        k = np.where(dt > 0.0, scale / dt, np.nan)
    return x * k, y * k, z * k


def wrap_2pi(angle: ArrayLike) -> np.ndarray:
    """Angle wrapped into [0, 2 pi)."""
    return np.mod(angle, TWO_PI)


# --- ROS edge: base_link (FLU) in enu, as a quaternion ---------------------------------------
# R_enu_flu = R_enu_ned . R_nb . R_frd_flu, with R_enu_ned = [[0,1,0],[1,0,0],[0,0,-1]] and
# R_frd_flu = diag(1,-1,-1). Its ZYX Euler angles are (yaw, pitch, roll) = (pi/2 - psi, -theta, phi).


def quat_enu_flu_from_euler(
    roll: ArrayLike, pitch: ArrayLike, heading: ArrayLike, scalar: bool = False
) -> tuple:
    """Quaternion (x, y, z, w) of base_link (FLU) in enu from NED/FRD Euler angles (rad).
    ``scalar``: the angles are Python floats and so is the result (the same operations: one live
    sample without numpy's per-call set-up)."""
    if scalar:
        cos, sin = math.cos, math.sin
    else:
        cos, sin = np.cos, np.sin
        roll, pitch, heading = (np.asarray(a, dtype=float) for a in (roll, pitch, heading))
    yaw = 0.5 * (0.5 * np.pi - heading)
    pit = 0.5 * -pitch
    rol = 0.5 * roll
    cy, sy = cos(yaw), sin(yaw)
    cp, sp = cos(pit), sin(pit)
    cr, sr = cos(rol), sin(rol)
    w = cr * cp * cy + sr * sp * sy
    x = sr * cp * cy - cr * sp * sy
    y = cr * sp * cy + sr * cp * sy
    z = cr * cp * sy - sr * sp * cy
    return x, y, z, w


def euler_from_quat_enu_flu(
    x: ArrayLike, y: ArrayLike, z: ArrayLike, w: ArrayLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """NED/FRD Euler angles (roll, pitch, heading in [0, 2 pi)) from a base_link-in-enu quaternion.

    The quaternion need not be normalised; a zero quaternion gives NaN.
    """
    x, y, z, w = (np.asarray(c, dtype=float) for c in (x, y, z, w))
    n2 = x * x + y * y + z * z + w * w
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(n2 > 0, 2.0 / n2, np.nan)
    e00 = 1.0 - s * (y * y + z * z)
    e10 = s * (x * y + w * z)
    e20 = s * (x * z - w * y)
    e21 = s * (y * z + w * x)
    e22 = 1.0 - s * (x * x + y * y)
    heading = wrap_2pi(np.arctan2(e00, e10))
    pitch = np.arcsin(np.clip(e20, -1.0, 1.0))
    roll = np.arctan2(e21, e22)
    return roll, pitch, heading


def frd_to_flu(x: ArrayLike, y: ArrayLike, z: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Body FRD vector to FLU (x, -y, -z); the same map converts FLU back to FRD."""
    return x, -np.asarray(y), -np.asarray(z)


def ned_to_enu(n: ArrayLike, e: ArrayLike, d: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """NED vector to ENU (east, north, up)."""
    return e, n, -np.asarray(d)


def enu_to_ned(e: ArrayLike, n: ArrayLike, u: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ENU vector to NED (north, east, down)."""
    return n, e, -np.asarray(u)
