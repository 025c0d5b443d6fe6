"""The recording as the diagnosis sees it: estimator runs for any installation, reduced to blocks.

:class:`Evaluator` runs ``physics.estimator`` on the recording's streams for a given installation
(re-aligning only when the delay, heading offset or gap limits change) and returns the
full-rate quantities the diagnosis compares (wind, corrected static pressure, static temperature,
TAS, flow angles). :class:`Blocks` averages full-rate columns over fixed blocks of probe samples
(1 s by default): the systematic mismatches the diagnosis looks for last seconds to minutes, while
sensor noise averages down by the square root of the block's sample count.

Blocks are defined on probe sample indices, not on time, so that runs with a different
``pressure_delay_s`` (whose output times shift) compare the same probe scans.

Speed (a diagnosis runs the estimator ~40 times on the whole recording): the estimator's compiled
kernel (``physics.kernel``, the same numbers as the numpy path to ~1e-14) is used whenever numba's
cache holds it (loading takes ~0.5 s; compiling it would take 30-60 s, so a cold cache leaves the
numpy path), and signatures of several parameters run in threads (the kernel releases the GIL).
"""

from __future__ import annotations

import contextlib
import math
import os
import threading
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from typing import TYPE_CHECKING

import numpy as np

from wind_node.physics import estimator
from wind_node.physics.constants import DEG, G0, R_DRY

if TYPE_CHECKING:
    from wind_node.physics.installation import Installation

# full-rate columns compared between installations
COMPARED = ("u", "v", "w", "p_s", "T_s", "tas", "alpha", "beta")
# stream columns checked against physics.limits before anything is computed (name in LIMITS)
_CHECKED = {
    "probe": ("p_si", "q_ci", "dp_alpha", "dp_beta"),
    "temperature": ("T_total",),
    "humidity": ("rh",),
    "attitude": ("roll", "pitch", "heading", "p", "q", "r"),
    "velocity": ("v_n", "v_e", "v_d"),
    "fix": ("lat", "lon", "alt"),
}
MAX_MISSING_SHARE = 0.5  # more NaN than this in a needed column: nothing can be diagnosed
# the fast paths (compiled estimator when cached, threads); False: the numpy estimator on one
# thread, the reference computation (tools/bench_diagnose.py times both in one invocation)
FAST_PATHS = True


def check_inputs(streams: dict[str, dict[str, np.ndarray]], name: str = "recording") -> dict[str, int]:
    """Refuse inputs that cannot be physical, before they become 560-kPa "mismatches".

    ±inf or a finite value outside ``physics.limits`` in any checked column, or a probe, INS or
    temperature column more than half NaN, raise ValueError with one line naming the recording,
    the column and the count. NaN gaps below that share are the recording's gaps: returned as
    {"stream.column": count} for the report to state."""
    from wind_node.physics.limits import LIMITS, in_range

    gaps = {}
    for st, cols in _CHECKED.items():
        if st not in streams:
            continue
        for c in cols:
            if c not in streams[st]:
                continue
            x = np.asarray(streams[st][c], dtype=float)
            if x.size == 0:
                continue
            nan = np.isnan(x)
            bad = ~nan & ~in_range(c, x)
            if np.any(bad):
                v = x[bad][0]
                lim = LIMITS[c]
                raise ValueError(
                    f"{name}: {int(bad.sum())} non-finite or impossible value(s) in "
                    f"{st}.{c} (e.g. {v:g}; physical range {lim.lo:g}..{lim.hi:g} "
                    f"{lim.unit}): cannot diagnose; mask or remove them"
                )
            n = int(nan.sum())
            if n:
                if st in ("probe", "attitude", "velocity", "temperature") and n > MAX_MISSING_SHARE * x.size:
                    raise ValueError(
                        f"{name}: {st}.{c} is NaN in {n} of {x.size} samples: " f"cannot diagnose"
                    )
                gaps[f"{st}.{c}"] = n
    return gaps


class Evaluator:
    """Estimator runs on one recording (streams as in the internal data model)."""

    def __init__(
        self, streams: dict[str, dict[str, np.ndarray]], inst: Installation, phi_ref: np.ndarray | None = None
    ) -> None:
        self.streams = streams
        self.inst = inst
        self._aligned = {}
        self._palt = {}
        self._runs = {}
        self._lock = threading.Lock()
        # "auto": the kernel once loaded (and, as before, when a recording of >= 1e6 samples
        # makes estimate_aligned compile it)
        if FAST_PATHS:
            kernel_ready()
        self.backend = "auto" if FAST_PATHS else "numpy"
        self.aligned = self.align(inst)
        self.out = estimator.estimate_aligned(self.aligned, inst, backend=self.backend)
        self.runs = 1
        ok = (self.out["flags"] & estimator.NAN_BITS) == 0
        for k in COMPARED:
            ok &= np.isfinite(self.out[k])
        self.valid = ok
        if np.count_nonzero(ok) < 10:
            absent = [k for k in ("probe", "attitude", "velocity", "temperature") if not streams.get(k)]
            raise ValueError(
                "fewer than 10 valid samples: the recording cannot be diagnosed "
                + (
                    f"(no {', '.join(absent)} stream)"
                    if absent
                    else "(check the probe, INS and temperature streams)"
                )
            )
        alt = self.aligned["alt"]
        self.has_alt = bool(np.count_nonzero(np.isfinite(alt[ok])) > 0.5 * np.count_nonzero(ok))
        self.phi_ref = None
        if self.has_alt:
            phi = hydrostatic_exponent(probe_altitude(self.aligned, inst), self.out["T_s"])
            self.phi_ref = float(np.nanmean(phi[ok])) if phi_ref is None else float(phi_ref)
            self.p_scale = np.exp(phi - self.phi_ref)
        self.base = self._columns(self.aligned, self.out, inst)

    def align(self, inst: Installation) -> dict[str, np.ndarray]:
        key = (inst.pressure_delay_s, inst.heading_offset_deg, inst.ins_max_gap_s, inst.slow_max_gap_s)
        a = self._aligned.get(key)
        if a is None:
            if len(self._aligned) > 6:  # finite differences come in pairs: keep few
                self._aligned.clear()
            a = estimator.align(self.streams, inst)
            self._aligned[key] = a
        return a

    def _probe_altitude(self, a, inst):
        """probe_altitude, kept per aligned input and lever arm (most runs change neither)."""
        key = (id(a), tuple(float(c) for c in inst.lever_arm))
        hit = self._palt.get(key)
        if hit is None or hit[0] is not a:
            if len(self._palt) > 8:
                self._palt.clear()
            hit = self._palt[key] = (a, probe_altitude(a, inst))
        return hit[1]

    def _columns(self, a, out, inst):
        cols = {k: out[k] for k in COMPARED}
        if self.phi_ref is not None:
            # static pressure reduced along the probe's own altitude (which moves with the lever
            # arm): p_s exp(Phi) is constant in a hydrostatic atmosphere
            phi = hydrostatic_exponent(self._probe_altitude(a, inst), out["T_s"])
            cols["p_red"] = out["p_s"] * np.exp(phi - self.phi_ref)
        return cols

    def run(self, inst: Installation) -> dict[str, np.ndarray]:
        """Full-rate compared columns for an installation; NaN samples take the base values.
        The last few results are kept (the fit re-evaluates the installations it chose; the
        arrays are shared, not to be changed)."""
        if inst == self.inst:
            return self.base
        try:
            hit = self._runs.get(inst)
        except TypeError:  # an Installation built with lists is not hashable
            hit = None
        if hit is not None:
            return hit
        cols = self._run(inst)
        try:
            if len(self._runs) >= 4:
                self._runs.pop(next(iter(self._runs)))
            self._runs[inst] = cols
        except (TypeError, KeyError, StopIteration, RuntimeError):
            pass
        return cols

    def _run(self, inst):
        a = self.align(inst)
        out = estimator.estimate_aligned(a, inst, backend=self.backend)
        with self._lock:
            self.runs += 1
        cols = self._columns(a, out, inst)
        for k, v in cols.items():
            bad = ~np.isfinite(v)
            if bad.any():
                v = v.copy()
                v[bad] = self.base[k][bad]
                cols[k] = v
        return cols

    def run_full(self, inst: Installation) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """(aligned, estimator output) of an installation (for the forward simulation)."""
        if inst == self.inst:
            return self.aligned, self.out
        a = self.align(inst)
        return a, estimator.estimate_aligned(a, inst, backend=self.backend)

    def difference(self, inst_a: Installation, inst_b: Installation) -> dict[str, np.ndarray]:
        """run(inst_a) - run(inst_b) per compared column (full rate): a signature's numerator.
        Block means of it equal the difference of the two runs' block means (both are linear);
        taking the difference first saves a block mean and loses fewer digits."""
        xa = self.run(inst_a)
        xb = self.run(inst_b)
        return {k: xa[k] - xb[k] for k in xa}


def kernel_ready() -> bool:
    """True when the estimator's compiled kernel is (now) loaded in this process: loaded from
    numba's cache when the cache holds it (~0.5 s); never compiled here (30-60 s: the numpy
    path, the same numbers to ~1e-14, does a diagnosis in less). ``estimate_aligned`` then takes
    the kernel by itself ("auto" backend)."""
    k = estimator.kernel
    if not k.available():
        return False
    if k.is_warm():
        return True
    try:
        if not k._cached():
            return False
        # one sample through the estimator's loop loads just it (k.warm_up would also load the
        # live node's scan and covariance functions: ~3x the time)
        from wind_node.physics.installation import Installation

        F, I = estimator.kernel_parameters(Installation())  # noqa: E741
        k.run(
            [np.ones(1) for _ in k.IN_ORDER],
            [np.empty(1) for _ in k.OUT_ORDER],
            np.zeros(1, dtype=np.uint32),
            np.zeros(1, dtype=np.uint32),
            F,
            I,
            1,
        )
    except Exception as exc:  # noqa: BLE001 - a load failure: numpy serves
        k.disable(f"{type(exc).__name__}: {exc}".splitlines()[0])
        return False
    return k.is_warm()


def workers() -> int:
    """Threads for independent estimator runs: the cores this process may use, at most 4."""
    try:
        n = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        n = os.cpu_count() or 1
    return max(1, min(4, n))


def single_blas() -> contextlib.AbstractContextManager:
    """Context in which BLAS (OpenBLAS) runs on one thread. The diagnosis's matrices are small
    (10^4 x 60): a second BLAS thread gains nothing there and, on a busy machine or beside the
    estimator's own threads, multiplied their time by 5-25 (measured on this 2-core host)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # optional at run time: the same numbers, only slower on a busy host
        return contextlib.nullcontext()
    return threadpool_limits(1, user_api="blas")


def thread_map(func: Callable, items: Iterable, threads: int | None = None) -> list:
    """[func(x) for x in items], in a thread pool (order kept). Worth it where func spends its
    time in code that releases the GIL (the estimator kernel, large numpy operations)."""
    items = list(items)
    threads = (workers() if FAST_PATHS else 1) if threads is None else threads
    if threads <= 1 or len(items) <= 1:
        return [func(x) for x in items]
    with ThreadPoolExecutor(max_workers=min(threads, len(items))) as pool:
        return list(pool.map(func, items))


class Blocks:
    """Averaging of full-rate columns over blocks of ``block_s`` seconds of probe samples."""

    def __init__(self, t: np.ndarray, valid: np.ndarray, block_s: float = 1.0, min_fill: float = 0.5) -> None:
        t = np.asarray(t, dtype=float)
        n = t.size
        dt = np.nanmedian(np.diff(t)) if n > 1 else 1.0
        if not np.isfinite(dt) or dt <= 0:
            dt = 1.0
        self.dt = float(dt)
        per = max(1, int(round(block_s / dt)))
        self.per = per
        self.block_s = per * dt
        self.nb = max(1, int(math.ceil(n / per)))
        self.n = n
        self.index = np.minimum(np.arange(n) // per, self.nb - 1)
        self.sample_valid = np.asarray(valid, dtype=bool)
        w = self.sample_valid.astype(float)
        self.count = np.bincount(self.index, weights=w, minlength=self.nb)
        full = np.bincount(self.index, minlength=self.nb).astype(float)
        self.valid = self.count >= np.maximum(1.0, min_fill * full)
        self._w = w
        self._inv = np.where(self.count > 0, 1.0 / np.maximum(self.count, 1.0), 0.0)
        self.t = self.mean(t)

    def _sums(self, x):
        """Sum of x over each block (x of the samples' length; blocks are consecutive runs of
        ``per`` samples, the last one shorter): a reshape, not a scatter."""
        n, per, nb = self.n, self.per, self.nb
        if n == nb * per:
            return x.reshape(nb, per).sum(axis=1)
        s = np.empty(nb)
        k = (nb - 1) * per
        s[:-1] = x[:k].reshape(nb - 1, per).sum(axis=1)
        s[-1] = x[k:].sum()
        return s

    def mean(self, x: np.ndarray) -> np.ndarray:
        """Block means over valid samples (NaN samples count as missing); invalid blocks NaN."""
        x = np.asarray(x, dtype=float)
        if x.shape != (self.n,):
            raise ValueError(f"block mean of {x.shape} samples, blocks of {self.n}")
        fin = np.isfinite(x)
        if fin.all():  # the common case: the valid samples' count is known
            s = self._sums(np.where(self.sample_valid, x, 0.0))
            c = self.count
        else:
            good = self.sample_valid & fin
            s = self._sums(np.where(good, x, 0.0))
            c = self._sums(good.astype(float))
        with np.errstate(invalid="ignore", divide="ignore"):
            m = s / c
        m[~self.valid | (c == 0)] = np.nan
        return m

    def circular_mean(self, angle: np.ndarray) -> np.ndarray:
        s = self.mean(np.sin(angle))
        c = self.mean(np.cos(angle))
        return np.mod(np.arctan2(s, c), 2.0 * math.pi)

    def expand(self, xb: np.ndarray) -> np.ndarray:
        """Block values back to samples."""
        return np.asarray(xb)[self.index]


def probe_altitude(a: dict[str, np.ndarray], inst: Installation) -> np.ndarray:
    """Altitude of the probe (m): INS altitude minus the down component of R_nb * lever arm."""
    lx, ly, lz = (float(c) for c in inst.lever_arm)
    sr, cr = np.sin(a["roll"]), np.cos(a["roll"])
    sp, cp = np.sin(a["pitch"]), np.cos(a["pitch"])
    down = -sp * lx + sr * cp * ly + cr * cp * lz
    return a["alt"] - down


def hydrostatic_exponent(h: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Phi(t) = integral of g dh / (R_d T) along the flight (dimensionless), Phi(0) = 0.

    p_s exp(Phi) is constant in a hydrostatic atmosphere (Mallaun et al. 2015, Eq. 12 in
    differential form), whatever the altitude changes; NaN stretches hold the last value."""
    h = np.asarray(h, dtype=float)
    T = np.asarray(T, dtype=float)
    good = np.isfinite(h) & np.isfinite(T) & (T > 100.0)
    if not good.any():
        return np.zeros_like(h)
    idx = np.flatnonzero(good)
    hh = np.interp(np.arange(h.size), idx, h[idx])
    TT = np.interp(np.arange(h.size), idx, T[idx])
    dphi = np.zeros_like(hh)
    dphi[1:] = G0 * np.diff(hh) / (R_DRY * 0.5 * (TT[1:] + TT[:-1]))
    return np.cumsum(dphi)


def block_drivers(
    blocks: Blocks, a: dict[str, np.ndarray], out: dict[str, np.ndarray], inst: Installation
) -> dict[str, np.ndarray]:
    """Block means of the motion and flow quantities the diagnosis regresses on and plots."""
    d = {"t": blocks.t}
    d["heading"] = blocks.circular_mean(a["heading"])
    for k in ("roll", "pitch", "p", "q", "r", "alt"):
        d[k] = blocks.mean(a[k])
    d["v_z"] = blocks.mean(-a["v_d"])
    for k in ("alpha_i", "beta_i", "q_c", "mach", "tas", "T_s", "p_s"):
        d[k] = blocks.mean(out[k])
    d["rh"] = blocks.mean(a["rh"])
    d["alpha_deg"] = blocks.mean(out["alpha"]) / DEG
    d["beta_deg"] = blocks.mean(out["beta"]) / DEG
    bt = blocks.block_s
    for k in ("alpha_i", "beta_i", "tas", "pitch", "heading"):
        x = d[k] if k != "heading" else np.unwrap(np.nan_to_num(d["heading"]))
        g = np.full_like(x, np.nan)
        if x.size > 2:
            g[1:-1] = (x[2:] - x[:-2]) / (2.0 * bt)
        d["d_" + k] = g
    # the same from the INS and a smooth (61 s) wind: gusts do not move them, manoeuvres do
    from wind_node.physics import frames

    def smooth(x, n=61):
        n = max(1, min(n, x.size - (1 - x.size % 2)))  # odd and no longer than x
        good = np.isfinite(x)
        k = np.ones(n)
        num = np.convolve(np.where(good, x, 0.0), k, "same")
        den = np.convolve(good.astype(float), k, "same")
        with np.errstate(invalid="ignore", divide="ignore"):
            return num / den

    n61 = max(3, int(round(61.0 / blocks.block_s)) | 1)
    wu, wv, ww = (smooth(blocks.mean(out[k]), n61) for k in ("u", "v", "w"))
    vn, ve, vd = (blocks.mean(a[k]) for k in ("v_n", "v_e", "v_d"))
    bx, by, bz = frames.ned_to_body(vn - wv, ve - wu, vd + ww, d["roll"], d["pitch"], d["heading"])
    d["beta_kin"] = np.degrees(np.arctan2(by, bx))
    # the same in radians, and the angle of attack: regressors of the locate test that a gust
    # does not move (the measured alpha_i, beta_i carry the turbulence the wind residual holds)
    d["beta_kin_rad"] = np.arctan2(by, bx)
    d["alpha_kin"] = np.arctan2(bz, bx)
    g = np.full_like(bx, np.nan)
    if bx.size > 2:
        g[1:-1] = (d["beta_kin_rad"][2:] - d["beta_kin_rad"][:-2]) / (2.0 * bt)
    d["d_beta_kin"] = g
    d["tas_kin"] = np.sqrt(bx * bx + by * by + bz * bz)
    d["mach2"] = d["mach"] ** 2
    d["flow2"] = d["alpha_i"] ** 2 + d["beta_i"] ** 2
    return d
