"""Aircraft kinematics of the simulator (flat, non-rotating Earth; NED/FRD frames).

The aircraft flies the smooth programme and does not respond to turbulence. Its air-relative
velocity (relative to the mean wind at its height when ``fly_relative_to_wind``, else to the
ground) is V·e_w with e_w = (cosγ cosχ, cosγ sinχ, −sinγ) (NED); γ = asin(ḣ/V).
The bank μ about the velocity vector comes from the force balance: lift lies along the
perpendicular part of the specific force (coordinated flight), plus a small bank
``roll_per_sideslip``·β_cmd in sideslips to hold the track. The angle of attack is the lift
balance α = α₀ + n·2mg/(ρV²S·C_Lα), n the load factor. The body attitude is
R_nb = R_nw(χ, γ, μ)·R_bw(α, β)ᵀ with R_bw = Ry(−α)·Rz(β_s), sin β_s = tanβ/D
(so tanα = w_b/u_b, tanβ = v_b/u_b, the contract's Lenschow angles).
Body rates come from the rotation itself: ω_b = log(R(t−h)ᵀR(t+h))/(2h), not from the Euler
angles, so that tests can check them against the Euler-rate formula.
Attitude is a unit quaternion (scipy's scalar-last order) and its matrix, written out here with
the formulas of scipy.spatial.transform.Rotation (whose import, ~0.9 s of CPU, would sit on the
first start's path; tests/sim/test_sim_hermite.py compares them with Rotation); nothing here
imports wind_node.physics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from wind_node.analysis.sim.atmosphere import Atmosphere
from wind_node.analysis.sim.hermite import HermiteSpline
from wind_node.analysis.sim.programme import G0, ProgrammeModel

# WGS-84
_A = 6378137.0
_F = 1.0 / 298.257223563
_E2 = _F * (2.0 - _F)


@dataclass(frozen=True)
class Airframe:
    """Caravan-like airframe for the trim model (assumed round values, not measured):
    Cessna 208B wing area 25.96 m² (279.4 ft²), mass 3300 kg (between the DLR Caravan's empty
    and maximum take-off mass, Mallaun Table 1: 3970 kg MTOW), lift slope 5.7 /rad, zero-lift
    angle −2° relative to the INS axes, giving α ≈ 2–4° at 65–80 m/s at 3000 m
    (5–6° at 60 m/s)."""

    mass: float = 3300.0
    wing_area: float = 25.96
    cl_alpha: float = 5.7
    alpha_zero_lift_deg: float = -2.0
    roll_per_sideslip: float = 0.25  # bank (rad) per commanded sideslip (rad) to hold the track

    def validate(self) -> None:
        for k, v in self.__dict__.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"airframe {k} must be a finite number, got {v!r}")
        if self.mass <= 0 or self.wing_area <= 0 or self.cl_alpha <= 0:
            raise ValueError("airframe mass, wing_area and cl_alpha must be > 0")

    def trim_alpha(
        self, V: npt.ArrayLike, rho: np.ndarray | float, n: np.ndarray | float = 1.0
    ) -> np.ndarray:
        """Angle of attack (rad) for load factor n at airspeed V (m/s), density rho (kg/m³)."""
        return math.radians(self.alpha_zero_lift_deg) + n * 2.0 * self.mass * G0 / (
            rho * np.asarray(V) ** 2 * self.wing_area * self.cl_alpha
        )


def _radii(lat_deg: float) -> tuple[float, float]:
    s2 = math.sin(math.radians(lat_deg)) ** 2
    w = math.sqrt(1.0 - _E2 * s2)
    return _A * (1.0 - _E2) / w**3, _A / w  # meridian M, prime vertical N


def quat_zyx(z: np.ndarray, y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Quaternion (x, y, z, w; scipy's scalar-last order) of the intrinsic ZYX rotation
    Rz(z)·Ry(y)·Rx(x); equals Rotation.from_euler('ZYX', ...) (faster for long arrays)."""
    cz, sz = np.cos(0.5 * z), np.sin(0.5 * z)
    cy, sy = np.cos(0.5 * y), np.sin(0.5 * y)
    cx, sx = np.cos(0.5 * x), np.sin(0.5 * x)
    return np.stack(
        [
            cz * cy * sx - sz * sy * cx,
            cz * sy * cx + sz * cy * sx,
            sz * cy * cx - cz * sy * sx,
            cz * cy * cx + sz * sy * sx,
        ],
        axis=-1,
    )


def quat_mul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product p⊗q (scalar-last): the rotation q followed by p (scipy's p * q)."""
    px, py, pz, pw = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    qx, qy, qz, qw = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
            pw * qw - px * qx - py * qy - pz * qz,
        ],
        axis=-1,
    )


def quat_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (3, 3, N) of quaternions q (N, 4), normalised first (Rotation.from_quat
    then as_matrix): R[i, j] maps body axis j to earth axis i."""
    q = q / np.sqrt(np.sum(q * q, axis=-1, keepdims=True))
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    x2, y2, z2, w2 = x * x, y * y, z * z, w * w
    xy, zw, xz, yw, yz, xw = x * y, z * w, x * z, y * w, y * z, x * w
    return np.array(
        [
            [x2 - y2 - z2 + w2, 2 * (xy - zw), 2 * (xz + yw)],
            [2 * (xy + zw), -x2 + y2 - z2 + w2, 2 * (yz - xw)],
            [2 * (xz - yw), 2 * (yz + xw), -x2 - y2 + z2 + w2],
        ]
    )


def rotate(R: np.ndarray, v: np.ndarray, inverse: bool = False) -> np.ndarray:
    """R·v (or Rᵀ·v with ``inverse``) for matrices R (3, 3, N) and vectors v (3, N) or (3,):
    (3, N)."""
    if inverse:
        R = R.transpose(1, 0, 2)
    v = np.asarray(v, dtype=float)
    if v.ndim == 1:
        v = v[:, None]
    return R[:, 0] * v[0] + R[:, 1] * v[1] + R[:, 2] * v[2]


def quat_euler_zyx(q: np.ndarray) -> np.ndarray:
    """Intrinsic ZYX angles (N, 3) (yaw, pitch, roll, rad, each in [−π, π]) of unit quaternions q
    (N, 4), as Rotation.as_euler('ZYX') (its quaternion method; the roll 0 at gimbal lock)."""
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    a, b, c, d = w - y, x + z, y + w, z - x
    half_sum = np.arctan2(b, a)
    half_diff = np.arctan2(d, c)
    mid = 2 * np.arctan2(np.hypot(c, d), np.hypot(a, b))
    lock0 = np.abs(mid) <= 1e-7
    lock_pi = np.abs(mid - math.pi) <= 1e-7
    free = ~(lock0 | lock_pi)
    out = np.zeros(q.shape[:-1] + (3,))
    out[..., 2] = np.where(free, half_sum - half_diff, 0.0)
    out[..., 0] = np.where(free, half_sum + half_diff, np.where(lock0, 2 * half_sum, 2 * half_diff))
    out[..., 1] = mid - math.pi / 2
    out[out < -math.pi] += 2 * math.pi  # one turn added or taken, as scipy (not a modulo)
    out[out > math.pi] -= 2 * math.pi
    return out


def quat_rotvec(q: np.ndarray) -> np.ndarray:
    """Rotation vectors (N, 3) (axis × angle, rad) of unit quaternions q (N, 4), as
    Rotation.as_rotvec (the angle in [0, π]; a series for angles <= 1e-3)."""
    flip = (q[..., 3] < 0) | ((q[..., 3] == 0) & (q[..., 0] < 0))  # w >= 0 (w = 0: x >= 0)
    q = np.where(flip[..., None], -q, q)
    angle = 2 * np.arctan2(np.sqrt(np.sum(q[..., :3] ** 2, axis=-1)), q[..., 3])
    small = angle <= 1e-3
    a2 = angle**2
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(small, 2 + a2 / 12 + 7 * a2**2 / 2880, angle / np.sin(angle / 2.0))
    return scale[..., None] * q[..., :3]


class FlightModel:
    """Continuous aircraft state at any time t (s from the programme start, may be < 0)."""

    RATE_STEP = 1e-3  # s, central-difference half step for body rates

    def __init__(
        self,
        prog: ProgrammeModel,
        atm: Atmosphere,
        airframe: Airframe,
        fly_relative_to_wind: bool = True,
        t_margin: float = 3.0,
    ) -> None:
        self.prog = prog
        self.atm = atm
        self.af = airframe
        self.follow = bool(fly_relative_to_wind)
        # horizontal position: corrected-trapezoid integration on a base grid, Hermite between
        dt = 0.05
        tb = np.arange(-t_margin, prog.duration + t_margin + dt, dt)
        st = self._state(tb, attitude=False)
        v, a = st["v_ned"], st["a_ned"]
        pos = np.zeros((2, tb.size))
        for i in range(2):
            inc = 0.5 * dt * (v[i, 1:] + v[i, :-1]) + dt * dt / 12.0 * (a[i, :-1] - a[i, 1:])
            pos[i, 1:] = np.cumsum(inc)
        # zero at t = 0 exactly
        self._pos = []
        for i in range(2):
            sp = HermiteSpline(tb, pos[i], v[i])
            self._pos.append(HermiteSpline(tb, pos[i] - sp(0.0), v[i]))
        self.t_lo, self.t_hi = tb[0], tb[-1]
        self._M, self._N = _radii(prog.lat0)

    # ------------------------------------------------------------------ core state
    def _state(self, t: np.ndarray, attitude: bool = True) -> dict[str, Any]:
        """Velocity, acceleration, attitude pieces at t (no body rates)."""
        p = self.prog
        V = p.V.eval(t, 0)
        Vd = p.V.eval(t, 1)
        chi = p.chi(t)
        chid = p.chi_rate.eval(t, 0)
        h = p.alt(t)
        hd = p.hdot.eval(t, 0)
        hdd = p.hdot.eval(t, 1)
        bc = p.beta.eval(t, 0)
        sg = hd / V
        if np.any(np.abs(sg) >= 0.9):
            raise ValueError("vertical speed too large for the airspeed")
        gam = np.arcsin(sg)
        cg = np.cos(gam)
        gd = (hdd * V - hd * Vd) / (V * V * cg)
        cx, sx = np.cos(chi), np.sin(chi)
        ew = np.stack([cg * cx, cg * sx, -sg])
        ewd = np.stack([-sg * gd * cx - cg * sx * chid, -sg * gd * sx + cg * cx * chid, -cg * gd])
        v = V * ew
        a = Vd * ew + V * ewd
        if self.follow:
            w, dw = self.atm.mean_wind(h)
            v = v + w
            a = a + dw * hd
        if not attitude:
            return {"v_ned": v, "a_ned": a}
        f = a.copy()
        f[2] -= G0  # specific force, NED
        # force balance in the unbanked wind frame Ry(γ)ᵀRz(χ)ᵀ
        fx1 = cx * f[0] + sx * f[1]
        fy0 = -sx * f[0] + cx * f[1]
        fz0 = sg * fx1 + cg * f[2]
        mu = np.arctan2(fy0, -fz0) + self.af.roll_per_sideslip * bc
        nload = np.hypot(fy0, fz0) / G0
        alpha = self.af.trim_alpha(V, self.atm.density(h), nload)
        tb = np.tan(bc)
        D = np.sqrt(1.0 + np.tan(alpha) ** 2 + tb**2)
        beta_s = np.arcsin(tb / D)
        # R_nb = R_nw(χ, γ, μ)·[Ry(−α)·Rz(β_s)]ᵀ = R_nw·Rz(−β_s)·Ry(α)
        zero = np.zeros_like(chi)
        q_nw = quat_zyx(chi, gam, mu)
        q_wb = quat_zyx(-beta_s, alpha, zero)
        q_nb = quat_mul(q_nw, q_wb)
        return {
            "V": V,
            "chi": chi,
            "gamma": gam,
            "mu": mu,
            "alpha_cmd": alpha,
            "beta_cmd": bc,
            "n": nload,
            "h": h,
            "hd": hd,
            "v_ned": v,
            "a_ned": a,
            "f_ned": f,
            "q_nb": q_nb,
            "R_nb": quat_matrix(q_nb),
        }

    def state(self, t: npt.ArrayLike, rates: bool = True) -> dict[str, Any]:
        """Full INS-point state at times t (1-D array, s from start).

        Keys: V, chi (air-relative track), gamma, mu, alpha_cmd, beta_cmd, n (load factor),
        h (altitude, m), v_ned, a_ned, f_ned (3, N), q_nb (N, 4, scalar last), R_nb (3, 3, N:
        R_nb[:, :, k] maps FRD to NED), roll, pitch, heading
        (rad, heading in [0, 2π)), f_b (specific force, FRD), omega_b (body rates, FRD, rad/s),
        north, east (m from the start point), lat, lon (deg), s (path length through the air, m).
        """
        t = np.asarray(t, dtype=float)
        if t.size and (t.min() < self.t_lo or t.max() > self.t_hi):
            raise ValueError("time outside the simulated programme")
        st = self._state(t)
        q = st["q_nb"]
        eul = quat_euler_zyx(q / np.sqrt(np.sum(q * q, axis=-1, keepdims=True)))
        st["heading"] = np.mod(eul[:, 0], 2.0 * math.pi)
        st["pitch"] = eul[:, 1]
        st["roll"] = eul[:, 2]
        st["f_b"] = rotate(st["R_nb"], st["f_ned"], inverse=True)
        if rates:
            hstep = self.RATE_STEP
            q_m = self._state(t - hstep)["q_nb"]
            q_p = self._state(t + hstep)["q_nb"]
            q_m = q_m * np.array([-1.0, -1.0, -1.0, 1.0])  # conjugate = inverse
            dq = quat_mul(q_m, q_p)
            dq = dq / np.sqrt(np.sum(dq * dq, axis=-1, keepdims=True))
            st["omega_b"] = quat_rotvec(dq).T / (2.0 * hstep)
        st["north"] = self._pos[0](t)
        st["east"] = self._pos[1](t)
        # local tangent plane: constant radii of curvature at the start point (< 100 km legs)
        st["lat"] = self.prog.lat0 + np.degrees(st["north"] / (self._M + self.prog.alt0))
        st["lon"] = self.prog.lon0 + np.degrees(
            st["east"] / ((self._N + self.prog.alt0) * math.cos(math.radians(self.prog.lat0)))
        )
        st["s"] = self.prog.path_length(t)
        return st
