"""Concealed cases: simulated recordings in which one effect of the contract's list is hidden.

Each case (``CASES``) is a flight programme, an atmosphere, the simulator's truth installation
(the Caravan-like boom probe of ``wind_node.analysis.sim.scenarios``, with its lever arm, upwash and
sidewash, offsets, static source error, asymmetric sideslip error and recovery factor) and an
installation file that equals the truth except for the concealed effect. So the effect sits
beside other effects that the file already models correctly; it is sized to be comparable to the
turbulence and noise (``size_ratio`` in :func:`run_case` measures that), and it shows only in
some manoeuvres (sideslip errors only in sideslip steps, a delay or lever arm only while the
aircraft rotates, ...). ``scale`` shortens the programme (tests) or keeps it full (the README
table from ``tools/concealed_cases.py``); the seed changes turbulence and noise.

Used by ``tests/diagnosis`` and ``tools/concealed_cases.py``; nothing else depends on it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from wind_node.analysis.sim import programme as P
from wind_node.analysis.sim.atmosphere import Atmosphere, Turbulence
from wind_node.analysis.sim.probe import BoomVibration, StaticRollError, TubeResonance
from wind_node.analysis.sim.scenarios import CARAVAN_INSTALLATION, scaled_count, scaled_s
from wind_node.analysis.sim.simulate import Extras, SimConfig, simulate
from wind_node.physics import estimator

if TYPE_CHECKING:
    from wind_node.analysis.diagnosis.core import Diagnosis, Options
    from wind_node.physics.installation import Installation

TRUTH = CARAVAN_INSTALLATION


# ------------------------------------------------------------------ flight programmes
def _speed_legs(s: float) -> tuple[P.Segment, ...]:
    """Reverse-heading legs at 60 and 80 m/s between speed changes: how the speeds and the
    mixed flights begin."""
    return (
        P.level(scaled_s(30, s, 10)),
        P.speed(60.0, scaled_s(30, s, 12)),
        P.reverse(scaled_s(60, s, 20), 25.0),
        P.speed(80.0, scaled_s(40, s, 15)),
        P.reverse(scaled_s(60, s, 20), 25.0),
        P.speed(70.0, scaled_s(30, s, 12)),
    )


def prog_speeds(s: float, heading: float = 250.0) -> P.Programme:
    """Reverse-heading legs at 60 and 80 m/s, speed changes, a 360 deg turn."""
    segs = (
        *_speed_legs(s),
        P.turn(360.0, 25.0),
        P.level(scaled_s(30, s, 10)),
        P.speed(85.0, scaled_s(40, s, 15)),
        P.level(scaled_s(20, s, 8)),
        P.speed(60.0, scaled_s(40, s, 15)),
        P.level(scaled_s(20, s, 8)),
    )
    return P.Programme(segments=segs, tas=70.0, heading_deg=heading, alt=2500.0)


def prog_sideslip(s: float, heading: float = 250.0) -> P.Programme:
    """Sideslip steps +-3, +-5, +-7 deg on two headings, a level leg."""
    hold, betw = scaled_s(10, s, 8), scaled_s(8, s, 5)
    segs = (
        P.level(scaled_s(30, s, 10)),
        P.sideslip(hold_s=hold, between_s=betw),
        P.turn(180.0, 25.0),
        P.level(scaled_s(20, s, 8)),
        P.sideslip(hold_s=hold, between_s=betw),
        P.level(scaled_s(40, s, 15)),
    )
    return P.Programme(segments=segs, tas=70.0, heading_deg=heading, alt=2500.0)


def prog_oscillations(s: float, heading: float = 80.0) -> P.Programme:
    """Pitch and yaw oscillations on two headings, turns between."""
    segs = (
        P.level(scaled_s(30, s, 10)),
        P.pitch_osc(scaled_count(10, s, 4)),
        P.level(scaled_s(20, s, 8)),
        P.yaw_osc(scaled_count(10, s, 4)),
        P.turn(180.0, 25.0),
        P.level(scaled_s(20, s, 8)),
        P.pitch_osc(scaled_count(10, s, 4)),
        P.level(scaled_s(20, s, 8)),
        P.yaw_osc(scaled_count(10, s, 4)),
        P.turn(-180.0, 25.0),
        P.level(scaled_s(30, s, 10)),
    )
    return P.Programme(segments=segs, tas=70.0, heading_deg=heading, alt=2500.0)


def prog_turns(s: float, heading: float = 0.0) -> P.Programme:
    """360 deg turns both ways at 20-30 deg of bank, a reverse-heading pair."""
    segs = (
        P.level(scaled_s(30, s, 10)),
        P.turn(360.0, 25.0),
        P.level(scaled_s(20, s, 8)),
        P.turn(-360.0, 30.0),
        P.level(scaled_s(20, s, 8)),
        P.reverse(scaled_s(60, s, 20), 20.0),
        P.level(scaled_s(20, s, 8)),
        P.turn(360.0, 20.0),
        P.level(scaled_s(30, s, 10)),
    )
    return P.Programme(segments=segs, tas=70.0, heading_deg=heading, alt=2500.0)


def prog_attack(s: float, heading: float = 120.0) -> P.Programme:
    """Pitch oscillations at three speeds (the angle of attack changes with speed and in the
    oscillation), with a turn so that the wind is seen from two sides."""
    segs = (
        P.level(scaled_s(30, s, 10)),
        P.speed(60.0, scaled_s(30, s, 12)),
        P.pitch_osc(scaled_count(10, s, 4)),
        P.speed(85.0, scaled_s(40, s, 15)),
        P.pitch_osc(scaled_count(10, s, 4)),
        P.turn(180.0, 25.0),
        P.speed(70.0, scaled_s(30, s, 12)),
        P.pitch_osc(scaled_count(10, s, 4)),
        P.level(scaled_s(30, s, 10)),
    )
    return P.Programme(segments=segs, tas=70.0, heading_deg=heading, alt=2500.0)


def prog_mixed(s: float, heading: float = 255.0) -> P.Programme:
    """A shortened calibration flight: reverse legs, speed changes, sideslip steps, pitch and yaw
    oscillations and turns."""
    hold, betw = scaled_s(10, s, 8), scaled_s(8, s, 5)
    segs = (
        *_speed_legs(s),
        P.sideslip(hold_s=hold, between_s=betw),
        P.turn(180.0, 25.0),
        P.level(scaled_s(20, s, 8)),
        P.pitch_osc(scaled_count(10, s, 4)),
        P.level(scaled_s(20, s, 8)),
        P.yaw_osc(scaled_count(10, s, 4)),
        P.turn(-360.0, 25.0),
        P.level(scaled_s(30, s, 10)),
    )
    return P.Programme(segments=segs, tas=70.0, heading_deg=heading, alt=2500.0)


PROGRAMMES = {
    "speeds": prog_speeds,
    "sideslip": prog_sideslip,
    "oscillations": prog_oscillations,
    "turns": prog_turns,
    "attack": prog_attack,
    "mixed": prog_mixed,
}


def atmosphere(turb_sigma: float = 0.15, humid: bool = False, ground_alt: float = 580.0) -> Atmosphere:
    """Turbulence of sigma m/s (L = 300 m; 0.15 m/s: the calm air calibration flights are flown
    in, Mallaun et al. Sect. 4.2.1); ``humid``: a warm, moist boundary layer."""
    if humid:
        return Atmosphere(
            p0=100800.0,
            T0=305.0,
            lapse_rate=-0.0065,
            ground_alt=0.0,
            rh=0.85,
            wind_profile=((0.0, 5.0, 230.0), (3000.0, 10.0, 250.0)),
            turbulence=Turbulence.isotropic(turb_sigma, 300.0),
        )
    return Atmosphere(
        p0=95200.0,
        T0=288.15,
        lapse_rate=-0.0065,
        ground_alt=ground_alt,
        rh=0.5,
        wind_profile=(
            (ground_alt, 3.0, 240.0),
            (ground_alt + 500.0, 6.0, 250.0),
            (ground_alt + 3000.0, 9.0, 265.0),
        ),
        turbulence=Turbulence.isotropic(turb_sigma, 300.0),
    )


# ------------------------------------------------------------------ air conditions
# turbulence (von Karman, isotropic): sigma m/s, integral scale m
TURBULENCE = {"calm": (0.15, 300.0), "moderate": (0.5, 500.0), "strong": (1.0, 800.0)}


# the grid's "drifting" and "w" air, as Atmosphere fields (also the calibration coverage's airs)
DRIFT_AIR = {"wind_drift_per_h": (2.0, -1.5), "wind_slow_sigma": 0.3, "wind_slow_time_s": 400.0}
W_AIR = {"w_mean": 0.15, "w_slow_sigma": 0.1, "w_slow_time_s": 240.0}


@dataclass(frozen=True)
class Air:
    """An air condition of the grid: ``turbulence`` a key of TURBULENCE; ``drift``: the mean
    wind drifts (2.5 m/s per hour plus a random 0.3 m/s change over ~7 min) besides its shear
    with height; ``w``: a slowly varying mean vertical wind (0.15 m/s plus 0.1 m/s random over
    ~4 min; the aircraft does not follow it)."""

    turbulence: str = "calm"
    drift: bool = False
    w: bool = False

    @property
    def name(self) -> str:
        return f"{self.turbulence}/{'drifting' if self.drift else 'steady'}/" f"{'w' if self.w else 'no-w'}"

    def atmosphere(self, base: Atmosphere) -> Atmosphere:
        sig, L = TURBULENCE[self.turbulence]
        kw = {"turbulence": Turbulence.isotropic(sig, L, "von_karman")}
        if self.drift:
            kw.update(DRIFT_AIR)
        if self.w:
            kw.update(W_AIR)
        return dataclasses.replace(base, **kw)


AIR_GRID = tuple(Air(t, d, w) for t in TURBULENCE for d in (False, True) for w in (False, True))


# ------------------------------------------------------------------ cases
@dataclass(frozen=True)
class Case:
    """One concealed effect. ``truth``/``config``: changes from the Caravan truth installation
    for the simulator and for the installation file; ``check``: {param name: (true value,
    tolerance)} of the fitted installation (names as effects.Param.name)."""

    name: str
    effect: str | None  # expected first explanation (None: no explanation expected)
    programme: str
    truth: dict = field(default_factory=dict)
    config: dict = field(default_factory=dict)
    check: dict = field(default_factory=dict)
    turb_sigma: float = 0.15
    humid: bool = False
    extras: Extras = field(default_factory=Extras)
    expect_unexplained: bool | None = None
    second: str | None = None  # a second effect that must also be named


def _tb(**kw):
    return kw


CASES = {
    "static_source_error": Case(
        "static_source_error",
        "static_source_error",
        "speeds",
        config=_tb(static_error_poly=(30.0, 0.083, -4.0e-6, 0.0)),
        check={"static_error_poly[1]": (0.09, 0.002)},
    ),
    "static_pressure_sideslip": Case(
        "static_pressure_sideslip",
        "static_pressure_sideslip",
        "sideslip",
        config=_tb(static_error_beta_poly=(0.0, -10.0, -1.2)),
        check={"static_error_beta_poly[2]": (-1.63, 0.12), "static_error_beta_poly[1]": (-10.0, 1.5)},
    ),
    "static_pressure_attack": Case(
        "static_pressure_attack",
        "static_pressure_attack",
        "attack",
        truth=_tb(static_error_alpha_poly=(0.0, 6.0, 0.0)),
        config=_tb(static_error_alpha_poly=(0.0, 0.0, 0.0)),
        check={"static_error_alpha_poly[1]": (6.0, 1.5)},
    ),
    "upwash": Case(
        "upwash", "upwash", "attack", config=_tb(alpha_gain=0.73), check={"alpha_gain": (0.78, 0.012)}
    ),
    "sidewash": Case(
        "sidewash", "sidewash", "sideslip", config=_tb(beta_gain=1.0), check={"beta_gain": (1.04, 0.012)}
    ),
    # an angle-of-attack offset differs from a slowly varying mean vertical wind (a nuisance
    # of the fit) only through airspeed changes and the bank of turns: 0.3 deg (0.37 m/s of
    # vertical wind at 70 m/s), flown with speed changes and turns both ways; 0.15 deg in
    # turns alone is reported as undetermined against mean_vertical_wind (tests/diagnosis)
    "alpha_offset": Case(
        "alpha_offset",
        "alpha_offset",
        "mixed",
        config=_tb(alpha_offset_deg=2.2),
        check={"alpha_offset_deg": (2.5, 0.05)},
    ),
    "beta_offset": Case(
        "beta_offset",
        "beta_offset",
        "turns",
        config=_tb(beta_offset_deg=0.1),
        check={"beta_offset_deg": (0.3, 0.05)},
    ),
    # the probe's span-wise position measured 1 m short: seen in turns and rolls (and in the
    # probe's height, hence its static pressure, when banked)
    "lever_arm": Case(
        "lever_arm",
        "lever_arm",
        "turns",
        config=_tb(lever_arm=(3.2, -1.5, 0.6)),
        check={"lever_arm[1]": (-2.5, 0.3)},
    ),
    "pressure_delay": Case(
        "pressure_delay",
        "pressure_delay",
        "mixed",
        truth=_tb(pressure_delay_s=0.05),
        config=_tb(pressure_delay_s=0.0),
        check={"pressure_delay_s": (0.05, 0.012)},
    ),
    "heading_offset": Case(
        "heading_offset",
        "heading_offset",
        "turns",
        truth=_tb(heading_offset_deg=0.2),
        config=_tb(heading_offset_deg=0.0),
        check={"heading_offset_deg": (0.2, 0.05)},
    ),
    "stagnation_loss": Case(
        "stagnation_loss",
        "stagnation_loss",
        "sideslip",
        truth=_tb(stagnation_loss=0.6),
        config=_tb(stagnation_loss=0.0),
        check={"stagnation_loss": (0.6, 0.2)},
    ),
    "temperature_recovery": Case(
        "temperature_recovery",
        "temperature_recovery",
        "speeds",
        config=_tb(temperature_recovery=0.93),
        check={"temperature_recovery": (0.97, 0.012)},
    ),
    "humidity": Case(
        "humidity",
        "humidity",
        "speeds",
        config=_tb(moist_air=False),
        check={"moist_air": (1.0, 0.0)},
        humid=True,
    ),
    # two at once, a clean recording, effects outside the list
    "two_effects": Case(
        "two_effects",
        "static_pressure_sideslip",
        "mixed",
        truth=_tb(pressure_delay_s=0.04),
        config=_tb(static_error_beta_poly=(0.0, -10.0, -1.2), pressure_delay_s=0.0),
        check={"static_error_beta_poly[2]": (-1.63, 0.15), "pressure_delay_s": (0.04, 0.01)},
        second="pressure_delay",
    ),
    "clean": Case("clean", None, "mixed", expect_unexplained=False),
    # a static-pressure error in turns varying with sin(roll), which no installation parameter
    # expresses: unexplained, nothing attributed (not the lever arm, whose probe height also
    # moves with the bank but which would move the wind in turns too)
    "static_roll": Case(
        "static_roll",
        None,
        "turns",
        extras=Extras(static_roll_error=StaticRollError(pa=25.0)),
        expect_unexplained=True,
    ),
    "tube_resonance": Case(
        "tube_resonance",
        None,
        "oscillations",
        turb_sigma=1.2,
        extras=Extras(tube_resonance=TubeResonance(freq_hz=17.0, damping=0.1)),
        expect_unexplained=True,
    ),
    "boom_vibration": Case(
        "boom_vibration",
        None,
        "sideslip",
        extras=Extras(boom_vibration=BoomVibration(freq_hz=17.3, alpha_amp_deg=0.1, beta_amp_deg=0.1)),
        expect_unexplained=True,
    ),
}
LISTED = tuple(k for k in CASES if CASES[k].effect is not None and k != "two_effects")


def sim_config(
    case: Case, seed: int, scale: float, heading: float | None = None, air: Air | None = None
) -> SimConfig:
    """The simulated flight of a case; ``air``: an air condition of the grid (its turbulence
    replaces the case's)."""
    prog = (
        PROGRAMMES[case.programme](scale) if heading is None else PROGRAMMES[case.programme](scale, heading)
    )
    truth = TRUTH.replace(**case.truth) if case.truth else TRUTH
    atm = atmosphere(case.turb_sigma, case.humid)
    if air is not None:
        atm = air.atmosphere(atm)
    return SimConfig(
        programme=prog,
        atmosphere=atm,
        installation=truth,
        seed=int(seed),
        extras=case.extras,
        name=f"concealed-{case.name}",
    )


def file_installation(case: Case) -> Installation:
    """The installation file of the case: the truth with the concealed effect left out."""
    truth = TRUTH.replace(**case.truth) if case.truth else TRUTH
    return truth.replace(**case.config) if case.config else truth


def wind_distance(
    streams: dict[str, dict[str, np.ndarray]],
    truth: dict[str, np.ndarray],
    inst: Installation,
    block_s: float = 1.0,
) -> float:
    """RMS (1-s blocks) of |estimated wind - true wind| (m/s, 3-D) for an installation."""
    out = estimator.estimate(streams, inst)
    t = out["t"]
    tt = truth["t"]
    ok = ((out["flags"] & estimator.NAN_BITS) == 0) & (t >= tt[0]) & (t <= tt[-1])
    e = {k: out[k] - np.interp(t, tt, truth[k]) for k in ("u", "v", "w")}
    idx = np.floor((t - t[0]) / block_s).astype(int)
    nb = idx.max() + 1
    cnt = np.bincount(idx[ok], minlength=nb)
    acc = np.zeros(nb)
    for k in e:
        m = np.bincount(idx[ok], weights=e[k][ok], minlength=nb) / np.maximum(cnt, 1)
        acc += m * m
    good = cnt > 0
    return float(np.sqrt(np.mean(acc[good])))


def systematic_distance(
    streams: dict[str, dict[str, np.ndarray]],
    truth: dict[str, np.ndarray],
    inst: Installation,
    true_inst: Installation,
) -> tuple[float, float, float]:
    """Distance of the wind to the truth beyond what the true installation leaves (noise and
    interpolation, the same realisation): sqrt(d(inst)^2 - d(true)^2), m/s."""
    d = wind_distance(streams, truth, inst)
    d0 = wind_distance(streams, truth, true_inst)
    return math.sqrt(max(d * d - d0 * d0, 0.0)), d, d0


@dataclass
class Outcome:
    case: str
    seed: int
    named: list
    first_ok: bool
    params_ok: bool
    second_ok: bool
    unexplained: bool
    closer_pct: float | None
    size_ratio: tuple | None  # (per sample, per 1-s mean)
    fitted: dict
    ambiguous: list = field(default_factory=list)  # explanations flagged ambiguous (tie)
    undetermined: list = field(default_factory=list)  # effects the nuisances explain as well
    # [(param, estimate, sigma, truth, inside +-2 sigma)] of the hidden effect where it was named
    coverage: list = field(default_factory=list)
    ambiguous_alternatives: dict = field(default_factory=dict)  # {flagged effect: [tied effects]}
    evidence: float | None = None  # chi^2 the concealed effect makes at most (see evidence())
    evidence_net: float | None = None  # of it, what the nuisances cannot make (evidence_beside_nuisances)
    # the hidden change at least the report's detectable change (resolution.py) for one of its
    # checked parameters (None: no hidden effect); ``cannot_tell``: the report listed it as blind
    resolved: bool | None = None
    cannot_tell: bool | None = None
    diagnosis: object = None
    sim: object = None


def size_ratio(diag: Diagnosis, inst: Installation, true_inst: Installation) -> tuple[float, float]:
    """How large the concealed effect is against turbulence and noise, on the residual channel
    where it shows most: (ratio per sample, ratio of 1-s means).

    The effect's signature is the residual with the file minus the residual with the true
    installation (over the blocks where it exceeds a quarter of its largest value); turbulence
    and noise are the residual with the true installation there (what the steady-wind and
    hydrostatic constraints leave), per 1-s mean, and per sample (adding the variance of the
    samples within each block)."""
    r1 = diag.residual(inst)
    r0 = diag.residual(true_inst)
    nb = diag.nb
    cols = diag.ev.run(true_inst)
    bl = diag.blocks

    def within(k):
        m = bl.mean(cols[k])
        return np.maximum(np.nan_to_num(bl.mean(cols[k] ** 2) - m * m), 0.0)

    wv = {"wind_up": within("w"), "T_s": within("T_s")}
    wv["wind_along"] = wv["wind_cross"] = 0.5 * (within("u") + within("v"))
    if "p_red" in cols:
        wv["p_s"] = within("p_red")
    best = (0.0, 0.0)
    v = diag.ref.valid
    for i, c in enumerate(diag.channels):
        e = (r1 - r0)[i * nb : (i + 1) * nb]
        n = r0[i * nb : (i + 1) * nb]
        if not np.any(np.abs(e[v]) > 0):
            continue
        act = v & (np.abs(e) >= 0.25 * np.max(np.abs(e[v])))
        size = float(np.sqrt(np.mean(e[act] ** 2)))
        den_b = float(np.sqrt(np.mean(n[act] ** 2)))
        den_s = float(np.sqrt(np.mean(n[act] ** 2 + wv.get(c, np.zeros(nb))[act])))
        if den_b > 0 and size / den_b > best[1]:
            best = (size / max(den_s, 1e-12), size / den_b)
    return best


def whitened_difference(diag: Diagnosis, inst: Installation, true_inst: Installation) -> np.ndarray:
    """The residuals with the file less those with the true installation, whitened by the
    diagnosis' own noise model (rows it does not use: 0)."""
    e = diag.residual(inst) - diag.residual(true_inst)
    ew = diag.noise.whiten(np.nan_to_num(e))
    ew[~diag.noise.rows_valid] = 0.0
    return ew


def evidence(
    diag: Diagnosis, inst: Installation, true_inst: Installation, ew: np.ndarray | None = None
) -> float:
    """The most any fit can gain from the concealed effect: chi^2 of the whitened difference of
    the residuals with the file and with the true installation (the diagnosis' own noise model;
    ``ew``: :func:`whitened_difference`, when the caller has it). An effect whose evidence is
    below the naming threshold cannot be named by any estimator that uses this noise model; it
    measures the flight and the air, not the selection."""
    ew = whitened_difference(diag, inst, true_inst) if ew is None else ew
    return float(np.sum(ew**2))


def evidence_beside_nuisances(
    diag: Diagnosis, inst: Installation, true_inst: Installation, ew: np.ndarray | None = None
) -> float:
    """:func:`evidence` less what the atmosphere's nuisances (the diagnosis' own columns and
    priors) can take of it: the chi^2 the concealed effect makes that no slowly varying mean
    vertical wind, wind drift, shear or GPS altitude error of the prior's size could make. A
    fit that weighs the nuisances (as the diagnosis must, not to take the air for an
    installation effect) can gain at most this from the effect. ``ew`` as for :func:`evidence`."""
    ew = whitened_difference(diag, inst, true_inst) if ew is None else ew
    total = float(np.sum(ew**2))
    idx = list(diag.nuis_idx)
    if not idx:
        return total
    N = diag.noise.whiten(diag.J[:, idx])
    N[~diag.noise.rows_valid] = 0.0
    g = N.T @ ew
    taken = float(g @ np.linalg.solve(N.T @ N + np.diag(diag.prior[idx]), g))
    return max(total - taken, 0.0)


def oracle_detection(evidence_chi2: float, tau: float, dof: int = 1) -> float:
    """The chance that the best test for the hidden effect names it at threshold ``tau``: the
    test the diagnosis makes (the effect's ``dof`` parameters fitted against this noise model,
    named when the chi^2 gain exceeds tau), told which effect is hidden and with nothing else
    fitted beside it. Its gain is noncentral chi^2 (dof degrees of freedom) with noncentrality
    at most the effect's :func:`evidence` (equal where the signature spans the hidden
    difference; nuisances or other candidates fitted beside it only take from it), so this
    bounds the detection rate of any such fit with this noise model at that threshold."""
    from scipy.stats import ncx2

    return float(ncx2.sf(tau, dof, max(evidence_chi2, 0.0)))


def run_case(
    case: Case,
    seed: int,
    scale: float,
    *,
    keep: bool = False,
    heading: float | None = None,
    options: Options | None = None,
    config_path: str | None = None,
    air: Air | None = None,
) -> Outcome:
    """Simulate, diagnose, check. ``config_path``: write the fitted file there and reprocess
    from it (else the fitted Installation is used directly)."""
    from wind_node.analysis.diagnosis.core import diagnose
    from wind_node.analysis.diagnosis.effects import EFFECTS
    from wind_node.analysis.diagnosis.effects import value as pvalue

    cfg = sim_config(case, seed, scale, heading, air)
    res = simulate(cfg)
    inst = file_installation(case)
    d = diagnose(res.streams, inst, options=options)
    named = [ex.effect for ex in d.explanations]
    first_ok = (named[:1] == [case.effect]) if case.effect else (not named)
    fitted_inst = d.inst_fit
    if config_path is not None:
        from wind_node.io.config import load_config, save_config

        save_config(fitted_inst, config_path)
        fitted_inst = load_config(config_path)
    params = {}
    params_ok = True
    for name, (true_v, tol) in case.check.items():
        p = next(pp for e in EFFECTS.values() for pp in e.params if pp.name == name)
        v = pvalue(fitted_inst, p)
        params[name] = v
        if abs(v - true_v) > tol + 1e-12:
            params_ok = False
    second_ok = case.second is None or case.second in named
    closer = None
    ratio = None
    evid = evid_net = None
    if case.effect:
        s0, _, _ = systematic_distance(res.streams, res.truth, inst, res.installation)
        s1, _, _ = systematic_distance(res.streams, res.truth, fitted_inst, res.installation)
        closer = 100.0 * (1.0 - s1 / s0) if s0 > 0 else None
        ratio = size_ratio(d, inst, res.installation)
        ew = whitened_difference(d, inst, res.installation)  # one pair of estimator runs for both
        evid = evidence(d, inst, res.installation, ew)
        evid_net = evidence_beside_nuisances(d, inst, res.installation, ew)
    resolved = cannot = None
    if case.effect in d.col_of:
        from wind_node.analysis.diagnosis.resolution import flight_resolution

        er = flight_resolution(d)[case.effect]
        resolved = False
        for pr in er.params:
            if pr.name in case.check and pr.detectable is not None:
                p = next(pp for pp in EFFECTS[case.effect].params if pp.name == pr.name)
                hidden_change = case.check[pr.name][0] - pvalue(inst, p)
                resolved = resolved or abs(hidden_change) >= pr.detectable
        cannot = not er.resolved
    amb = []
    amb_alts = {}
    for ex in d.explanations:
        tie = [a for a, s in ex.alternatives if s >= ex.score - max(10.0, 0.05 * abs(ex.score))]
        if tie:
            amb.append(ex.effect)
            amb_alts[ex.effect] = tie
    cover = []
    hidden = {case.effect, case.second} - {None}
    for ex in d.explanations:
        if ex.effect not in hidden:
            continue
        for p, sg, iv in zip(ex.params, ex.sigma, ex.intervals):
            if p.name in case.check and p.field != "moist_air":
                est = ex.values_after[p.name]
                tv = case.check[p.name][0]
                in_iv = iv is not None and iv[0] <= tv <= iv[1]
                cover.append((p.name, est, float(sg), tv, abs(est - tv) <= 2.0 * float(sg), in_iv))
    out = Outcome(
        case.name,
        seed,
        named,
        first_ok,
        params_ok,
        second_ok,
        bool(d.unexplained),
        closer,
        ratio,
        params,
        amb,
        [u.effect for u in d.undetermined],
        cover,
        amb_alts,
        evidence=evid,
        evidence_net=evid_net,
        resolved=resolved,
        cannot_tell=cannot,
    )
    if keep:
        out.diagnosis, out.sim = d, res
    return out
