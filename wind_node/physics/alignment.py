"""Stream alignment: bring every input to the probe's physical sample times.

The probe pressures lag the INS by ``pressure_delay_s``: a pressure scan stamped t describes the
air at t - delay, so the outputs are computed (and stamped) at t - delay, with the INS, temperature,
humidity and position interpolated linearly to those times. Interpolation never bridges a gap longer
than the stream's ``max_gap`` and never extrapolates; such samples are marked invalid, never filled
with a stale value. Heading is unwrapped before interpolation (it crosses 360 deg).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike


def clean_source(t: ArrayLike) -> np.ndarray:
    """Indices that sort a source stream by time, dropping NaN stamps and exact duplicates."""
    t = np.asarray(t, dtype=float)
    order = np.argsort(t, kind="stable")
    ts = t[order]
    keep = np.isfinite(ts)
    keep[1:] &= ts[1:] != ts[:-1]
    return order[keep]


def interp_with_gaps(
    t: ArrayLike, ts: np.ndarray, columns: Sequence[np.ndarray], max_gap: float
) -> tuple[list[np.ndarray], np.ndarray]:
    """Interpolate source columns (sampled at sorted, unique ts) to times t.

    Returns (list of interpolated arrays, valid mask). A target is valid when it coincides with a
    source sample or lies between two samples at most ``max_gap`` seconds apart.
    """
    t = np.asarray(t, dtype=float)
    n = ts.size
    if n == 0:
        nan = np.full(t.shape, np.nan)
        return [nan.copy() for _ in columns], np.zeros(t.shape, dtype=bool)
    right = np.searchsorted(ts, t, side="right")
    left = right - 1
    lc = np.clip(left, 0, n - 1)
    rc = np.clip(right, 0, n - 1)
    exact = (left >= 0) & (ts[lc] == t)
    inside = (left >= 0) & (right < n) & ((ts[rc] - ts[lc]) <= max_gap)
    valid = exact | inside
    with np.errstate(invalid="ignore", divide="ignore"):
        w = np.where(exact, 0.0, (t - ts[lc]) / (ts[rc] - ts[lc]))
    w = np.where(valid, w, np.nan)
    # an exact hit is the sample itself: a NaN neighbour must not spoil it (0 * NaN), nor may
    # the result depend on whether the next sample has arrived yet (the live node)
    if exact.any():
        out = [np.where(exact, c[lc], c[lc] + w * (c[rc] - c[lc])) for c in columns]
    else:
        out = [c[lc] + w * (c[rc] - c[lc]) for c in columns]
    return out, valid


def align_stream(
    t: ArrayLike,
    stream: Mapping[str, ArrayLike] | None,
    names: Sequence[str],
    max_gap: float,
    unwrap: Sequence[str] = (),
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Columns ``names`` of a stream at times t (unwrapped angle columns re-wrapped to [0, 2 pi))."""
    if not stream or "t" not in stream or len(stream["t"]) == 0:
        nan = np.full(np.shape(t), np.nan)
        return {k: nan.copy() for k in names}, np.zeros(np.shape(t), dtype=bool)
    idx = clean_source(stream["t"])
    ts = np.asarray(stream["t"], dtype=float)[idx]
    cols = []
    for k in names:
        c = np.asarray(stream[k], dtype=float)[idx]
        if k in unwrap:
            good = np.isfinite(c)
            c = c.copy()
            c[good] = np.unwrap(c[good])
        cols.append(c)
    vals, valid = interp_with_gaps(t, ts, cols, max_gap)
    out = dict(zip(names, vals))
    for k in unwrap:
        out[k] = np.mod(out[k], 2.0 * np.pi)
    return out, valid


# ---------------------------------------------------------------------------------------------
# One target time (the live node: one probe scan a call). numpy's per-call overhead (~1-3 us a
# function) makes the array path above cost ~50 us a stream for one sample; this does the same
# arithmetic on Python floats (IEEE double, the same operations in the same order as the array
# path, so the same numbers: tests/physics/test_alignment.py holds the two equal bit for bit).
# It takes only a clean source window (sorted, unique, finite stamps; finite angle columns) and
# returns None otherwise, and the caller uses the array path.

_TWO_PI = 2.0 * math.pi


def _unwrap_list(p):
    """``numpy.unwrap`` (period 2 pi, discont pi) of a list of finite floats."""
    out = [p[0]]
    acc = None
    for i in range(1, len(p)):
        dd = p[i] - p[i - 1]
        ddmod = (dd + math.pi) % _TWO_PI - math.pi
        if ddmod == -math.pi and dd > 0:
            ddmod = math.pi
        corr = 0.0 if abs(dd) < math.pi else ddmod - dd
        acc = corr if acc is None else acc + corr
        out.append(p[i] + acc)
    return out


def align_stream_one(
    t: float,
    stream: Mapping[str, ArrayLike] | None,
    names: Sequence[str],
    max_gap: float,
    unwrap: Sequence[str] = (),
) -> tuple[dict[str, float], bool] | None:
    """:func:`align_stream` for one target time ``t`` (float): (dict of floats, valid), or None
    when the source window is not clean (unsorted, duplicated or NaN stamps, non-finite angles)."""
    if not stream or "t" not in stream or len(stream["t"]) == 0:
        return {k: math.nan for k in names}, False
    ts = _floats(stream["t"])
    n = len(ts)
    for i in range(n):
        if not math.isfinite(ts[i]) or (i and ts[i] <= ts[i - 1]):
            return None
    right = bisect.bisect_right(ts, t)
    left = right - 1
    lc = left if left > 0 else 0
    rc = right if right < n - 1 else n - 1
    exact = left >= 0 and ts[lc] == t
    inside = left >= 0 and right < n and (ts[rc] - ts[lc]) <= max_gap
    valid = exact or inside
    if exact:
        w = 0.0
    elif valid:
        w = (t - ts[lc]) / (ts[rc] - ts[lc])
    else:
        w = math.nan
    out = {}
    for k in names:
        col = _floats(stream[k])
        if k in unwrap:
            c = col
            for x in c:
                if not math.isfinite(x):
                    return None
            c = _unwrap_list(c)
            a, b = c[lc], c[rc]
            out[k] = (a if exact else a + w * (b - a)) % _TWO_PI
        else:
            a, b = col[lc], col[rc]
            out[k] = a if exact else a + w * (b - a)
    return out, valid


def _floats(x) -> list:
    """A column as a list of Python floats (a list of floats, as the live node's windows come,
    is taken as it is)."""
    if type(x) is list and (not x or type(x[0]) is float):
        return x
    return np.asarray(x, dtype=float).tolist()
