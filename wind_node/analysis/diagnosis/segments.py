"""Manoeuvres and wind windows on the block time base.

Every block gets one manoeuvre label (the diagnosis needs a partition of the whole flight: for the
cross-validation folds and for naming where a mismatch is, also between the textbook manoeuvres),
from block means of the attitude, sideslip, speed and vertical speed (sideslip and speed from the
INS ground velocity minus a 61-s mean wind, in body axes, so that gusts do not make manoeuvres):

turn_left / turn_right (|roll| > 10 deg), pitch_oscillation (high-passed pitch rms > 1 deg),
yaw_oscillation (high-passed beta_i rms > 1.2 deg), sideslip_step (|beta_i| > 1.5 deg off the level-flight
value, steady over 5 s), speed_change (|dTAS/dt| > 0.2 m/s^2), climb / descent (|w_z| > 1.5 m/s),
straight_level (the rest). Runs shorter than 3 blocks join their neighbour; runs longer than
``max_segment_s`` are cut into equal pieces so that long legs give several cross-validation groups.

Wind windows (over which the mean wind is taken as steady, with a linear change in altitude when
the window spans a height range) follow the segment boundaries and are about ``window_s`` long.
The calibration helper's detector (``wind_node.analysis.calibration.manoeuvres``) labels only the textbook
intervals and leaves gaps; here every block needs a label, hence this simpler partition.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wind_node.analysis.calibration.common import running_mean
from wind_node.physics.constants import DEG

LABELS = (
    "straight_level",
    "turn_left",
    "turn_right",
    "pitch_oscillation",
    "yaw_oscillation",
    "sideslip_step",
    "speed_change",
    "climb",
    "descent",
)
WORDS = {
    "straight_level": "straight-and-level legs",
    "turn_left": "left turns",
    "turn_right": "right turns",
    "pitch_oscillation": "pitch oscillations",
    "yaw_oscillation": "yaw oscillations",
    "sideslip_step": "sideslip steps",
    "speed_change": "speed changes",
    "climb": "climbs",
    "descent": "descents",
}


@dataclass
class Segment:
    label: str
    b0: int  # first block
    b1: int  # one past the last block
    name: str = ""
    fold: int = 0

    @property
    def n(self) -> int:
        return self.b1 - self.b0


def _running_mean(x, n):
    """Centred running mean over n blocks ignoring NaN: ``running_mean`` with the window made odd
    and no longer than x (its last odd length); an empty x raises ValueError, as it always has."""
    if x.size == 0:
        raise ValueError("running mean of an empty block series")
    n = max(1, int(n) | 1)
    return running_mean(x, max(1, min(n, x.size - (1 - x.size % 2))))


def classify(drv: dict[str, np.ndarray], block_s: float) -> np.ndarray:
    """One label per block (array of label strings)."""

    def nb(seconds):
        return max(1, int(round(seconds / block_s)))

    roll = _running_mean(drv["roll"] / DEG, nb(3))
    pitch = drv["pitch"] / DEG
    # sideslip and speed from the INS ground velocity minus a smooth (61 s) wind, in body axes:
    # gusts do not move them, manoeuvres do
    beta, tas = drv["beta_i"], drv["tas"]
    if "beta_kin" in drv and np.count_nonzero(np.isfinite(drv["beta_kin"])) > 0.5 * beta.size:
        beta, tas = drv["beta_kin"], drv["tas_kin"]
    vz = _running_mean(drv["v_z"], nb(5))
    p_hp = pitch - _running_mean(pitch, nb(21))
    p_rms = np.sqrt(_running_mean(p_hp**2, nb(9)))
    b_hp = beta - _running_mean(beta, nb(21))
    b_rms = np.sqrt(_running_mean(b_hp**2, nb(11)))
    beta_s = _running_mean(beta, nb(5))
    b_sd = np.sqrt(np.maximum(_running_mean(beta**2, nb(5)) - beta_s**2, 0.0))
    acc = np.full_like(tas, np.nan)
    ts = _running_mean(tas, nb(5))
    if tas.size > 2:
        acc[1:-1] = (ts[2:] - ts[:-2]) / (2.0 * block_s)
    acc = _running_mean(acc, nb(3))
    calm = (np.abs(roll) < 3.0) & (p_rms < 0.5) & (b_rms < 0.6)
    base = np.nanmedian(beta_s[calm]) if np.any(calm & np.isfinite(beta_s)) else np.nanmedian(beta_s)
    if not np.isfinite(base):
        base = 0.0
    lab = np.full(tas.size, "straight_level", dtype=object)
    lab[np.abs(vz) > 1.5] = "climb"
    lab[vz < -1.5] = "descent"
    lab[np.abs(acc) > 0.2] = "speed_change"
    # an oscillation keeps the angle moving (a step sequence or a speed change holds it still
    # most of the time): the 5-s standard deviation stays high over the 11-s window
    p_m5 = _running_mean(pitch, nb(5))
    p_sd = np.sqrt(np.maximum(_running_mean(pitch**2, nb(5)) - p_m5**2, 0.0))
    b_moving = _running_mean((b_sd > 0.6).astype(float), nb(11)) > 0.75
    p_moving = _running_mean((p_sd > 0.6).astype(float), nb(11)) > 0.75
    lab[(b_rms > 1.2) & b_moving] = "yaw_oscillation"
    # a step holds its sideslip for > 5 s (an oscillation's peak does not)
    lab[(np.abs(beta_s - base) > 1.5) & (b_sd < 0.5)] = "sideslip_step"
    lab[(p_rms > 1.0) & p_moving] = "pitch_oscillation"
    # a step includes its ramps: grow it over level blocks still well off the level sideslip
    off = np.abs(_running_mean(beta, nb(2)) - base) > 1.0
    step = lab == "sideslip_step"
    for _ in range(nb(4)):
        grow = (np.roll(step, 1) | np.roll(step, -1)) & off & (lab == "straight_level") & ~step
        if not grow.any():
            break
        step |= grow
    lab[step] = "sideslip_step"
    lab[roll > 10.0] = "turn_right"
    lab[roll < -10.0] = "turn_left"
    return lab


def _runs(lab, valid):
    out = []
    n = lab.size
    i = 0
    while i < n:
        if not valid[i]:
            i += 1
            continue
        j = i
        while j < n and valid[j] and lab[j] == lab[i]:
            j += 1
        out.append([lab[i], i, j])
        i = j
    return out


def segment(
    drv: dict[str, np.ndarray],
    valid: np.ndarray,
    block_s: float,
    max_segment_s: float = 60.0,
    min_blocks: int = 3,
    folds: int = 5,
) -> list[Segment]:
    """Partition the valid blocks into labelled segments; assigns cross-validation folds."""
    lab = classify(drv, block_s)
    runs = _runs(lab, valid)
    # short runs join the longer neighbour (contiguous only)
    changed = True
    while changed and len(runs) > 1:
        changed = False
        for k, r in enumerate(runs):
            if r[2] - r[1] >= min_blocks:
                continue
            cands = []
            if k > 0 and runs[k - 1][2] == r[1]:
                cands.append(k - 1)
            if k + 1 < len(runs) and runs[k + 1][1] == r[2]:
                cands.append(k + 1)
            if not cands:
                continue
            j = max(cands, key=lambda c: runs[c][2] - runs[c][1])
            lo, hi = min(r[1], runs[j][1]), max(r[2], runs[j][2])
            runs[j][1], runs[j][2] = lo, hi
            del runs[k]
            changed = True
            break
        # merge equal neighbours created by the joins
        merged = []
        for r in runs:
            if merged and merged[-1][0] == r[0] and merged[-1][2] == r[1]:
                merged[-1][2] = r[2]
            else:
                merged.append(r)
        runs = merged
    max_b = max(min_blocks, int(round(max_segment_s / block_s)))
    segs = []
    for label, b0, b1 in runs:
        n = b1 - b0
        pieces = max(1, int(round(n / max_b)))
        edges = np.linspace(b0, b1, pieces + 1).round().astype(int)
        for a, b in zip(edges[:-1], edges[1:]):
            if b > a:
                segs.append(Segment(label, int(a), int(b)))
    counts = {}
    for s in segs:
        k = counts.get(s.label, 0)
        counts[s.label] = k + 1
        s.name = f"{s.label}#{k + 1}"
    assign_folds(segs, folds)
    return segs


def assign_folds(segs: list[Segment], folds: int) -> None:
    """Round-robin within each label, so every fold holds some of each kind of manoeuvre."""
    nxt = {}
    offset = 0
    for s in segs:
        if s.label not in nxt:
            nxt[s.label] = offset % max(folds, 1)
            offset += 1
        s.fold = nxt[s.label]
        nxt[s.label] = (nxt[s.label] + 1) % max(folds, 1)


def block_labels(segs: list[Segment], nb: int) -> tuple[np.ndarray, np.ndarray]:
    lab = np.full(nb, "", dtype=object)
    seg_of = np.full(nb, -1, dtype=int)
    for i, s in enumerate(segs):
        lab[s.b0 : s.b1] = s.label
        seg_of[s.b0 : s.b1] = i
    return lab, seg_of


def windows(
    segs: list[Segment],
    valid: np.ndarray,
    alt: np.ndarray,
    block_s: float,
    window_s: float = 180.0,
    max_dalt: float = 300.0,
    max_gap_s: float = 10.0,
) -> list:
    """Wind windows as (b0, b1) block ranges: cut at segment boundaries near ``window_s``, at
    gaps longer than ``max_gap_s`` and where the altitude has moved more than ``max_dalt``."""
    target = max(5, int(round(window_s / block_s)))
    gap = max(1, int(round(max_gap_s / block_s)))
    bounds = sorted({s.b0 for s in segs} | {s.b1 for s in segs})
    idx = np.flatnonzero(valid)
    if idx.size == 0:
        return []
    # continuous stretches
    stretches = []
    start = idx[0]
    prev = idx[0]
    for i in idx[1:]:
        if i - prev > gap:
            stretches.append((start, prev + 1))
            start = i
        prev = i
    stretches.append((start, prev + 1))
    out = []
    min_len = min(20, target)
    for a, b in stretches:
        lo = a
        while lo < b:
            if b - lo <= 1.5 * target:
                hi = b
            else:
                want = lo + target
                cand = [x for x in bounds if lo + 0.7 * target <= x <= lo + 1.3 * target]
                hi = min(cand, key=lambda x: abs(x - want)) if cand else want
            h = alt[lo:hi]
            good = np.isfinite(h)
            if good.any():
                href = h[good][0]
                far = np.flatnonzero(good & (np.abs(h - href) > max_dalt))
                if far.size and far[0] >= min_len:
                    hi = lo + int(far[0])
            if b - hi < min_len:
                hi = b
            out.append((int(lo), int(hi)))
            lo = hi
    return out
