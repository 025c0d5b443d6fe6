"""Sensor noise and sample rates of the simulated recording.

Default σ are the overall uncertainties of Mallaun et al. (2015) Table 3, used as white noise:
static pressure 0.25 hPa, dynamic 0.15 hPa, differential 0.1 hPa, position/altitude 0.05 m,
velocity 0.005 m/s, roll/pitch 0.004°, heading 0.01°, total temperature 0.15 K, humidity 3 % RH.
Body rates and specific force are not in Table 3: their σ are assumed small (see fields).
Each channel draws from its own generator spawned from the simulation seed, so switching one
channel or effect does not change the others' noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

NOISE_CHANNELS = (
    "p_si",
    "q_ci",
    "dp_alpha",
    "dp_beta",
    "T_total",
    "rh",
    "roll",
    "pitch",
    "heading",
    "p",
    "q",
    "r",
    "a_x",
    "a_y",
    "a_z",
    "v_n",
    "v_e",
    "v_d",
    "lat",
    "lon",
    "alt",
)
# the turbulence field takes generator index len(NOISE_CHANNELS)
RNG_NAMES = NOISE_CHANNELS + ("turbulence",)


def _real(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


@dataclass(frozen=True)
class Noise:
    """White-noise σ per reading; ``enabled=False`` gives exact readings."""

    enabled: bool = True
    p_si: float = 25.0  # Pa
    q_ci: float = 15.0  # Pa
    dp: float = 10.0  # Pa, dp_alpha and dp_beta
    position: float = 0.05  # m, horizontal and altitude
    velocity: float = 0.005  # m/s, each NED component
    roll_pitch_deg: float = 0.004
    heading_deg: float = 0.01
    T_total: float = 0.15  # K
    rh: float = 0.03  # 0..1
    rates: float = 1e-4  # rad/s (assumed: navigation-grade gyro output)
    accel: float = 0.005  # m/s² (assumed)
    # slowly varying errors (0: none), Gaussian processes of the given time scale, each from a
    # generator of its own (``slow_generator``) so that the white noise above stays as it was
    alt_slow: float = 0.0  # m, GPS altitude error (SBAS/PPP: 0.3-1 m over minutes)
    alt_slow_time_s: float = 120.0
    velocity_slow: float = 0.0  # m/s, INS velocity error per NED component (Schuler-like)
    velocity_slow_time_s: float = 600.0

    def validate(self) -> None:
        if not isinstance(self.enabled, bool):
            raise ValueError(f"noise enabled must be true or false, got {self.enabled!r}")
        for k, v in self.__dict__.items():
            if k != "enabled" and (not _real(v) or v < 0):
                raise ValueError(f"noise {k} must be a finite number >= 0, got {v!r}")

    def sigma(self, channel: str) -> float:
        """σ of one stream column in its SI unit (radians for angles, degrees for lat/lon
        are handled by the caller: 'lat'/'lon' here return metres)."""
        if not self.enabled:
            return 0.0
        table = {
            "p_si": self.p_si,
            "q_ci": self.q_ci,
            "dp_alpha": self.dp,
            "dp_beta": self.dp,
            "T_total": self.T_total,
            "rh": self.rh,
            "roll": math.radians(self.roll_pitch_deg),
            "pitch": math.radians(self.roll_pitch_deg),
            "heading": math.radians(self.heading_deg),
            "p": self.rates,
            "q": self.rates,
            "r": self.rates,
            "a_x": self.accel,
            "a_y": self.accel,
            "a_z": self.accel,
            "v_n": self.velocity,
            "v_e": self.velocity,
            "v_d": self.velocity,
            "lat": self.position,
            "lon": self.position,
            "alt": self.position,
        }
        return table[channel]


@dataclass(frozen=True)
class Rates:
    """Sample rates (Hz) of the streams (INTERFACE.md: probe 100 Hz, INS 50–200 Hz)."""

    probe: float = 100.0
    ins: float = 100.0
    fix: float = 10.0
    temperature: float = 20.0
    humidity: float = 20.0

    def validate(self) -> None:
        for k, v in self.__dict__.items():
            if not (_real(v) and 0.1 <= v <= 2000.0):
                raise ValueError(f"rate {k} = {v!r} Hz: needs a number in 0.1..2000")


def generators(seed: int) -> dict[str, np.random.Generator]:
    """One numpy Generator per channel name, spawned from ``default_rng(seed)``'s seed sequence."""
    ss = np.random.SeedSequence(int(seed))
    children = ss.spawn(len(RNG_NAMES))
    return {name: np.random.default_rng(c) for name, c in zip(RNG_NAMES, children)}


def slow_generator(seed: int, which: int) -> np.random.Generator:
    """Generator of the slow air (which 0) and the slow sensor errors (1: GPS altitude,
    2: INS velocity): seeded from (seed, 0x51, which), independent of ``generators(seed)``."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), 0x51, int(which)]))


def add_noise(x: np.ndarray, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """x + N(0, σ²); the draw is made even for σ = 0 so realisations stay aligned."""
    e = rng.standard_normal(np.shape(x))
    return x + sigma * e if sigma > 0 else np.array(x, dtype=float, copy=True)
