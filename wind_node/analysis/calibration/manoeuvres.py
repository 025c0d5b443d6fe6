"""Manoeuvre detection in a calibration recording.

From the attitude, ground velocity, height and the indicated sideslip/airspeed (all already on the
probe time base), label the intervals a calibration needs:

- ``straight_level``   wings level, constant heading, height, speed, no oscillation or sideslip
- ``turn_left`` / ``turn_right``  |roll| > 10 deg with a steady heading rate (Mallaun Sect. 2.2)
- ``pitch_oscillation``   harmonic pitch (porpoise): high-passed pitch oscillating, wings level
- ``yaw_oscillation``     harmonic yaw: high-passed beta_i oscillating, wings nearly level
- ``sideslip_step``       >= 4 s of constant, non-zero beta_i (Mallaun Sect. 4.2.2)
- ``speed_change``        sustained acceleration or deceleration in level flight
- ``tower_flyby``         a straight-and-level leg near the ground reference height (if given)

plus pairs of straight-and-level legs flown on reverse headings (:func:`reverse_heading_pairs`) and
"stabilised sequences" (:func:`stabilised_sequences`): stretches between turns inside which a
hydrostatic pressure reference (Mallaun Eq. 12) taken at the start stays valid.

Intervals may also be given by the user (:func:`load_intervals`); they replace detection.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from wind_node.analysis.calibration.common import (
    CalibrationError,
    Interval,
    close_gaps,
    running_mean,
    running_std,
    runs,
    sample_period,
    unwrap_heading,
    wrap_pi,
)
from wind_node.physics.constants import DEG

LABELS = (
    "straight_level",
    "turn_left",
    "turn_right",
    "pitch_oscillation",
    "yaw_oscillation",
    "sideslip_step",
    "speed_change",
    "tower_flyby",
)


STRAIGHT_LABELS = ("straight_level", "tower_flyby", "speed_change")  # the DLR steps' straight legs


@dataclass(frozen=True)
class DetectionParams:
    """Thresholds of the detector (angles in degrees, speeds m/s, times s)."""

    turn_roll_deg: float = 10.0
    turn_rate_deg_s: float = 1.0
    turn_min_s: float = 8.0
    level_roll_deg: float = 3.0
    level_rate_deg_s: float = 0.5
    level_vz: float = 1.0
    level_accel: float = 0.1
    level_min_s: float = 6.0
    pair_min_s: float = 10.0
    osc_highpass_s: float = 20.0
    osc_window_s: float = 10.0
    pitch_osc_rms_deg: float = 1.0
    yaw_osc_rms_deg: float = 1.2
    osc_min_s: float = 15.0
    step_beta_deg: float = 2.0
    step_std_deg: float = 0.6
    step_window_s: float = 4.0
    step_min_s: float = 4.0
    speed_accel: float = 0.25
    speed_min_s: float = 5.0
    flyby_height_m: float = 150.0
    reverse_tol_deg: float = 20.0
    reverse_dtas: float = 4.0
    reverse_dalt: float = 150.0
    reverse_max_gap_s: float = 1200.0


def _n(seconds: float, dt: float) -> int:
    return max(int(round(seconds / dt)), 1)


def detect(
    aligned: dict[str, np.ndarray],
    air: dict[str, np.ndarray],
    *,
    ground_altitude: float | None = None,
    params: DetectionParams = DetectionParams(),
) -> list[Interval]:
    """Labelled manoeuvre intervals, sorted by start time.

    aligned: the estimator's aligned columns (t, roll, pitch, heading rad; v_d m/s; alt m).
    air: estimator output with ``beta_i`` (deg) and ``tas`` (m/s) on the same samples.
    ground_altitude: height of the tower/ground pressure reference (m, same datum as ``alt``);
    straight-and-level legs within ``flyby_height_m`` of it are labelled ``tower_flyby``.
    """
    P = params
    t = np.asarray(aligned["t"], dtype=float)
    dt = sample_period(t)
    N = t.size
    roll = np.asarray(aligned["roll"], dtype=float)
    pitch = np.asarray(aligned["pitch"], dtype=float)
    hdg = unwrap_heading(np.nan_to_num(np.asarray(aligned["heading"], dtype=float)))
    vz = -np.asarray(aligned["v_d"], dtype=float)
    alt = np.asarray(aligned["alt"], dtype=float)
    beta_i = np.asarray(air["beta_i"], dtype=float)
    tas = np.asarray(air["tas"], dtype=float)

    n2 = _n(2.0, dt)
    roll_s = running_mean(roll, n2) / DEG
    rate = np.gradient(running_mean(hdg, n2), t) / DEG
    rate_s = running_mean(rate, n2)
    vz_s = running_mean(vz, n2)
    tas_s = running_mean(tas, _n(8.0, dt))
    acc = running_mean(np.gradient(tas_s, t), _n(4.0, dt))
    nh = _n(P.osc_highpass_s, dt)
    nw = _n(P.osc_window_s, dt)
    pitch_hp = (pitch - running_mean(pitch, nh)) / DEG
    pitch_rms = np.sqrt(running_mean(pitch_hp**2, nw))
    beta_hp = beta_i - running_mean(beta_i, nh)
    beta_rms = np.sqrt(running_mean(beta_hp**2, nw))
    ns = _n(P.step_window_s, dt)
    beta_m = running_mean(beta_i, ns)
    beta_sd = running_std(beta_i, ns)

    # turbulence raises the high-passed sideslip everywhere: thresholds relative to its median
    wings = (np.abs(roll_s) < P.level_roll_deg) & (np.abs(rate_s) < P.level_rate_deg_s)
    turb = float(np.nanmedian(beta_rms[wings])) if wings.any() else 0.0
    yaw_thr = max(P.yaw_osc_rms_deg, 3.0 * turb)
    acc_turb = float(np.nanmedian(np.abs(acc[wings]))) if wings.any() else 0.0
    level_acc = max(P.level_accel, 3.0 * acc_turb)
    speed_acc = max(P.speed_accel, 5.0 * acc_turb)
    calm = (
        wings
        & (np.abs(vz_s) < P.level_vz)
        & (pitch_rms < 0.5 * P.pitch_osc_rms_deg)
        & (beta_rms < max(0.5 * P.yaw_osc_rms_deg, 1.5 * turb))
    )
    base = np.nanmedian(beta_m[calm]) if calm.any() else np.nanmedian(beta_m)
    if not np.isfinite(base):
        base = 0.0

    out = []

    def add(mask: np.ndarray, label: str, min_s: float, gap_s: float = 1.0) -> np.ndarray:
        m = close_gaps(mask, _n(gap_s, dt))
        for a, b in runs(m, _n(min_s, dt)):
            out.append(Interval(label, float(t[a]), float(t[b - 1]), {}))
        return m

    turn_r = (roll_s > P.turn_roll_deg) & (rate_s > P.turn_rate_deg_s)
    turn_l = (roll_s < -P.turn_roll_deg) & (rate_s < -P.turn_rate_deg_s)
    turn = np.zeros(N, bool)
    turn |= add(turn_r, "turn_right", P.turn_min_s, 2.0)
    turn |= add(turn_l, "turn_left", P.turn_min_s, 2.0)
    not_turn = ~_dilate(np.abs(roll_s) > P.turn_roll_deg, _n(3.0, dt))

    posc = (pitch_rms > P.pitch_osc_rms_deg) & not_turn
    posc = add(posc, "pitch_oscillation", P.osc_min_s, 3.0)
    # legs at tower fly-by height are fly-bys whatever their sideslip: a crosswind near the ground
    # (shear, a drifting wind) holds beta_i off the flight's baseline there, which the step test
    # below took for sideslip steps (the fly-by lost, the static level undetermined)
    near_ground = (
        (alt - ground_altitude < P.flyby_height_m) if ground_altitude is not None else np.zeros(N, bool)
    )
    # steps: plateaus of constant beta_i away from the level baseline (before the yaw oscillation,
    # whose high-passed rms the steps would also raise)
    step = (
        (np.abs(beta_m - base) > max(P.step_beta_deg, 3.0 * turb))
        & (beta_sd < max(P.step_std_deg, 1.5 * turb))
        & not_turn
        & ~_dilate(posc, _n(2.0, dt))
        & ~near_ground
    )
    step = close_gaps(step, _n(0.3, dt))
    step_runs = runs(step, _n(P.step_min_s, dt))
    step = np.zeros(N, bool)
    for a, b in step_runs:
        step[a:b] = True
    # a yaw oscillation has no plateaus: exclude stretches of steps (and 8 s around them)
    yosc = (beta_rms > yaw_thr) & not_turn & ~posc & ~_dilate(step, _n(8.0, dt))
    yosc = add(yosc, "yaw_oscillation", P.osc_min_s, 3.0)
    step_iv_start = len(out)
    step &= ~yosc
    add(step, "sideslip_step", P.step_min_s, 0.3)
    for iv in out[step_iv_start:]:
        a, b = np.searchsorted(t, [iv.t_start, iv.t_end])
        iv.info["beta_i_deg"] = float(np.nanmean(beta_i[a : b + 1]))
    stepm = _dilate(step, _n(3.0, dt))
    speed = (np.abs(acc) > speed_acc) & not_turn & ~posc & ~yosc & (np.abs(vz_s) < 3 * P.level_vz)
    add(speed, "speed_change", P.speed_min_s, 1.0)

    level = (
        calm
        & (np.abs(acc) < level_acc)
        & ((np.abs(beta_m - base) < max(0.5 * P.step_beta_deg, 2.0 * turb)) | near_ground)
        & ~_dilate(posc | yosc | stepm | turn, _n(3.0, dt))
    )
    lev_start = len(out)
    add(level, "straight_level", P.level_min_s, 3.0)
    for iv in out[lev_start:]:
        a, b = np.searchsorted(t, [iv.t_start, iv.t_end])
        sl = slice(a, b + 1)
        h = np.angle(np.mean(np.exp(1j * np.asarray(aligned["heading"])[sl])))
        iv.info.update(
            heading_deg=float(np.degrees(h) % 360.0),
            tas=float(np.nanmean(tas[sl])),
            alt=float(np.nanmean(alt[sl])),
        )
        if ground_altitude is not None and iv.info["alt"] - ground_altitude < P.flyby_height_m:
            iv.label = "tower_flyby"
    out.sort(key=lambda iv: iv.t_start)
    return out


def _dilate(mask: np.ndarray, n: int) -> np.ndarray:
    if n <= 1:
        return np.asarray(mask, bool)
    return running_mean(np.asarray(mask, float), 2 * n + 1) > 0


def reverse_heading_pairs(
    intervals: Iterable[Interval], params: DetectionParams = DetectionParams()
) -> list[tuple[Interval, Interval]]:
    """Pairs (a, b) of straight-and-level legs on opposite headings at like speed and height.

    Each leg is used once; pairs are formed greedily with the nearest later leg.
    """
    P = params
    legs = [
        iv for iv in intervals if iv.label in ("straight_level", "tower_flyby") and "heading_deg" in iv.info
    ]
    legs = [iv for iv in legs if iv.duration >= P.pair_min_s]
    cand = []
    for i, a in enumerate(legs):
        for j in range(i + 1, len(legs)):
            b = legs[j]
            gap = b.t_start - a.t_end
            if gap > P.reverse_max_gap_s:
                continue
            dh = abs(float(wrap_pi(math.radians(b.info["heading_deg"] - a.info["heading_deg"] - 180.0))))
            if (
                dh < math.radians(P.reverse_tol_deg)
                and abs(b.info["tas"] - a.info["tas"]) < P.reverse_dtas
                and abs(b.info["alt"] - a.info["alt"]) < P.reverse_dalt
            ):
                cand.append((gap, i, j))
    # the closest pairs first; each leg once
    used = set()
    pairs = []
    for gap, i, j in sorted(cand):
        if i in used or j in used:
            continue
        pairs.append((legs[i], legs[j]))
        used.update((i, j))
    pairs.sort(key=lambda p: p[0].t_start)
    return pairs


def stabilised_sequences(
    t: np.ndarray, intervals: Iterable[Interval], max_gap_s: float = 60.0
) -> list[list[Interval]]:
    """Stretches between turns: lists of non-turn intervals with gaps below max_gap_s.

    Within one sequence the hydrostatic reference (Eq. 12) is taken at the first straight-level
    sample, so that slow pressure drifts do not build up over a whole flight.
    """
    ivs = sorted([iv for iv in intervals if not iv.label.startswith("turn")], key=lambda iv: iv.t_start)
    turns = sorted([iv for iv in intervals if iv.label.startswith("turn")], key=lambda iv: iv.t_start)
    seqs, cur = [], []
    for iv in ivs:
        if cur:
            prev_end = max(x.t_end for x in cur)
            crossed = any(tr.t_start >= prev_end - 1e-9 and tr.t_start <= iv.t_start for tr in turns)
            if crossed or iv.t_start - prev_end > max_gap_s:
                seqs.append(cur)
                cur = []
        cur.append(iv)
    if cur:
        seqs.append(cur)
    return seqs


def load_intervals(path: str) -> list[Interval]:
    """Intervals from a JSON or YAML file: a list of {label, t_start, t_end} (s, probe time).

    A value that is not a file and starts with ``[`` or ``{`` is taken as the list itself."""
    import os

    if not os.path.exists(path) and path.lstrip().startswith(("[", "{")):
        text, path = path, "--intervals"
    else:
        try:
            with open(path, encoding="utf-8") as f:
                text = f.read()
        except OSError as e:
            raise CalibrationError(f"cannot read intervals file {path}: {e.strerror}") from None
        except UnicodeDecodeError:
            raise CalibrationError(f"intervals file {path} is not UTF-8 text") from None
    try:
        data = json.loads(text)
    except ValueError:
        import yaml

        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as e:
            raise CalibrationError(f"intervals file {path} is neither JSON nor YAML: {e}") from None
    if isinstance(data, dict):
        data = data.get("intervals", data.get("segments"))
    if not isinstance(data, list):
        raise CalibrationError(f"intervals file {path} must hold a list of intervals")
    if not data:
        raise CalibrationError(
            f"intervals file {path} holds no intervals (an empty list): give at "
            "least one {label, t_start, t_end}, or leave out --intervals to detect them"
        )
    out = []
    for k, d in enumerate(data):
        try:
            label, a, b = (
                (d[0], d[1], d[2]) if isinstance(d, (list, tuple)) else (d["label"], d["t_start"], d["t_end"])
            )
            if isinstance(a, bool) or isinstance(b, bool):  # YAML's true is no time
                raise TypeError
            a, b = float(a), float(b)
        except (KeyError, IndexError, TypeError, ValueError):
            raise CalibrationError(
                f"interval {k} in {path}: needs label, t_start, t_end (numbers, s)"
            ) from None
        label = normalise_label(str(label))
        if label not in LABELS:
            raise CalibrationError(
                f"interval {k} in {path}: unknown label {label!r} " f"(one of {', '.join(LABELS)})"
            )
        if not (math.isfinite(a) and math.isfinite(b)):
            raise CalibrationError(f"interval {k} in {path}: t_start and t_end must be finite numbers")
        if not b > a:
            raise CalibrationError(f"interval {k} in {path}: t_end must be after t_start")
        if not INTERVAL_MIN_S <= b - a <= INTERVAL_MAX_S:
            raise CalibrationError(
                f"interval {k} in {path}: {b - a:.3g} s long; a manoeuvre lasts "
                f"{INTERVAL_MIN_S:g} s to {INTERVAL_MAX_S / 3600:g} h"
            )
        out.append(Interval(label, a, b, {}))
    out.sort(key=lambda iv: iv.t_start)
    for prev, iv in zip(out, out[1:]):  # the same samples twice would count their points twice
        if iv.label == prev.label and iv.t_start < prev.t_end:
            raise CalibrationError(
                f"intervals in {path}: two {iv.label} intervals overlap "
                f"({prev.t_start:.3f}..{prev.t_end:.3f} and {iv.t_start:.3f}..{iv.t_end:.3f} s)"
            )
    return out


INTERVAL_MIN_S = 1.0  # shorter holds a few scans: no fit (a 1-ms one failed inside the fit)
INTERVAL_MAX_S = 24 * 3600.0


_ALIASES = {
    "level": "straight_level",
    "straight": "straight_level",
    "straight_and_level": "straight_level",
    "reverse_heading": "straight_level",
    "porpoise": "pitch_oscillation",
    "pitch_osc": "pitch_oscillation",
    "yaw_osc": "yaw_oscillation",
    "yawing": "yaw_oscillation",
    "sideslip": "sideslip_step",
    "steady_sideslip": "sideslip_step",
    "tower": "tower_flyby",
    "tower_fly_by": "tower_flyby",
    "flyby": "tower_flyby",
    "acceleration": "speed_change",
    "deceleration": "speed_change",
    "speed": "speed_change",
}


def normalise_label(label: str) -> str:
    s = label.strip().lower().replace("-", "_").replace(" ", "_")
    return _ALIASES.get(s, s)


def annotate(
    intervals: list[Interval], aligned: dict[str, np.ndarray], air: dict[str, np.ndarray]
) -> list[Interval]:
    """Fill heading/tas/alt/beta information of given intervals (for user-supplied ones)."""
    t = np.asarray(aligned["t"])
    for iv in intervals:
        a, b = np.searchsorted(t, [iv.t_start, iv.t_end])
        if b <= a:
            raise CalibrationError(f"interval {iv.label} {iv.t_start:.1f}-{iv.t_end:.1f} s holds no samples")
        sl = slice(a, b)
        if iv.label in STRAIGHT_LABELS:
            # a straight leg with turns in it: eps_b took the turns' w for <w> = 0 on straight
            # flight (an audit: one "straight_level" over the whole flight, z 3.7, accepted)
            roll = np.abs(np.asarray(aligned["roll"])[sl])
            banked = float(np.mean(roll[np.isfinite(roll)] > np.radians(DetectionParams.turn_roll_deg)))
            if banked > 0.1:
                raise CalibrationError(
                    f"interval {iv.label} {iv.t_start:.1f}-{iv.t_end:.1f} s is not straight flight: "
                    f"|roll| > {DetectionParams.turn_roll_deg:g} deg for {100 * banked:.0f} % of it"
                )
        h = np.angle(np.mean(np.exp(1j * np.asarray(aligned["heading"])[sl])))
        iv.info.setdefault("heading_deg", float(np.degrees(h) % 360.0))
        iv.info.setdefault("tas", float(np.nanmean(np.asarray(air["tas"])[sl])))
        iv.info.setdefault("alt", float(np.nanmean(np.asarray(aligned["alt"])[sl])))
        iv.info.setdefault("beta_i_deg", float(np.nanmean(np.asarray(air["beta_i"])[sl])))
    return intervals
