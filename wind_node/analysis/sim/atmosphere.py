"""Simulator atmosphere: ISA-like hydrostatic p and T, humidity, mean wind profile, turbulence.

Written independently of ``wind_node.physics`` (the estimator): the truth of the simulation.
Heights are ellipsoidal altitudes in metres; ``ground_alt`` is the surface where p0 and T0 hold.
Winds here are NED vectors (m/s, the direction the air moves TO); profiles are given with the
meteorological direction the wind blows FROM (degrees true).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from wind_node.analysis.sim.hermite import pchip

# the constants are shared facts (physics.constants), the equations here are written anew
from wind_node.physics.constants import BOLTON_A_PA, BOLTON_B, BOLTON_C_K, G0, T0_C
from wind_node.physics.constants import CP_DRY as CP_D
from wind_node.physics.constants import CV_DRY as CV_D
from wind_node.physics.constants import MW_OVER_MD as EPS_W  # M_w / M_d
from wind_node.physics.constants import R_DRY as R_D  # J/(kg K), dry air (brief; ISA uses 287.053)

TURBULENCE_MODELS = ("dryden", "von_karman")


def _real(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def e_sat(T: npt.ArrayLike) -> np.ndarray:
    """Saturation vapour pressure over water (Pa), Bolton (1980): 611.2·exp(17.67·Tc/(Tc+243.5))."""
    T = np.asarray(T, dtype=float)
    return BOLTON_A_PA * np.exp(BOLTON_B * (T - T0_C) / (T - BOLTON_C_K))


def moist_air(
    p: npt.ArrayLike, T: npt.ArrayLike, rh: npt.ArrayLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Gas constant, κ, c_p, c_v of moist air (NCAR nimbus gas_const.c form).

    p (Pa), T (K), rh (0..1). x = e/p the vapour mole fraction;
    R = R_d/(1 + (M_w/M_d − 1)x); c_v = c_vd (R/R_d)(1 + x/5); c_p = c_pd (R/R_d)(1 + x/7).
    Returns (R, kappa, cp, cv) arrays.
    """
    x = np.asarray(rh, dtype=float) * e_sat(T) / np.asarray(p, dtype=float)
    fr = 1.0 / (1.0 + (EPS_W - 1.0) * x)
    R = R_D * fr
    cv = CV_D * fr * (1.0 + x / 5.0)
    cp = CP_D * fr * (1.0 + x / 7.0)
    return R, cp / cv, cp, cv


@dataclass(frozen=True)
class Turbulence:
    """Frozen turbulence along the flight path (MIL-F-8785C / MIL-HDBK-1797 spectra).

    Components in path axes: along the air-relative track, across it (to the right), vertical (up).
    ``sigma`` (m/s) and ``length_scale`` L (m) per component. The integral scale of the
    along-path component is L, that of the transverse components L/2 (the standard's definition).
    ``model``: 'dryden' (rational spectra) or 'von_karman'. All sigma zero = laminar.
    """

    sigma: tuple = (0.0, 0.0, 0.0)
    length_scale: tuple = (300.0, 300.0, 300.0)
    model: str = "dryden"

    @classmethod
    def isotropic(cls, sigma: float, length_scale: float = 300.0, model: str = "dryden") -> Turbulence:
        return cls((sigma,) * 3, (length_scale,) * 3, model)

    @property
    def active(self) -> bool:
        return any(s > 0 for s in self.sigma)

    def validate(self) -> None:
        if not all(_real(x) for x in tuple(self.sigma) + tuple(self.length_scale)):
            raise ValueError("turbulence sigma and length_scale must be numbers")
        if self.model not in TURBULENCE_MODELS:
            raise ValueError(f"turbulence model must be one of {TURBULENCE_MODELS}, " f"not {self.model!r}")
        if len(self.sigma) != 3 or len(self.length_scale) != 3:
            raise ValueError("turbulence sigma and length_scale need 3 numbers each")
        if any((not math.isfinite(s)) or s < 0 for s in self.sigma):
            raise ValueError("turbulence sigma must be finite and >= 0")
        if any((not math.isfinite(L)) or L <= 0 for L in self.length_scale):
            raise ValueError("turbulence length_scale must be > 0")


def turbulence_spectrum(
    omega: npt.ArrayLike, sigma: float, L: float, model: str, transverse: bool
) -> np.ndarray:
    """One-sided spatial spectrum Φ(Ω) (m³/s² per rad/m), ∫₀^∞ Φ dΩ = σ²."""
    om = np.asarray(omega, dtype=float)
    if model == "dryden":
        x2 = (L * om) ** 2
        if transverse:
            return sigma**2 * (L / math.pi) * (1.0 + 3.0 * x2) / (1.0 + x2) ** 2
        return sigma**2 * (2.0 * L / math.pi) / (1.0 + x2)
    a2 = (1.339 * L * om) ** 2
    if transverse:
        return sigma**2 * (L / math.pi) * (1.0 + 8.0 / 3.0 * a2) / (1.0 + a2) ** (11.0 / 6.0)
    return sigma**2 * (2.0 * L / math.pi) / (1.0 + a2) ** (5.0 / 6.0)


def fast_len_real(n: int) -> int:
    """The least 5-smooth integer (2^a 3^b 5^c) >= n: scipy.fft.next_fast_len(n, real=True), an
    FFT length pocketfft is fast at. Here, and numpy.fft (bit-equal to scipy.fft's, the same
    pocketfft), because importing scipy.fft costs ~0.9 s of CPU on ``windcomp run``'s first start."""
    if n <= 6:
        return max(int(n), 1)
    best = 1 << (int(n) - 1).bit_length()  # the next power of 2
    f5 = 1
    while f5 < best:
        f35 = f5
        while f35 < best:
            f = f35
            while f < n:
                f *= 2
            best = min(best, f)
            f35 *= 3
        f5 *= 5
    return best


class TurbulenceField:
    """Gaussian frozen turbulence on a uniform path grid, synthesised by FFT filtering of white
    noise (|H|² = π Φ / ds), evaluated by linear interpolation at any path coordinate."""

    def __init__(
        self, turb: Turbulence, s_min: float, s_max: float, ds: float, rng: np.random.Generator
    ) -> None:
        turb.validate()
        self.turb = turb
        pad = 10.0 * max(turb.length_scale)
        self.s0 = s_min - 2.0 * ds
        n = int(math.ceil((s_max - s_min + 4.0 * ds + pad) / ds)) + 1
        n = fast_len_real(n)
        self.ds = ds
        self.n = n
        om = 2.0 * math.pi * np.fft.rfftfreq(n, d=ds)
        self.values = np.zeros((3, n))
        for i in range(3):
            sig = turb.sigma[i]
            white = rng.standard_normal(n)  # drawn even for sigma 0: realisations stay paired
            if sig <= 0:
                continue
            phi = turbulence_spectrum(om, sig, turb.length_scale[i], turb.model, transverse=i > 0)
            self.values[i] = np.fft.irfft(np.fft.rfft(white) * np.sqrt(math.pi * phi / ds), n=n)
        self.grid_end = self.s0 + (n - 1) * ds

    def __call__(self, s: npt.ArrayLike) -> np.ndarray:
        """(3, N) along, across (right), up components (m/s) at path coordinates s (m)."""
        s = np.asarray(s, dtype=float)
        x = (s - self.s0) / self.ds
        if x.size and (x.min() < 0 or x.max() > self.n - 1):
            raise ValueError("path coordinate outside the turbulence grid")
        i = np.clip(np.floor(x).astype(np.int64), 0, self.n - 2)
        f = x - i
        v = self.values
        return v[:, i] * (1.0 - f) + v[:, i + 1] * f


@dataclass(frozen=True)
class Atmosphere:
    """ISA-like atmosphere.

    T(h) = T0 + lapse_rate·(h − ground_alt); p hydrostatic with dry R (the virtual-temperature
    correction is < 1 Pa per 30 m at moderate humidity and is left out).
    ``wind_profile``: rows (alt_m, speed_ms, from_deg), interpolated (PCHIP) in height, held
    constant outside the table. ``w_mean``: mean vertical wind (m/s, up; the aircraft does not
    follow it). ``rh`` relative humidity over water (0..1) at the ground, ``rh_gradient`` per m.
    """

    p0: float = 101325.0
    T0: float = 288.15
    lapse_rate: float = -0.0065
    ground_alt: float = 0.0
    rh: float = 0.5
    rh_gradient: float = 0.0
    wind_profile: tuple = ((0.0, 0.0, 270.0),)
    w_mean: float = 0.0
    turbulence: Turbulence = field(default_factory=Turbulence)
    w_slow_sigma: float = 0.0
    w_slow_time_s: float = 300.0
    wind_drift_per_h: tuple = (0.0, 0.0)
    wind_slow_sigma: float = 0.0
    wind_slow_time_s: float = 600.0

    @property
    def varies(self) -> bool:
        """Whether the mean air changes over the flight (slow vertical wind, drift)."""
        return bool(
            self.w_slow_sigma > 0 or self.wind_slow_sigma > 0 or any(x != 0 for x in self.wind_drift_per_h)
        )

    def validate(self) -> None:
        for k in (
            "p0",
            "T0",
            "lapse_rate",
            "ground_alt",
            "rh",
            "rh_gradient",
            "w_mean",
            "w_slow_sigma",
            "w_slow_time_s",
            "wind_slow_sigma",
            "wind_slow_time_s",
        ):
            if not _real(getattr(self, k)):
                raise ValueError(f"atmosphere {k} must be a finite number, " f"got {getattr(self, k)!r}")
        if not isinstance(self.turbulence, Turbulence):
            raise ValueError("atmosphere turbulence must be a Turbulence")
        if not (20000.0 <= self.p0 <= 120000.0):
            raise ValueError(f"atmosphere p0 {self.p0} Pa outside 20000..120000")
        if not (180.0 <= self.T0 <= 340.0):
            raise ValueError(f"atmosphere T0 {self.T0} K outside 180..340")
        if not (-0.02 <= self.lapse_rate <= 0.02):
            raise ValueError(f"lapse_rate {self.lapse_rate} K/m outside ±0.02")
        if not (0.0 <= self.rh <= 1.0):
            raise ValueError(f"rh {self.rh} outside 0..1")
        if not self.wind_profile:
            raise ValueError("wind_profile needs at least one row (alt_m, speed_ms, from_deg)")
        for row in self.wind_profile:
            if len(row) != 3 or not all(_real(x) for x in row):
                raise ValueError(f"wind_profile row {row!r} must be (alt_m, speed_ms, from_deg)")
            if row[1] < 0:
                raise ValueError(f"wind speed {row[1]} < 0 in wind_profile")
        if not (0.0 <= self.w_slow_sigma <= 5.0 and 0.0 <= self.wind_slow_sigma <= 10.0):
            raise ValueError("w_slow_sigma must be in 0..5 m/s and wind_slow_sigma in 0..10 m/s")
        if not (10.0 <= self.w_slow_time_s <= 1e5 and 10.0 <= self.wind_slow_time_s <= 1e5):
            raise ValueError("w_slow_time_s and wind_slow_time_s must be in 10..1e5 s")
        wd = self.wind_drift_per_h
        if len(wd) != 2 or not all(_real(x) and abs(x) <= 100.0 for x in wd):
            raise ValueError(f"wind_drift_per_h {wd!r} must be (north, east) within ±100 m/s per h")
        hs = [r[0] for r in self.wind_profile]
        if any(b <= a for a, b in zip(hs, hs[1:])):
            raise ValueError("wind_profile altitudes must increase")
        self.turbulence.validate()

    # --- thermodynamics
    def temperature(self, h: npt.ArrayLike) -> np.ndarray:
        return self.T0 + self.lapse_rate * (np.asarray(h, dtype=float) - self.ground_alt)

    def pressure(self, h: npt.ArrayLike) -> np.ndarray:
        dh = np.asarray(h, dtype=float) - self.ground_alt
        if abs(self.lapse_rate) < 1e-9:
            return self.p0 * np.exp(-G0 * dh / (R_D * self.T0))
        T = self.T0 + self.lapse_rate * dh
        return self.p0 * (T / self.T0) ** (-G0 / (R_D * self.lapse_rate))

    def humidity(self, h: npt.ArrayLike) -> np.ndarray:
        dh = np.asarray(h, dtype=float) - self.ground_alt
        return np.clip(self.rh + self.rh_gradient * dh, 0.0, 1.0)

    def density(self, h: npt.ArrayLike) -> np.ndarray:
        """Dry-air density (kg/m³), used only for the aircraft's trim."""
        return self.pressure(h) / (R_D * self.temperature(h))

    # --- wind
    def _profile(self) -> tuple[tuple | None, np.ndarray | None]:
        rows = np.asarray(self.wind_profile, dtype=float)
        if rows.shape[0] == 1:
            return None, rows[0]
        h = rows[:, 0]
        frm = np.radians(rows[:, 2])
        # blow-to vector components, interpolated smoothly (C1) in height
        vn = -rows[:, 1] * np.cos(frm)
        ve = -rows[:, 1] * np.sin(frm)
        return (
            pchip(h, vn, extrapolate=False),
            pchip(h, ve, extrapolate=False),
            h[0],
            h[-1],
        ), None

    def mean_wind(self, h: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Horizontal mean wind (NED, m/s) and its height derivative (1/s): two (3, N) arrays."""
        h = np.asarray(h, dtype=float)
        interp, const = self._profile_cached()
        w = np.zeros((3,) + h.shape)
        dw = np.zeros((3,) + h.shape)
        if interp is None:
            frm = math.radians(const[2])
            w[0] = -const[1] * math.cos(frm)
            w[1] = -const[1] * math.sin(frm)
            return w, dw
        fn, fe, hlo, hhi = interp
        hc = np.clip(h, hlo, hhi)
        inside = (h > hlo) & (h < hhi)
        w[0] = fn(hc)
        w[1] = fe(hc)
        dw[0] = np.where(inside, fn(hc, 1), 0.0)
        dw[1] = np.where(inside, fe(hc, 1), 0.0)
        return w, dw

    def _profile_cached(self) -> tuple[tuple | None, np.ndarray | None]:
        cache = self.__dict__.get("_pcache")
        if cache is None:
            cache = self._profile()
            object.__setattr__(self, "_pcache", cache)
        return cache


def slow_process(t: npt.ArrayLike, time_s: float, rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` independent zero-mean, unit-variance Gaussian processes at times t (s) with a
    Gaussian correlation exp(-dt²/(2 time_s²)): white noise on a grid of time_s/20, smoothed with
    a Gaussian kernel of σ time_s/√2 (the autocorrelation of that kernel is the one above)."""
    t = np.asarray(t, dtype=float)
    dt = time_s / 20.0
    pad = 4.0 * time_s
    t0 = float(t.min()) - pad
    m = int(math.ceil((float(t.max()) + pad - t0) / dt)) + 1
    grid = t0 + dt * np.arange(m)
    sk = time_s / math.sqrt(2.0) / dt
    half = int(math.ceil(4.0 * sk))
    k = np.exp(-0.5 * (np.arange(-half, half + 1) / sk) ** 2)
    k /= math.sqrt(np.sum(k * k))
    out = np.empty((n, t.size))
    for i in range(n):
        x = np.convolve(rng.standard_normal(m + 2 * half), k, mode="valid")
        out[i] = np.interp(t, grid, x)
    return out


class SlowAir:
    """The slowly changing part of the mean air (NED wind, m/s) at relative times t (s).

    ``rng``: a generator of its own; the processes are drawn once over [t_lo, t_hi] on their own
    grids, so any set of sample times sees the same realisation."""

    def __init__(self, atm: Atmosphere, t_lo: float, t_hi: float, rng: np.random.Generator) -> None:
        self.atm = atm
        span = np.array([t_lo, t_hi], dtype=float)
        self._t = np.linspace(t_lo, t_hi, max(2, int(math.ceil((t_hi - t_lo) / 1.0)) + 1))
        # draws in a fixed order whatever is switched on
        w = slow_process(self._t, atm.w_slow_time_s, rng, 1)[0]
        h = slow_process(self._t, atm.wind_slow_time_s, rng, 2)
        self._w = atm.w_slow_sigma * w
        self._h = atm.wind_slow_sigma * h
        self.span = span

    def __call__(self, t: npt.ArrayLike) -> np.ndarray:
        """(3, N) NED wind added to the profile's: north, east (drift + slow), down (−w)."""
        t = np.asarray(t, dtype=float)
        a = self.atm
        out = np.zeros((3,) + t.shape)
        out[0] = a.wind_drift_per_h[0] * t / 3600.0 + np.interp(t, self._t, self._h[0])
        out[1] = a.wind_drift_per_h[1] * t / 3600.0 + np.interp(t, self._t, self._h[1])
        out[2] = -np.interp(t, self._t, self._w)
        return out
