"""Shared pieces of the in-flight calibration: result objects, intervals, fast running statistics.

Everything here is plain numpy on 1-D float64 arrays (the "aligned" and "air" column dicts of the
estimator). Times in seconds, angles in radians unless a name ends in ``_deg``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Collection, Iterable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal, TypeVar

import numpy as np
import numpy.typing as npt
from numpy.typing import ArrayLike

if TYPE_CHECKING:
    from wind_node.physics.installation import Installation

T = TypeVar("T")

METHODS = ("dlr", "und", "aventech")  # the calibrations, in the order they are reported


class CalibrationError(ValueError):
    """A calibration input that cannot be used (one-line reason)."""


@dataclass
class Interval:
    """A labelled manoeuvre interval [t_start, t_end] (s, probe time)."""

    label: str
    t_start: float
    t_end: float
    info: dict = field(default_factory=dict)

    @property
    def duration(self) -> float:
        return self.t_end - self.t_start

    def to_dict(self) -> dict:
        return {
            "label": self.label,
            "t_start": float(self.t_start),
            "t_end": float(self.t_end),
            **{k: _plain(v) for k, v in self.info.items()},
        }


@dataclass
class StepResult:
    """What one calibration step used, found and how sure it is, or why it refused.

    ``found`` and ``sigma`` map installation parameter names (or derived quantities) to values;
    ``points`` holds the arrays the report plots (fit points and residuals); ``applied`` tells
    whether the step's result went into the fitted installation.
    """

    name: str
    method: str
    title: str
    ok: bool = False
    reason: str = ""
    intervals: list = field(default_factory=list)
    n_points: int = 0
    n_samples: int = 0
    found: dict = field(default_factory=dict)
    sigma: dict = field(default_factory=dict)
    before: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    points: dict = field(default_factory=dict)
    applied: bool = False
    info: dict = field(default_factory=dict)  # what the fit holds for (ranges, choices), no sigma

    def refuse(self, reason: str) -> StepResult:
        self.ok = False
        self.reason = reason
        return self

    def summary(self) -> str:
        if not self.ok:
            return f"{self.title}: refused - {self.reason}"
        parts = []
        for k, v in self.found.items():
            s = self.sigma.get(k)
            parts.append(f"{k}={_fmt(v)}" + (f" +- {_fmt(s)}" if s is not None else ""))
        return (
            f"{self.title}: {', '.join(parts)} ({self.n_points} points from "
            f"{len(self.intervals)} intervals)"
        )

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "method": self.method,
            "title": self.title,
            "ok": self.ok,
            "reason": self.reason,
            "applied": self.applied,
            "intervals": [iv.to_dict() if isinstance(iv, Interval) else iv for iv in self.intervals],
            "n_points": int(self.n_points),
            "n_samples": int(self.n_samples),
            "found": _plain(self.found),
            "sigma": _plain(self.sigma),
            "before": _plain(self.before),
            "info": _plain(self.info),
            "notes": list(self.notes),
        }


def _fmt(v: object) -> str:
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    if isinstance(v, float):
        return f"{v:.5g}"
    return str(v)


def _plain(v: object) -> Any:
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, np.ndarray):
        return [_plain(x) for x in v.tolist()]
    if isinstance(v, (np.floating, float)):
        return float(v)
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (np.bool_,)):
        return bool(v)
    return v


# --- running statistics (centred windows, O(N) via cumulative sums) ----------------------------


def sample_period(t: npt.ArrayLike) -> float:
    """Median sample period of a time column, s."""
    t = np.asarray(t, dtype=float)
    if t.size < 2:
        raise CalibrationError("recording too short: fewer than two probe samples")
    dt = float(np.median(np.diff(t)))
    if not dt > 0:
        raise CalibrationError("probe time stamps are not increasing")
    return dt


def running_mean(x: ArrayLike, n: int) -> np.ndarray:
    """Centred running mean over n samples; NaNs are ignored, edges use the samples available."""
    x = np.asarray(x, dtype=float)
    n = max(int(n), 1)
    if n == 1:
        return x.copy()
    good = np.isfinite(x)
    N, h = x.size, n // 2
    # cumulative sums padded so that the window [i - h, i - h + n), clipped to [0, N], is
    # [i, i + n) of the padded ones: slices, not four gathers (a 2-h flight: ~3x faster)
    c = np.empty(N + n + 1)
    c[: h + 1] = 0.0
    np.cumsum(np.where(good, x, 0.0), out=c[h + 1 : h + 1 + N])
    c[h + 1 + N :] = c[h + N]
    k = np.empty(N + n + 1, dtype=np.int64)
    k[: h + 1] = 0
    np.cumsum(good, out=k[h + 1 : h + 1 + N])
    k[h + 1 + N :] = k[h + N]
    cnt = k[n : n + N] - k[:N]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(cnt > 0, (c[n : n + N] - c[:N]) / np.maximum(cnt, 1), np.nan)


def running_std(x: npt.ArrayLike, n: int) -> np.ndarray:
    """Centred running standard deviation over n samples (NaN-aware)."""
    m = running_mean(x, n)
    m2 = running_mean(np.asarray(x, dtype=float) ** 2, n)
    return np.sqrt(np.maximum(m2 - m * m, 0.0))


def runs(mask: npt.ArrayLike, min_len: int = 1) -> list[tuple[int, int]]:
    """(start, stop) index pairs (stop exclusive) of the True runs of a boolean mask."""
    m = np.asarray(mask, dtype=bool)
    if m.size == 0:
        return []
    d = np.diff(np.concatenate(([0], m.view(np.int8), [0])))
    starts = np.flatnonzero(d == 1)
    stops = np.flatnonzero(d == -1)
    return [(int(a), int(b)) for a, b in zip(starts, stops) if b - a >= min_len]


def close_gaps(mask: npt.ArrayLike, max_gap: int) -> np.ndarray:
    """Fill False gaps shorter than max_gap samples lying between True runs."""
    m = np.asarray(mask, dtype=bool).copy()
    r = runs(~m)
    for a, b in r:
        if a > 0 and b < m.size and b - a < max_gap:
            m[a:b] = True
    return m


def interval_mask(
    t: npt.ArrayLike, intervals: Iterable[Interval], labels: Collection[str] | None = None
) -> np.ndarray:
    """Boolean mask of the samples of t inside any of the intervals (optionally of given labels)."""
    t = np.asarray(t, dtype=float)
    m = np.zeros(t.size, dtype=bool)
    for iv in intervals:
        if labels is not None and iv.label not in labels:
            continue
        a, b = np.searchsorted(t, [iv.t_start, iv.t_end])
        m[a:b] = True
    return m


def index_range(t: npt.ArrayLike, iv: Interval) -> tuple[int, int]:
    a, b = np.searchsorted(np.asarray(t), [iv.t_start, iv.t_end])
    return int(a), int(b)


def block_slices(a: int, b: int, n: int) -> list[slice]:
    """Consecutive slices of n samples covering [a, b) (the last partial block dropped if short)."""
    out = []
    i = a
    while i + n <= b:
        out.append(slice(i, i + n))
        i += n
    if not out and b - a >= max(n // 2, 1):
        out.append(slice(a, b))
    return out


def unwrap_heading(h: npt.ArrayLike) -> np.ndarray:
    return np.unwrap(np.asarray(h, dtype=float))


def wrap_pi(a: npt.ArrayLike) -> np.ndarray | float:
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def nanmean(x: ArrayLike) -> float:
    """Mean of the finite values of x (NaN when there are none)."""
    x = np.asarray(x, dtype=float)
    g = np.isfinite(x)
    return float(x[g].mean()) if g.any() else float("nan")


def autocorr_length(x: npt.ArrayLike, max_lag: int) -> float:
    """Integral time scale (in samples) of x, from its autocorrelation up to the first zero."""
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if x.size < 4:
        return 1.0
    x = x - x.mean()
    v = dot(x, x)
    if v <= 0:
        return 1.0
    n = x.size
    nfft = 1 << int(np.ceil(np.log2(2 * n)))
    f = np.fft.rfft(x, nfft)
    ac = np.fft.irfft(f * np.conj(f), nfft)[: min(max_lag, n)] / v
    neg = np.flatnonzero(ac <= 0)
    end = int(neg[0]) if neg.size else ac.size
    return max(1.0, float(ac[:end].sum()))


def effective_sigma_of_mean(x: npt.ArrayLike, max_lag: int = 20000) -> float:
    """Standard error of the mean of a serially correlated series (integral time-scale method)."""
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if x.size < 2:
        return float("nan")
    tau = autocorr_length(x, max_lag)
    n_eff = max(x.size / (2.0 * tau), 1.0)
    return float(np.std(x) / math.sqrt(n_eff))


def replace_inst(inst: Installation, **changes: Any) -> Installation:
    """Installation with changed fields (tuples kept as tuples)."""

    def conv(v: object) -> Any:
        if isinstance(v, (list, tuple, np.ndarray)):
            return tuple(float(x) for x in v)
        if isinstance(v, (np.floating, np.integer)):
            return float(v)
        return v

    ch = {k: conv(v) for k, v in changes.items()}
    return dataclasses.replace(inst, **ch)


class Blocks:
    """Means of columns over many index blocks at once (one gather + ``np.add.reduceat``).

    ``slices``: list of ``slice(a, b)`` into the flight's sample arrays. ``mean(x, good)`` returns,
    per block, the mean of x over its good samples, NaN where fewer than ``max(min_frac * length, 2)``
    samples are good or a good sample of x is not finite (the rule of a per-block mean loop).
    """

    def __init__(self, slices: Iterable[slice], min_frac: float = 0.5) -> None:
        self.slices = list(slices)
        starts = np.array([s.start for s in self.slices], dtype=np.intp)
        lens = np.array([s.stop - s.start for s in self.slices], dtype=np.intp)
        self.n = len(self.slices)
        self.lens = lens
        if self.n:
            off = np.concatenate(([0], np.cumsum(lens)[:-1]))
            self.offsets = off
            self.idx = np.repeat(starts - off, lens) + np.arange(int(lens.sum()))
        else:
            self.offsets = np.zeros(0, np.intp)
            self.idx = np.zeros(0, np.intp)
        self.need = np.maximum(min_frac * lens, 2)
        self._good = None

    def _sums(self, v: np.ndarray) -> np.ndarray:
        return np.add.reduceat(v, self.offsets) if self.n else np.zeros(0)

    def mean(self, x: npt.ArrayLike, good: npt.ArrayLike) -> np.ndarray:
        if not self.n:
            return np.zeros(0)
        x = np.asarray(x, dtype=float)[self.idx]
        g = np.asarray(good, dtype=bool)[self.idx]
        fin = np.isfinite(x)
        cnt = self._sums(g.astype(np.intp))
        bad = self._sums((g & ~fin).astype(np.intp))
        s = self._sums(np.where(g & fin, x, 0.0))
        with np.errstate(invalid="ignore", divide="ignore"):
            m = s / cnt
        return np.where((cnt < self.need) | (bad > 0), np.nan, m)

    def plain_mean(self, x: npt.ArrayLike) -> np.ndarray:
        """Per block: the plain mean of x (NaN if any sample is NaN)."""
        if not self.n:
            return np.zeros(0)
        return self._sums(np.asarray(x, dtype=float)[self.idx]) / self.lens

    def all_good(self, good: npt.ArrayLike) -> np.ndarray:
        """Per block: every sample good."""
        if not self.n:
            return np.zeros(0, bool)
        g = np.asarray(good, dtype=bool)[self.idx]
        return self._sums(g.astype(np.intp)) == self.lens


def fixed_blocks(a: int, b: int, n: int) -> list[slice]:
    """Consecutive [start, start + n) slices inside [a, b) (the incomplete tail dropped)."""
    return [slice(j, j + n) for j in range(a, b - n + 1, n)]


def dot(x: npt.ArrayLike, y: npt.ArrayLike) -> float:
    """Sum of x*y without BLAS (OpenBLAS threads stall on a shared 2-core machine for 1-D dots)."""
    return float(np.einsum("i,i->", np.asarray(x, dtype=float), np.asarray(y, dtype=float)))


def cov2(x: npt.ArrayLike, y: npt.ArrayLike) -> float:
    """Sample covariance (ddof 1) of two 1-D series, as ``np.cov(x, y)[0, 1]`` but without BLAS."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    return dot(x - x.mean(), y - y.mean()) / (x.size - 1)


class Stopwatch:
    """Wall and CPU seconds per named stage: ``with sw("dlr"): ...``; ``sw.wall``, ``sw.cpu`` dicts."""

    def __init__(self) -> None:
        self.wall: dict = {}
        self.cpu: dict = {}

    def __call__(self, name: str) -> _Lap:
        return _Lap(self, name)


class _Lap:
    def __init__(self, sw: Stopwatch, name: str) -> None:
        self.sw, self.name = sw, name

    def __enter__(self) -> _Lap:
        import time

        self._w, self._c = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc: object) -> Literal[False]:
        import time

        self.sw.wall[self.name] = self.sw.wall.get(self.name, 0.0) + time.perf_counter() - self._w
        self.sw.cpu[self.name] = self.sw.cpu.get(self.name, 0.0) + time.process_time() - self._c
        return False


# --- a second core ------------------------------------------------------------------------------

PARALLEL_MIN_SAMPLES = 50_000  # probe samples (8 min at 100 Hz): below, a forked child saves little
