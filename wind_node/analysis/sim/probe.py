"""Forward model of the five-hole probe: true flow → indicated pressures, applying every
installation parameter of the contract (INTERFACE.md) in its physical sense.

Angles: ``alpha``, ``beta`` in radians (Lenschow signs); indicated angles α_i, β_i in degrees
except inside the stagnation-loss term (radians), as the contract says. Pressures in Pa.
Independent of ``wind_node.physics``: only the Installation dataclass is shared.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from wind_node.physics.installation import Installation


def dynamic_pressure(
    tas: np.ndarray, p_s: np.ndarray, T_s: np.ndarray, R: np.ndarray | float, kappa: np.ndarray | float
) -> np.ndarray:
    """Impact pressure q_c (Pa) from TAS by inverting Mallaun et al. Eq. 2 (compressible
    Bernoulli): q_c = p_s[(1 + TAS²(κ−1)/(2κRT_s))^{κ/(κ−1)} − 1]."""
    return p_s * ((1.0 + tas**2 * (kappa - 1.0) / (2.0 * kappa * R * T_s)) ** (kappa / (kappa - 1.0)) - 1.0)


def mach_number(q_c: np.ndarray, p_s: np.ndarray, kappa: np.ndarray | float) -> np.ndarray:
    """Ma from Ma² = 2/(κ−1)[(1 + q_c/p_s)^{(κ−1)/κ} − 1]."""
    return np.sqrt(2.0 / (kappa - 1.0) * ((1.0 + q_c / p_s) ** ((kappa - 1.0) / kappa) - 1.0))


def total_temperature(
    T_s: np.ndarray, mach: np.ndarray, kappa: np.ndarray | float, recovery: float
) -> np.ndarray:
    """T_total = T_s(1 + r(κ−1)/2·Ma²) (K)."""
    return T_s * (1.0 + recovery * (kappa - 1.0) / 2.0 * mach**2)


def _poly(c: Sequence[float], x: np.ndarray) -> np.ndarray:
    out = np.zeros_like(np.asarray(x, dtype=float))
    for i, ci in enumerate(c):
        if ci != 0.0:
            out = out + ci * x**i
    return out


def indicated_angles(
    alpha: np.ndarray, beta: np.ndarray, inst: Installation
) -> tuple[np.ndarray, np.ndarray]:
    """α_i, β_i (deg) from the true angles (rad): α = gain·α_i + offset inverted."""
    a_i = (np.degrees(alpha) - inst.alpha_offset_deg) / inst.alpha_gain
    b_i = (np.degrees(beta) - inst.beta_offset_deg) / inst.beta_gain
    return a_i, b_i


def probe_forward(
    alpha: np.ndarray, beta: np.ndarray, q_c: np.ndarray, mach: np.ndarray, inst: Installation
) -> dict[str, np.ndarray]:
    """Indicated probe quantities from the true flow at the probe.

    alpha, beta (rad), q_c (Pa, true impact pressure), mach (true). Returns dict with
    ``dps`` (static source error p_si − p_s, Pa), ``q_ci``, ``dp_alpha``, ``dp_beta`` (Pa),
    ``alpha_i``, ``beta_i`` (deg). The caller forms p_si = p_s + dps.

    k_factor: dp = angle_i·K·q_ci, K = k0 + k1·Ma (per degree).
    aventech (Delene & Kruse Eqs. 1–3): the ratios r = dp/q_ci solve
    [aα aβ; bα bβ]·r = (α_i − a0, β_i − b0); Δp_s gains C_p·q_ci, C_p = c0 + cα r_α + cβ r_β.
    radome (NCAR form): α_i = a0 + r_α(a1 + a2 Ma), β_i = b0 + r_β(b1 + b2 Ma).
    In every model the three static-error polynomials (true q_c, α_i, β_i in deg) add to Δp_s,
    and q_ci = (q_c − Δp_s)(1 − s(α_i² + β_i²)) with the angles in radians.
    """
    a_i, b_i = indicated_angles(alpha, beta, inst)
    poly = (
        _poly(inst.static_error_poly, q_c)
        + _poly(inst.static_error_beta_poly, b_i)
        + _poly(inst.static_error_alpha_poly, a_i)
    )
    fs = 1.0 - inst.stagnation_loss * (np.radians(a_i) ** 2 + np.radians(b_i) ** 2)
    model = inst.flow_angle_model
    if model == "k_factor":
        dps = poly
        q_ci = (q_c - dps) * fs
        K = inst.k_factor[0] + inst.k_factor[1] * mach
        r_a, r_b = a_i * K, b_i * K
    elif model == "aventech":
        a0, aa, ab, b0, ba, bb, c0, ca, cb = inst.aventech_coefficients
        det = aa * bb - ab * ba
        if abs(det) < 1e-12:
            raise ValueError("aventech_coefficients: [a_alpha a_beta; b_alpha b_beta] is singular")
        x, y = a_i - a0, b_i - b0
        r_a = (bb * x - ab * y) / det
        r_b = (-ba * x + aa * y) / det
        cp = c0 + ca * r_a + cb * r_b
        # q_ci = (q_c − C_p q_ci − poly)·fs, solved in closed form
        q_ci = (q_c - poly) * fs / (1.0 + cp * fs)
        dps = cp * q_ci + poly
    elif model == "radome":
        a0, a1, a2 = inst.radome_alpha
        b0, b1, b2 = inst.radome_beta
        sa = a1 + a2 * mach
        sb = b1 + b2 * mach
        if np.any(np.abs(sa) < 1e-12) or np.any(np.abs(sb) < 1e-12):
            raise ValueError("radome_alpha/radome_beta slope is zero: angles not invertible")
        r_a = (a_i - a0) / sa
        r_b = (b_i - b0) / sb
        dps = poly
        q_ci = (q_c - dps) * fs
    else:
        raise ValueError(f"unknown flow_angle_model {model!r}")
    return {
        "dps": dps,
        "q_ci": q_ci,
        "dp_alpha": r_a * q_ci,
        "dp_beta": r_b * q_ci,
        "alpha_i": a_i,
        "beta_i": b_i,
    }


# ------------------------------------------------------------------ effects outside the contract
@dataclass(frozen=True)
class TubeResonance:
    """Second-order resonance of the pneumatic lines (Mallaun Sect. 5.3: 2 m tubes):
    H(s) = ω_n²/(s² + 2ζω_n s + ω_n²) applied to the chosen probe channels (unity DC gain)."""

    freq_hz: float = 17.0
    damping: float = 0.1
    channels: tuple = ("p_si", "q_ci", "dp_alpha", "dp_beta")

    def validate(self, fs: float) -> None:
        if not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            for v in (self.freq_hz, self.damping)
        ):
            raise ValueError("tube_resonance freq_hz and damping must be numbers")
        if not (0.0 < self.freq_hz < 0.5 * fs):
            raise ValueError(
                f"tube_resonance freq_hz {self.freq_hz} must be in (0, {0.5 * fs}) "
                f"for the {fs} Hz probe rate"
            )
        if not (0.0 < self.damping < 2.0):
            raise ValueError(f"tube_resonance damping {self.damping} outside (0, 2)")
        bad = set(self.channels) - {"p_si", "q_ci", "dp_alpha", "dp_beta"}
        if bad:
            raise ValueError(f"tube_resonance channels unknown: {sorted(bad)}")

    def apply(self, x: np.ndarray, fs: float) -> np.ndarray:
        """Filter a uniformly sampled series (bilinear transform pre-warped at f_n),
        started in steady state so there is no start transient."""
        from scipy import signal  # here: the forward model without this effect needs no scipy

        wn = 2.0 * fs * math.tan(math.pi * self.freq_hz / fs)
        b, a = signal.bilinear([wn * wn], [1.0, 2.0 * self.damping * wn, wn * wn], fs=fs)
        zi = signal.lfilter_zi(b, a) * x[0]
        return signal.lfilter(b, a, x, zi=zi)[0]


@dataclass(frozen=True)
class BoomVibration:
    """Sinusoidal vibration of the probe head (boom bending) seen in α and β at the probe:
    Δα = A_α sin(2πft + φ), Δβ = A_β sin(2πft + φ + π/2). Not an installation parameter."""

    freq_hz: float = 17.3
    alpha_amp_deg: float = 0.1
    beta_amp_deg: float = 0.1
    phase_deg: float = 0.0

    def validate(self) -> None:
        vals = (self.freq_hz, self.alpha_amp_deg, self.beta_amp_deg, self.phase_deg)
        if not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in vals
        ):
            raise ValueError("boom_vibration fields must be numbers")
        if self.freq_hz <= 0:
            raise ValueError("boom_vibration freq_hz must be > 0")
        if abs(self.alpha_amp_deg) > 5 or abs(self.beta_amp_deg) > 5:
            raise ValueError("boom_vibration amplitude over 5 degrees")

    def angles(self, t: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        ph = 2.0 * math.pi * self.freq_hz * np.asarray(t) + math.radians(self.phase_deg)
        return (math.radians(self.alpha_amp_deg) * np.sin(ph), math.radians(self.beta_amp_deg) * np.cos(ph))


@dataclass(frozen=True)
class StaticRollError:
    """A static-pressure error that varies with the bank angle, Δp_si = A·sin(roll) (Pa): e.g. a
    static port on one side of a fuselage or wing pod that sees the crossflow of a banked turn.
    No installation parameter expresses it (the static error polynomials are in q_c, α_i, β_i)."""

    pa: float = 20.0

    def validate(self) -> None:
        if not (
            isinstance(self.pa, (int, float))
            and not isinstance(self.pa, bool)
            and math.isfinite(self.pa)
            and abs(self.pa) <= 2000.0
        ):
            raise ValueError("static_roll_error pa must be a number within ±2000 Pa")

    def delta(self, roll: npt.ArrayLike) -> np.ndarray:
        return self.pa * np.sin(np.asarray(roll, dtype=float))
