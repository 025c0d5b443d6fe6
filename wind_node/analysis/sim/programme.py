"""Flight programme: labelled segments turned into smooth, analytic control channels.

A programme is a start state plus a list of :class:`Segment`. :func:`build` expands it into a
:class:`ProgrammeModel`: four channels of time (seconds from the programme start) that the aircraft
model evaluates at any instant, with analytic derivatives and integrals:

- ``V``      airspeed relative to the reference air (m/s) — the mean wind when the aircraft flies
             relative to the wind (the default), else the ground;
- ``chi``    turn rate of the air-relative track (rad/s; integral = track angle, rad, from north,
             clockwise);
- ``hdot``   vertical speed (m/s, up; integral = altitude change, m);
- ``beta``   commanded sideslip (rad, contract sign: + flow from the right).

Every waveform is built from quintic smooth steps S(x) = 10x³ − 15x⁴ + 6x⁵ (zero first and second
derivative at both ends), so segments join with continuous attitude, speed and rates.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from wind_node.physics.constants import G0  # m/s², standard gravity

SEGMENT_KINDS = (
    "level",
    "reverse",
    "pitch_osc",
    "yaw_osc",
    "sideslip",
    "turn",
    "speed",
    "tower",
    "climb",
    "descent",
)


# --------------------------------------------------------------------------- smooth primitives
def _s(x: npt.ArrayLike) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (10.0 + x * (-15.0 + 6.0 * x))


def _s1(x: npt.ArrayLike) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return 30.0 * x * x * (1.0 - x) ** 2


def _s2(x: npt.ArrayLike) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x)


def _sint(x: np.ndarray) -> np.ndarray:
    """∫₀ˣ S; for x > 1 it grows as (x − 1) + 1/2."""
    xc = np.clip(x, 0.0, 1.0)
    inner = xc**4 * (2.5 + xc * (-3.0 + xc))
    return inner + np.maximum(x - 1.0, 0.0)


@dataclass(frozen=True)
class _Step:
    """A·S((t − t0)/T): a smooth change by A over [t0, t0 + T]."""

    t0: float
    T: float
    A: float

    @property
    def t_end(self) -> float:
        return self.t0 + self.T


@dataclass(frozen=True)
class _Wave:
    """g(t) = A·sin(ω(t − t0))·E(t), E a plateau over [t0, t0 + D] with ramps of `ramp` s.

    ``deriv=False``: the channel value is g. ``deriv=True``: the channel value is g′ (so its
    integral, g, is analytic) — used for the porpoise, whose altitude is g.
    """

    t0: float
    D: float
    period: float
    A: float
    ramp: float
    deriv: bool = False

    @property
    def t_end(self) -> float:
        return self.t0 + self.D


def _wave_parts(ev: _Wave, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return g, g', g'' on t (t inside the support)."""
    w = 2.0 * math.pi / ev.period
    tau = t - ev.t0
    x1 = tau / ev.ramp
    x2 = (tau - (ev.D - ev.ramp)) / ev.ramp
    E = _s(x1) - _s(x2)
    E1 = (_s1(x1) - _s1(x2)) / ev.ramp
    E2 = (_s2(x1) - _s2(x2)) / ev.ramp**2
    sn, cs = np.sin(w * tau), np.cos(w * tau)
    g = ev.A * sn * E
    g1 = ev.A * (w * cs * E + sn * E1)
    g2 = ev.A * (-w * w * sn * E + 2.0 * w * cs * E1 + sn * E2)
    return g, g1, g2


class Channel:
    """Sum of smooth steps and waves, evaluated on sorted or unsorted time arrays."""

    def __init__(self, initial: float = 0.0) -> None:
        self.initial = float(initial)
        self.steps: list[_Step] = []
        self.waves: list[_Wave] = []

    def add_step(self, t0: float, T: float, A: float) -> None:
        if A != 0.0:
            self.steps.append(_Step(float(t0), float(T), float(A)))

    def add_plateau(self, a: float, b: float, ramp: float, A: float) -> None:
        """A over [a + ramp, b − ramp], smooth ramps at both ends (integral A·(b − a − ramp))."""
        self.add_step(a, ramp, A)
        self.add_step(b - ramp, ramp, -A)

    def add_wave(
        self, t0: float, D: float, period: float, A: float, ramp: float, deriv: bool = False
    ) -> None:
        if A != 0.0:
            self.waves.append(_Wave(float(t0), float(D), float(period), float(A), float(ramp), bool(deriv)))

    def final(self) -> float:
        return self.initial + sum(s.A for s in self.steps)

    def eval(self, t: npt.ArrayLike, order: int = 0) -> np.ndarray:
        """order 0: value; 1: first derivative; -1: integral from t = 0 (value at t<0 included)."""
        t = np.asarray(t, dtype=float)
        if order == -1:
            out = self.initial * t
        elif order == 0:
            out = np.full(t.shape, self.initial)
        else:
            out = np.zeros(t.shape)
        if not (self.steps or self.waves):
            return out
        order_idx = np.argsort(t, kind="stable")
        ts = t[order_idx]
        acc = np.zeros(ts.shape)
        for s in self.steps:
            i0 = np.searchsorted(ts, s.t0, "left")
            i1 = np.searchsorted(ts, s.t_end, "right")
            if order == 0:
                if i1 > i0:
                    acc[i0:i1] += s.A * _s((ts[i0:i1] - s.t0) / s.T)
                acc[i1:] += s.A
            elif order == 1:
                if i1 > i0:
                    acc[i0:i1] += s.A / s.T * _s1((ts[i0:i1] - s.t0) / s.T)
            else:  # integral from 0; steps start at t0 >= 0
                acc[i0:] += s.A * s.T * _sint((ts[i0:] - s.t0) / s.T)
        for wv in self.waves:
            i0 = np.searchsorted(ts, wv.t0, "left")
            i1 = np.searchsorted(ts, wv.t_end, "right")
            if i1 <= i0:
                continue
            g, g1, g2 = _wave_parts(wv, ts[i0:i1])
            if wv.deriv:
                parts = {-1: g, 0: g1, 1: g2}
            else:
                if order == -1:
                    raise ValueError("integral of a plain wave channel is not available")
                parts = {0: g, 1: g1}
            acc[i0:i1] += parts[order]
        out[order_idx] += acc
        return out


# --------------------------------------------------------------------------- segments
@dataclass(frozen=True)
class Segment:
    """One programme element. ``kind`` is one of SEGMENT_KINDS; ``params`` its settings
    (see the constructor functions below for names, units and defaults)."""

    kind: str
    params: dict = field(default_factory=dict)
    label: str | None = None

    def to_dict(self) -> dict:
        return {"kind": self.kind, "params": dict(self.params), "label": self.label}

    @classmethod
    def from_dict(cls, d: dict) -> Segment:
        return cls(kind=d["kind"], params=dict(d.get("params", {})), label=d.get("label"))


def level(duration_s: float, label: str | None = None) -> Segment:
    """Straight and level flight for `duration_s` s."""
    return Segment("level", {"duration_s": duration_s}, label)


def tower(duration_s: float, max_agl_m: float = 100.0) -> Segment:
    """Constant-height low pass for a tower fly-by; fails unless the aircraft is within
    `max_agl_m` of the ground (descend first)."""
    return Segment("tower", {"duration_s": duration_s, "max_agl_m": max_agl_m})


def reverse(leg_s: float, bank_deg: float = 25.0, direction: str = "right", roll_s: float = 4.0) -> Segment:
    """Reverse-heading pair: level leg `reverse_a`, a 180° coordinated turn, level leg
    `reverse_b` on the opposite heading."""
    return Segment(
        "reverse", {"leg_s": leg_s, "bank_deg": bank_deg, "direction": direction, "roll_s": roll_s}
    )


def turn(angle_deg: float, bank_deg: float = 25.0, roll_s: float = 4.0) -> Segment:
    """Coordinated level turn through `angle_deg` (positive right/clockwise) at `bank_deg`
    steady bank; roll-in and roll-out take `roll_s` s each."""
    return Segment("turn", {"angle_deg": angle_deg, "bank_deg": bank_deg, "roll_s": roll_s})


def pitch_osc(cycles: int = 10, period_s: float = 7.0, pitch_amp_deg: float = 3.0) -> Segment:
    """Harmonic pitch oscillation (porpoise), Mallaun et al. Sect. 5.2: period 7 s, pitch
    amplitude 3° (vertical speed about ±3 m/s); the altitude oscillates about the entry height."""
    return Segment("pitch_osc", {"cycles": cycles, "period_s": period_s, "pitch_amp_deg": pitch_amp_deg})


def yaw_osc(cycles: int = 10, period_s: float = 10.0, beta_amp_deg: float = 4.0) -> Segment:
    """Harmonic yaw oscillation, Mallaun et al. Sect. 5.1: sideslip ±4°, period 10 s, track held,
    wings about level."""
    return Segment("yaw_osc", {"cycles": cycles, "period_s": period_s, "beta_amp_deg": beta_amp_deg})


def sideslip(
    steps_deg: Sequence[float] = (3.0, -3.0, 5.0, -5.0, 7.0, -7.0),
    hold_s: float = 10.0,
    between_s: float = 8.0,
    ramp_s: float = 2.0,
) -> Segment:
    """Steady-sideslip steps (Mallaun Sect. 4.2.2): each step ramps in over `ramp_s`, holds
    `hold_s`, ramps out; `between_s` of level flight separate the steps (labelled `level`)."""
    return Segment(
        "sideslip", {"steps_deg": list(steps_deg), "hold_s": hold_s, "between_s": between_s, "ramp_s": ramp_s}
    )


def speed(tas: float, duration_s: float = 30.0) -> Segment:
    """Smooth speed change to `tas` m/s over `duration_s` s at constant altitude."""
    return Segment("speed", {"tas": tas, "duration_s": duration_s})


def climb(
    dh_m: float | None = None, to_alt_m: float | None = None, rate_ms: float = 4.0, ramp_s: float = 5.0
) -> Segment:
    """Climb by `dh_m` or to `to_alt_m` (m) at `rate_ms` (m/s) with smooth entry and exit."""
    return Segment("climb", {"dh_m": dh_m, "to_alt_m": to_alt_m, "rate_ms": rate_ms, "ramp_s": ramp_s})


def descent(
    dh_m: float | None = None,
    to_alt_m: float | None = None,
    to_agl_m: float | None = None,
    rate_ms: float = 5.0,
    ramp_s: float = 5.0,
) -> Segment:
    """Descent by `dh_m`, to `to_alt_m` or to `to_agl_m` above the ground, at `rate_ms` m/s."""
    return Segment(
        "descent",
        {"dh_m": dh_m, "to_alt_m": to_alt_m, "to_agl_m": to_agl_m, "rate_ms": rate_ms, "ramp_s": ramp_s},
    )


@dataclass(frozen=True)
class Programme:
    """Start state and segments: heading in degrees true, altitude ellipsoidal (m), lat/lon deg."""

    segments: tuple = ()
    tas: float = 70.0
    heading_deg: float = 0.0
    alt: float = 3000.0
    lat: float = 48.08
    lon: float = 11.28

    def __post_init__(self) -> None:
        object.__setattr__(self, "segments", tuple(self.segments))

    def to_dict(self) -> dict:
        return {
            "segments": [s.to_dict() for s in self.segments],
            "tas": self.tas,
            "heading_deg": self.heading_deg,
            "alt": self.alt,
            "lat": self.lat,
            "lon": self.lon,
        }

    @classmethod
    def from_dict(cls, d: dict) -> Programme:
        segs = tuple(Segment.from_dict(s) for s in d.get("segments", []))
        return cls(segments=segs, **{k: d[k] for k in ("tas", "heading_deg", "alt", "lat", "lon") if k in d})


@dataclass
class SegmentWindow:
    """An expanded, labelled time window (s from the programme start)."""

    label: str
    t_start: float
    t_end: float
    kind: str
    group: int  # index of the programme Segment that produced it
    info: dict = field(default_factory=dict)

    def to_dict(self, epoch: float = 0.0) -> dict:
        return {
            "label": self.label,
            "t_start": self.t_start + epoch,
            "t_end": self.t_end + epoch,
            "kind": self.kind,
            "group": self.group,
            "info": self.info,
        }


@dataclass
class ProgrammeModel:
    V: Channel
    chi_rate: Channel
    hdot: Channel
    beta: Channel
    chi0: float
    alt0: float
    lat0: float
    lon0: float
    duration: float
    windows: list

    def chi(self, t: npt.ArrayLike) -> np.ndarray:
        return self.chi0 + self.chi_rate.eval(t, -1)

    def alt(self, t: npt.ArrayLike) -> np.ndarray:
        return self.alt0 + self.hdot.eval(t, -1)

    def path_length(self, t: npt.ArrayLike) -> np.ndarray:
        """∫ V dt from 0 (m): distance flown through the reference air."""
        return self.V.eval(t, -1)


def _num(
    params: dict, name: str, default: float | None = None, positive: bool = False, kind: str = ""
) -> float:
    v = params.get(name, default)
    if v is None:
        raise ValueError(f"{kind} segment needs '{name}'")
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"{kind} segment: '{name}' must be a finite number, got {v!r}")
    if positive and v <= 0:
        raise ValueError(f"{kind} segment: '{name}' must be > 0, got {v!r}")
    return float(v)


def _oscillation(
    p: dict, kind: str, period_s: float, amp_key: str, amp_deg: float
) -> tuple[int, float, float]:
    """(cycles, period s, amplitude rad) of an oscillation segment's parameters; at least 3
    cycles: the first and last fade in and out."""
    n = int(_num(p, "cycles", 10, positive=True, kind=kind))
    per = _num(p, "period_s", period_s, positive=True, kind=kind)
    amp = math.radians(_num(p, amp_key, amp_deg, kind=kind))
    if n < 3:
        raise ValueError(f"{kind} needs at least 3 cycles (one each to fade in and out)")
    return n, per, amp


def _oscillation_window(
    label: str, t: float, n: int, per: float, kind: str, group: int, base_info: dict, **amplitudes: float
) -> SegmentWindow:
    """The window of n cycles of period per (s) from t; steady without the fading first and last."""
    return SegmentWindow(
        label,
        t,
        t + n * per,
        kind,
        group,
        dict(base_info, period_s=per, **amplitudes, t_steady=[t + per, t + (n - 1) * per]),
    )


def build(
    prog: Programme, ground_alt: float = 0.0, trim_alpha: Callable[[float, float], float] | None = None
) -> ProgrammeModel:
    """Expand a programme into analytic channels and labelled windows.

    `trim_alpha(V, alt)` (rad), the lift part α − α_zero_lift of the trim angle of attack, sizes
    the porpoise so that the pitch amplitude is as asked; without it the flight-path amplitude
    equals the pitch amplitude.
    Raises ValueError with a one-line reason for a segment that cannot be flown.
    """
    if not prog.segments:
        raise ValueError("programme has no segments")
    if not (20.0 <= prog.tas <= 300.0):
        raise ValueError(f"start tas {prog.tas} m/s outside 20..300")
    if prog.alt < ground_alt:
        raise ValueError(f"start altitude {prog.alt} m below the ground ({ground_alt} m)")
    V = Channel(prog.tas)
    chi_rate = Channel(0.0)
    hdot = Channel(0.0)
    beta = Channel(0.0)
    windows: list[SegmentWindow] = []
    t = 0.0
    v_now = float(prog.tas)
    alt_now = float(prog.alt)
    pair = 0

    def add_turn(
        t0: float,
        angle_deg: float,
        bank_deg: float,
        roll_s: float,
        label: str,
        gi: int,
        info: dict | None = None,
    ) -> float:
        if not (0.0 < abs(bank_deg) <= 60.0):
            raise ValueError(f"turn bank {bank_deg}° outside 0..60")
        rate = G0 * math.tan(math.radians(abs(bank_deg))) / v_now
        ang = math.radians(angle_deg)
        dur = abs(ang) / rate + roll_s
        if dur < 2.0 * roll_s:  # short turn: lower the rate so ramps fit
            dur = 2.0 * roll_s
            rate = abs(ang) / roll_s
        chi_rate.add_plateau(t0, t0 + dur, roll_s, math.copysign(rate, ang))
        d = {
            "angle_deg": angle_deg,
            "bank_deg": bank_deg,
            "tas": v_now,
            "alt": alt_now,
            "t_steady": [t0 + roll_s, t0 + dur - roll_s],
        }
        d.update(info or {})
        windows.append(SegmentWindow(label, t0, t0 + dur, "turn", gi, d))
        return t0 + dur

    for gi, seg in enumerate(prog.segments):
        if not isinstance(seg, Segment):
            raise ValueError(f"segment {gi} is not a Segment")
        k, p = seg.kind, seg.params
        if k not in SEGMENT_KINDS:
            raise ValueError(f"unknown segment kind {k!r} (one of {', '.join(SEGMENT_KINDS)})")
        lab = seg.label or k
        base_info = {"tas": v_now, "alt": alt_now}
        if k in ("level", "tower"):
            d = _num(p, "duration_s", positive=True, kind=k)
            if k == "tower":
                agl = alt_now - ground_alt
                if agl > _num(p, "max_agl_m", 100.0, kind=k):
                    raise ValueError(f"tower segment at {agl:.0f} m above ground: descend first")
                base_info["agl"] = agl
            windows.append(SegmentWindow(lab, t, t + d, k, gi, dict(base_info, t_steady=[t, t + d])))
            t += d
        elif k == "reverse":
            leg = _num(p, "leg_s", positive=True, kind=k)
            bank = _num(p, "bank_deg", 25.0, kind=k)
            roll_s = _num(p, "roll_s", 4.0, positive=True, kind=k)
            direction = p.get("direction", "right")
            if direction not in ("right", "left"):
                raise ValueError(f"reverse direction must be 'right' or 'left', not {direction!r}")
            info = dict(base_info, pair=pair)
            windows.append(
                SegmentWindow(f"{lab}_a", t, t + leg, "level", gi, dict(info, t_steady=[t, t + leg]))
            )
            t += leg
            ang = 180.0 if direction == "right" else -180.0
            t = add_turn(t, ang, bank, roll_s, "turn", gi, {"pair": pair})
            windows.append(
                SegmentWindow(f"{lab}_b", t, t + leg, "level", gi, dict(info, t_steady=[t, t + leg]))
            )
            t += leg
            pair += 1
        elif k == "turn":
            t = add_turn(
                t,
                _num(p, "angle_deg", kind=k),
                _num(p, "bank_deg", 25.0, kind=k),
                _num(p, "roll_s", 4.0, positive=True, kind=k),
                lab,
                gi,
            )
        elif k == "pitch_osc":
            n, per, amp = _oscillation(p, k, 7.0, "pitch_amp_deg", 3.0)
            w = 2.0 * math.pi / per
            # pitch = gamma + alpha(n): alpha - alpha_0 scales with the load factor
            # 1 + V*gamma_dot/g, a quarter period out of phase with gamma, so
            # |theta| = |gamma|*sqrt(1 + ((alpha_trim - alpha_0) V w/g)^2).
            a_tr = trim_alpha(v_now, alt_now) if trim_alpha else 0.0
            g_amp = amp / math.sqrt(1.0 + (a_tr * v_now * w / G0) ** 2)
            h_amp = v_now * math.sin(g_amp) / w  # altitude amplitude, m
            hdot.add_wave(t, n * per, per, h_amp, per, deriv=True)
            windows.append(
                _oscillation_window(
                    lab, t, n, per, k, gi, base_info, pitch_amp_deg=math.degrees(amp), vz_amp=h_amp * w
                )
            )
            t += n * per
        elif k == "yaw_osc":
            n, per, amp = _oscillation(p, k, 10.0, "beta_amp_deg", 4.0)
            beta.add_wave(t, n * per, per, amp, per)
            windows.append(
                _oscillation_window(lab, t, n, per, k, gi, base_info, beta_amp_deg=math.degrees(amp))
            )
            t += n * per
        elif k == "sideslip":
            steps = p.get("steps_deg", [3.0, -3.0, 5.0, -5.0, 7.0, -7.0])
            hold = _num(p, "hold_s", 10.0, positive=True, kind=k)
            between = _num(p, "between_s", 8.0, positive=True, kind=k)
            ramp = _num(p, "ramp_s", 2.0, positive=True, kind=k)
            if not steps:
                raise ValueError("sideslip segment needs at least one step")
            for j, b in enumerate(steps):
                if isinstance(b, bool) or not isinstance(b, (int, float)) or abs(b) > 20:
                    raise ValueError(f"sideslip step {b!r} must be a number of degrees within ±20")
                d = hold + 2 * ramp
                beta.add_plateau(t, t + d, ramp, math.radians(b))
                windows.append(
                    SegmentWindow(
                        lab,
                        t,
                        t + d,
                        k,
                        gi,
                        dict(base_info, beta_deg=float(b), step=j, t_steady=[t + ramp, t + ramp + hold]),
                    )
                )
                t += d
                windows.append(
                    SegmentWindow(
                        "level", t, t + between, "level", gi, dict(base_info, t_steady=[t, t + between])
                    )
                )
                t += between
        elif k == "speed":
            v_new = _num(p, "tas", positive=True, kind=k)
            d = _num(p, "duration_s", 30.0, positive=True, kind=k)
            if not (20.0 <= v_new <= 300.0):
                raise ValueError(f"speed target {v_new} m/s outside 20..300")
            V.add_step(t, d, v_new - v_now)
            windows.append(
                SegmentWindow(
                    lab, t, t + d, k, gi, dict(base_info, tas_from=v_now, tas_to=v_new, t_steady=[t, t + d])
                )
            )
            v_now = v_new
            t += d
        elif k in ("climb", "descent"):
            rate = _num(p, "rate_ms", 4.0 if k == "climb" else 5.0, positive=True, kind=k)
            ramp = _num(p, "ramp_s", 5.0, positive=True, kind=k)
            if p.get("dh_m") is not None:
                dh = abs(_num(p, "dh_m", kind=k))
            elif p.get("to_alt_m") is not None:
                dh = abs(_num(p, "to_alt_m", kind=k) - alt_now)
            elif k == "descent" and p.get("to_agl_m") is not None:
                dh = abs(alt_now - ground_alt - _num(p, "to_agl_m", kind=k))
            else:
                raise ValueError(
                    f"{k} segment needs dh_m or to_alt_m" + (" or to_agl_m" if k == "descent" else "")
                )
            sign = 1.0 if k == "climb" else -1.0
            if p.get("to_alt_m") is not None and (p["to_alt_m"] - alt_now) * sign < 0:
                raise ValueError(f"{k} to {p['to_alt_m']} m from {alt_now:.0f} m " "goes the wrong way")
            if rate >= 0.5 * v_now:
                raise ValueError(f"{k} rate {rate} m/s too steep for {v_now} m/s airspeed")
            if dh <= 0:
                continue
            d = dh / rate + ramp
            if d < 2 * ramp:  # small height change: slower rate so the ramps fit
                d = 2 * ramp
                rate = dh / ramp
            hdot.add_plateau(t, t + d, ramp, sign * rate)
            alt_new = alt_now + sign * dh
            if alt_new < ground_alt + 5.0:
                raise ValueError(f"{k} ends {alt_new - ground_alt:.0f} m above the ground")
            windows.append(
                SegmentWindow(
                    lab,
                    t,
                    t + d,
                    k,
                    gi,
                    dict(base_info, alt_from=alt_now, alt_to=alt_new, t_steady=[t + ramp, t + d - ramp]),
                )
            )
            alt_now = alt_new
            t += d
    return ProgrammeModel(
        V=V,
        chi_rate=chi_rate,
        hdot=hdot,
        beta=beta,
        chi0=math.radians(prog.heading_deg),
        alt0=float(prog.alt),
        lat0=float(prog.lat),
        lon0=float(prog.lon),
        duration=t,
        windows=windows,
    )
