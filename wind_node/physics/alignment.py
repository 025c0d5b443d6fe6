"""Stream alignment: bring every input to the probe's physical sample times.

The probe pressures lag the INS by ``pressure_delay_s``: a pressure scan stamped t describes the
air at t - delay, so the outputs are computed (and stamped) at t - delay, with the INS, temperature,
humidity and position interpolated linearly to those times. Interpolation never bridges a gap longer
than the stream's ``max_gap`` and never extrapolates; such samples are marked invalid, never filled
with a stale value. Heading is unwrapped before interpolation (it crosses 360 deg).
"""
from __future__ import annotations

import numpy as np


def clean_source(t):
    """Indices that sort a source stream by time, dropping NaN stamps and exact duplicates."""
    t = np.asarray(t, dtype=float)
    order = np.argsort(t, kind="stable")
    ts = t[order]
    keep = np.isfinite(ts)
    keep[1:] &= ts[1:] != ts[:-1]
    return order[keep]


def interp_with_gaps(t, ts, columns, max_gap):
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
    out = [c[lc] + w * (c[rc] - c[lc]) for c in columns]
    return out, valid


def align_stream(t, stream, names, max_gap, unwrap=()):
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
