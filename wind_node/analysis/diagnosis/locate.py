"""Locate: where, in which channel and manoeuvre, the residual is systematic.

Per channel and manoeuvre segment, the block residual is regressed on a constant, a trend and the
motion drivers of that kind of manoeuvre (sin(roll) and the heading in turns; pitch, pitch rate and
angle of attack in pitch oscillations; sideslip, yaw rate and its rate of change in yaw
oscillations; sideslip and its square in sideslip steps; dynamic pressure and Mach^2 in speed
changes; altitude in climbs and descents). Both sides are whitened with the channel's noise
model (the spectral noise model, ``stats.NoiseModel``), so the chi^2 of the fit counts evidence against turbulence and noise; a segment is
systematic when it exceeds a threshold that grows with the number of regressors. For the wind
channels this is the test of the wind's independence from the aircraft's motion.

``spectral_lines`` looks for narrow peaks in the spectra of the full-rate reading residuals
(above 2 Hz, where no manoeuvre has power): a resonance or vibration no installation parameter
produces.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from wind_node.analysis.diagnosis.segments import WORDS
from wind_node.analysis.diagnosis.stats import whiten_runs
from wind_node.analysis.spectra import welch_linear

if TYPE_CHECKING:
    from wind_node.analysis.diagnosis.segments import Segment
    from wind_node.analysis.diagnosis.stats import ChannelNoise


DRIVERS = {
    "turn_left": ("sin_roll", "heading_cos", "heading_sin"),
    "turn_right": ("sin_roll", "heading_cos", "heading_sin"),
    "turn": ("sin_roll", "heading_cos", "heading_sin"),  # left and right turns pooled
    "pitch_oscillation": ("pitch", "q", "alpha_kin"),
    "yaw_oscillation": ("beta_kin_rad", "r", "d_beta_kin"),
    "sideslip_step": ("beta_kin_rad", "beta_kin2"),
    "speed_change": ("q_c", "mach2"),
    "climb": ("alt",),
    "descent": ("alt",),
    "straight_level": (),
}
DRIVER_WORDS = {
    "sin_roll": "sin(roll)",
    "heading_cos": "heading",
    "heading_sin": "heading",
    "pitch": "pitch",
    "q": "pitch rate",
    "alpha_i": "angle of attack",
    "beta_i": "sideslip",
    "r": "yaw rate",
    "d_beta_i": "sideslip rate",
    "beta_i2": "sideslip squared",
    "alpha_kin": "angle of attack",
    "beta_kin_rad": "sideslip",
    "d_beta_kin": "sideslip rate",
    "beta_kin2": "sideslip squared",
    "q_c": "dynamic pressure",
    "mach2": "Mach squared",
    "alt": "altitude",
    "trend": "time",
    "const": "mean",
}


def _driver(drv, name):
    if name == "sin_roll":
        return np.sin(drv["roll"])
    if name == "heading_cos":
        return np.cos(drv["heading"])
    if name == "heading_sin":
        return np.sin(drv["heading"])
    if name == "beta_i2":
        return drv["beta_i"] ** 2
    if name == "beta_kin2":
        return drv["beta_kin_rad"] ** 2
    return drv[name]


def segment_test(
    r: np.ndarray,
    pieces: list[np.ndarray],
    drv: dict[str, np.ndarray],
    label: str,
    noise: ChannelNoise,
    t: np.ndarray,
    pooled: bool = False,
) -> tuple | list[tuple | None] | None:
    """(chi2, threshold, systematic part, driver names, rows) of one channel in one group of
    segments; ``pieces`` are contiguous block ranges (each whitened on its own). ``r`` (nb,), or
    several residuals of the channel with its noise model as columns (nb, k) (before and after
    the explanations): then a list of k results."""
    r = np.asarray(r, dtype=float)
    if r.ndim == 1:
        return segment_test(r[:, None], pieces, drv, label, noise, t, pooled)[0]
    des = _design(pieces, drv, label, t, pooled)
    if des is None:
        return [None] * r.shape[1]
    Y = r[des[0]]
    return _tests(Y, _parts(des, Y), des, noise)


def _design(pieces, drv, label, t, pooled):
    """What a group's test needs whatever the channel: (rows, regressors X, their names, the
    rows that are whitened, each one's position in its piece), or None when too short."""
    rows = np.concatenate(pieces)
    n = rows.size
    if n < 8:
        return None
    tt = t[rows]
    cols = [np.ones(n)]
    names = ["const"]
    if not pooled:
        cols.append((tt - tt.mean()) / max(np.ptp(tt), 1e-9))
        names.append("trend")
    for d in DRIVERS.get(label, ()):
        x = np.asarray(_driver(drv, d), dtype=float)[rows]
        if not np.all(np.isfinite(x)):
            continue
        sd = float(np.std(x))
        if sd < 1e-9 * max(1.0, float(np.max(np.abs(x)))):
            continue
        cols.append((x - x.mean()) / sd)
        names.append(d)
    usable = sum(len(p) for p in pieces)
    m_max = max(2, usable // 4)
    cols, names = cols[:m_max], names[:m_max]
    X = np.stack(cols, axis=1)
    # every piece of more than two rows, whitened from its own start: one call, the run
    # position restarting at each piece (the filter reaches back at most its order, and the
    # first rows of each run take the transient rows)
    keep, run = [], []
    k = 0
    for p in pieces:
        m = len(p)
        if m > 2:
            keep.append(np.arange(k, k + m))
            run.append(np.arange(m))
        k += m
    if not keep:
        return None
    sel = np.concatenate(keep)
    if sel.size < X.shape[1] + 2:
        return None
    return rows, X, names, sel, np.concatenate(run)


def _parts(des, Y):
    """The size of the systematic part from a plain fit, per column of Y (the whitened one can
    leave the level of collinear drivers free when the noise is nearly a random walk)."""
    X = des[1]
    return X @ np.linalg.lstsq(X, Y, rcond=None)[0]


def _tests(Y, parts, des, noise):
    """The tests of the columns of Y (one channel's residuals on the group's rows)."""
    rows, X, names, sel, run = des
    nr = Y.shape[1]
    W = whiten_runs(
        np.column_stack([Y[sel], X[sel]]),
        np.ones(sel.size, dtype=bool),
        run,
        noise.phi,
        noise.tri,
        noise.scale,
    )
    Yw, Xw = W[:, :nr], W[:, nr:]
    G = Xw.T @ Xw
    B = Xw.T @ Yw
    try:
        coef = np.linalg.solve(G + 1e-9 * np.eye(G.shape[0]) * max(np.trace(G), 1e-30), B)
    except np.linalg.LinAlgError:
        return [None] * nr
    chi2 = np.einsum("ij,ij->j", B, coef)
    thr = 30.0 + 4.0 * X.shape[1]
    # drivers that matter on their own (t > 3)
    try:
        cov = np.linalg.inv(G)
        tv = coef / np.sqrt(np.maximum(np.diag(cov), 1e-300))[:, None]
    except np.linalg.LinAlgError:
        tv = np.zeros_like(coef)
    out = []
    for j in range(nr):
        named = []
        for nm, tval in zip(names, tv[:, j]):
            if abs(tval) > 3.0:
                w = DRIVER_WORDS[nm]
                if w not in named:
                    named.append(w)
        out.append((float(chi2[j]), thr, parts[:, j], named, rows))
    return out


def groups(segs: list[Segment], block_s: float, join_s: float = 20.0) -> list[tuple[str, list[Segment]]]:
    """Consecutive segments of one kind (a sequence of sideslip steps, the pieces of a long
    oscillation) joined when they are less than ``join_s`` apart: [(label, [segments])]."""
    out = []
    gap = int(round(join_s / block_s))
    last = {}
    for s in segs:
        g = last.get(s.label)
        if g is not None and s.b0 - g[1][-1].b1 <= gap:
            g[1].append(s)
        else:
            g = (s.label, [s])
            out.append(g)
            last[s.label] = g
    return out


def locate(
    sets: Sequence[dict[str, np.ndarray]],
    noise: dict[str, ChannelNoise],
    segs: list[Segment],
    drv: dict[str, np.ndarray],
    valid: np.ndarray,
    t_blocks: np.ndarray,
    units: dict[str, str],
    block_s: float = 1.0,
    max_items: int = 300,
) -> list[list[dict]]:
    """Mismatch entries (dicts) for every channel and group of segments whose residual is
    systematic, for each of several residual sets ({channel: block residual}) with the same
    noise models (before and after the explanations: each channel and group is tested for all
    of them at once)."""
    half = 0.5 * block_s
    grp = groups(segs, block_s)
    # and every kind of manoeuvre pooled over the flight (a small offset that no single leg
    # shows, e.g. a mean vertical wind, shows in all the legs together)
    kinds = {}
    for label, members in grp:
        kinds.setdefault(label, []).append(members)
    pooled = [(label, [s for m in ms for s in m], True) for label, ms in kinds.items() if len(ms) > 1]
    # turns both ways together: what changes sign with the bank (sin(roll)) against what does not
    if "turn_left" in kinds and "turn_right" in kinds:
        both = sorted(
            [s for lab in ("turn_left", "turn_right") for m in kinds[lab] for s in m], key=lambda s: s.b0
        )
        pooled.append(("turn", both, True))
    grp = [(label, members, False) for label, members in grp] + pooled
    pieces_of = []  # the valid contiguous block ranges of each group (the same for every channel)
    for label, members, is_pool in grp:
        pieces = []
        for s in members:
            rows = np.arange(s.b0, s.b1)
            rows = rows[valid[rows]]
            if rows.size == 0:
                continue
            br = np.flatnonzero(np.diff(rows) > 1)
            pieces.extend(p for p in np.split(rows, br + 1) if p.size)
        pieces_of.append(pieces)
    # (set, channel, group) -> test; per group the regressors and the plain fit of every
    # channel and set at once, per channel the whitened fit of its sets (adjacent columns)
    cols = [
        (i, ch)
        for ch in dict.fromkeys(c for res in sets for c in res)
        for i, res in enumerate(sets)
        if ch in res
    ]
    if not cols:
        return [[] for _ in sets]
    R = np.stack([np.asarray(sets[i][ch], dtype=float) for i, ch in cols], axis=1)
    spans = []  # (channel, first column, end column)
    for j, (_, ch) in enumerate(cols):
        if spans and spans[-1][0] == ch:
            spans[-1][2] = j + 1
        else:
            spans.append([ch, j, j + 1])
    tests = {}
    for g, ((label, _members, is_pool), pieces) in enumerate(zip(grp, pieces_of)):
        des = _design(pieces, drv, label, t_blocks, is_pool) if pieces else None
        if des is None:
            continue
        Y = R[des[0]]
        parts = _parts(des, Y)
        for ch, j, k in spans:
            for (i, _), tst in zip(cols[j:k], _tests(Y[:, j:k], parts[:, j:k], des, noise[ch])):
                tests[(i, ch, g)] = tst
    outs = []
    for i, res in enumerate(sets):
        out = []
        for ch in res:
            for g, (label, members, is_pool) in enumerate(grp):
                tst = tests.get((i, ch, g))
                if tst is None:
                    continue
                chi2, thr, part, named, rows = tst
                if chi2 <= thr:
                    continue
                name = (
                    members[0].name
                    if len(members) == 1
                    else f"{members[0].name}..{members[-1].name.split('#')[-1]}"
                )
                if is_pool:
                    name = (
                        f"all turns, both ways ({len(members)} segments)"
                        if label == "turn"
                        else f"all {label} ({len(members)} segments)"
                    )
                out.append(
                    {
                        "channel": ch,
                        "t_start": float(t_blocks[rows[0]] - half),
                        "t_end": float(t_blocks[rows[-1]] + half),
                        "segment": name,
                        "rms": float(np.sqrt(np.mean(part**2))),
                        "unit": units.get(ch, ""),
                        "manoeuvre": label,
                        "chi2": round(chi2, 1),
                        "threshold": thr,
                        "drivers": named,
                    }
                )
        out.sort(key=lambda m: -m["chi2"] / m["threshold"])
        outs.append(out[:max_items])
    return outs


def describe_mismatches(ms: list[dict], limit: int = 4) -> str:
    """Short text: channel -> manoeuvre kinds (for the summary)."""
    by = {}
    for m in ms:
        by.setdefault(m["channel"], {}).setdefault(m["manoeuvre"], 0)
        by[m["channel"]][m["manoeuvre"]] += 1
    parts = []
    for ch, d in list(by.items())[:limit]:
        kinds = ", ".join(f"{WORDS.get(k, k)} ({n})" for k, n in sorted(d.items(), key=lambda x: -x[1]))
        parts.append(f"{ch}: {kinds}")
    return parts


def running_median(x: np.ndarray, w: int) -> np.ndarray:
    """Median over x[i-w..i+w], the ends repeated (``scipy.ndimage.median_filter(x, 2w+1,
    mode="nearest")``; importing scipy.ndimage costs ~1 s, more than the whole spectrum)."""
    xp = np.pad(np.asarray(x, dtype=float), w, mode="edge")
    return np.median(np.lib.stride_tricks.sliding_window_view(xp, 2 * w + 1), axis=1)


def spectral_lines(
    res_full: dict[str, np.ndarray],
    valid: np.ndarray,
    dt: float,
    f_min: float = 2.0,
    channels: Sequence[str] | None = ("p_si", "q_ci", "dp_alpha", "dp_beta"),
) -> list[dict]:
    """Peaks in the spectra of full-rate residuals: [{channel, freq_hz, ratio, rms, width_hz}].

    Welch spectra (5-s Hann segments) of the longest valid stretch, against their running median
    over +-5 Hz. A narrow line is two adjacent bins above it by 8 standard errors of the estimate;
    a resonance is a 5-bin running mean above it by 8 of its (smaller) standard errors; either
    must also stand 30 % above the background. ``rms`` is the peak's amplitude (the square root
    of its excess power), in the channel's unit. Above ``f_min`` no manoeuvre has power."""
    fs = 1.0 / dt
    if fs < 2.5 * f_min:
        return []
    v = np.asarray(valid, dtype=bool)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], v.view(np.int8), [0]])))
    if edges.size < 2:
        return []
    runs = edges.reshape(-1, 2)
    a, b = max(runs, key=lambda ab: ab[1] - ab[0])
    nper = int(2 ** round(math.log2(max(32, 5.0 * fs))))
    if b - a < 8 * nper:
        return []
    out = []
    for ch in channels:
        if ch not in res_full:
            continue
        x = np.nan_to_num(np.asarray(res_full[ch][a:b], dtype=float))
        f, P = welch_linear(x, fs, nper)
        nseg = max(1, 2 * (x.size // nper) - 1)
        df = f[1] - f[0]
        band = (f >= f_min) & (f <= 0.9 * 0.5 * fs)
        if np.count_nonzero(band) < 20:
            continue
        w = max(5, int(round(5.0 / df)))
        logP = np.log(np.maximum(P, 1e-300))
        bg = np.exp(running_median(logP, w))
        ratio = P / bg
        se = 1.0 / math.sqrt(0.7 * nseg)
        narrow = ratio > max(1.3, 1.0 + 8.0 * se)
        narrow = narrow & (np.roll(narrow, 1) | np.roll(narrow, -1))
        smooth = np.convolve(ratio, np.ones(5) / 5.0, "same")
        broad = smooth > max(1.3, 1.0 + 8.0 * se / math.sqrt(5.0))
        hit = band & (narrow | broad)
        if not hit.any():
            continue
        idx = np.flatnonzero(hit)
        groups_ = np.split(idx, np.flatnonzero(np.diff(idx) > 2) + 1)
        for g in groups_:
            g = np.arange(g[0], g[-1] + 1)
            k = g[np.argmax(ratio[g])]
            excess = float(np.sum(np.maximum(P[g] - bg[g], 0.0)) * df)
            out.append(
                {
                    "channel": ch,
                    "freq_hz": round(float(f[k]), 2),
                    "ratio": round(float(ratio[k]), 2),
                    "rms": math.sqrt(excess),
                    "width_hz": round(float(len(g) * df), 2),
                }
            )
    return out
