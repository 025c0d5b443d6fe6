"""The diagnosis in air that is less kind than steady: nuisances in the model, not in the findings.

Against the simulator's truth (its air conditions: von Karman turbulence, a drifting mean wind, a
slowly varying mean vertical wind; concealed.AIR_GRID) and against sampling statistics:

- clean flights in drifting, turbulent air with a mean vertical wind: nothing named and
  ``unexplained`` false (the full grid, every condition, is ``tools/concealed_cases.py --grid``);
- a concealed upwash in a slow mean vertical wind: named ``upwash`` (or reported undetermined),
  never ``alpha_offset``;
- a small angle-of-attack offset on a flight that cannot tell it from a mean vertical wind (turns
  at one speed): not named; reported undetermined with ``mean_vertical_wind`` as the alternative
  and the manoeuvre that would decide;
- a static-pressure error varying with sin(roll), which no installation parameter expresses:
  ``unexplained``, nothing attributed (not the lever arm), the residual named by channel,
  manoeuvre and driver;
- the noise model's sigma means what it says on turbulence with a long integral scale: an
  offset fitted to pure von Karman turbulence lies within +-2 sigma of zero as often as a normal
  variable would (95.4 %, within the binomial spread of the draws: neither under- nor overstated);
- non-finite or impossible inputs: one line naming the column, not kPa-sized mismatches.
Flights are short (scale 0.3) to keep the suite fast.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy import stats

from wind_node.analysis.diagnosis.concealed import AIR_GRID, CASES, file_installation, run_case, sim_config
from wind_node.analysis.diagnosis.core import diagnose
from wind_node.analysis.diagnosis.stats import NoiseModel
from wind_node.analysis.sim.atmosphere import Turbulence, TurbulenceField
from wind_node.analysis.sim.simulate import simulate

SCALE = 0.3
AIR = {a.name: a for a in AIR_GRID}


@pytest.mark.parametrize("air", ["calm/steady/w", "moderate/drifting/w", "strong/drifting/no-w"])
def test_clean_flight_in_real_air_names_nothing(air: str) -> None:
    o = run_case(CASES["clean"], 211, SCALE, keep=True, air=AIR[air])
    assert o.named == [], f"{air}: named {o.named}"
    assert o.unexplained is False, o.diagnosis.remaining_strong[:2]
    rep = o.diagnosis.report()
    assert rep["explanations"] == [] and rep["unexplained"] is False
    if AIR[air].w:
        # the atmosphere's part is reported as such: the mean vertical wind nuisance holds it
        assert rep["nuisances"]["mean_vertical_wind"]["rms"] > 0.05


def test_upwash_in_a_slow_mean_vertical_wind_is_upwash_not_alpha_offset() -> None:
    o = run_case(CASES["upwash"], 223, 0.5, keep=True, air=AIR["calm/steady/w"])
    d = o.diagnosis
    assert "alpha_offset" not in o.named, o.named
    assert o.named[:1] == ["upwash"] or "upwash" in o.undetermined, (o.named, o.undetermined)
    if o.named[:1] == ["upwash"]:
        ex = d.explanations[0]
        # the stated interval covers the truth (0.78)
        assert abs(ex.values_after["alpha_gain"] - 0.78) <= 2.0 * ex.sigma[0] + 0.003


def test_a_right_upwash_is_not_refuted_for_the_gusts_it_rescales() -> None:
    """The file's alpha_gain 0.68 for the true 0.78 shrinks the recorded vertical gusts by 13 %;
    the right gain gives them back, which a residual against gust-free air counts as worse. The
    check of a pick's realised gain is made on the simulated flow its signature came from: in
    moderate turbulence this upwash was refuted with a realised gain of -35 (its signature
    promised ~60) and is now named, within its tolerance of the truth."""
    case = dataclasses.replace(
        CASES["upwash"], config={"alpha_gain": 0.68}, check={"alpha_gain": (0.78, 0.04)}
    )
    o = run_case(case, 1, 0.5, air=AIR["moderate/steady/no-w"])
    assert o.named[:1] == ["upwash"] and o.params_ok, (o.named, o.fitted)


def test_alpha_offset_that_the_flight_cannot_separate_is_undetermined_not_named() -> None:
    case = dataclasses.replace(CASES["alpha_offset"], programme="turns", config={"alpha_offset_deg": 2.35})
    o = run_case(case, 227, SCALE, keep=True)
    assert o.named == [], o.named
    rep = o.diagnosis.report()
    und = {u["effect"]: u for u in rep["undetermined"]}
    assert "alpha_offset" in und, rep["undetermined"]
    u = und["alpha_offset"]
    assert u["confidence"] == "ambiguous"
    alts = [a["effect"] for a in u["alternatives"]]
    assert alts[0] == "mean_vertical_wind"
    assert "speed changes" in u["separated_by"]
    ident = rep["identifiability"]["alpha_offset"]
    assert any(a["effect"] == "mean_vertical_wind" and a["correlation"] > 0.7 for a in ident)
    assert rep["installation_changes"] == {}  # nothing applied to the written file


def test_static_pressure_in_turns_with_sin_roll_is_unexplained_not_a_lever_arm() -> None:
    o = run_case(CASES["static_roll"], 229, SCALE, keep=True)
    d = o.diagnosis
    assert o.named == [], o.named
    assert o.unexplained is True
    left = [m for m in d.remaining_strong if m["channel"] == "p_s"]
    assert left, d.remaining_strong
    assert any(m["manoeuvre"].startswith("turn") and "sin(roll)" in m["drivers"] for m in left), left
    lever = next(c for c in d.rounds[0] if c.effect == "lever_arm")
    assert not lever.admissible


def test_a_lever_arm_pair_fitted_to_sin_roll_is_refuted_on_the_recorded_flow() -> None:
    """Full size, seed 1045 of tools/concealed_cases.py: the linear fit offers lever_arm with the
    sideslip static error (a chi^2 gain of 701 on the signatures); re-estimated, the recorded
    flow realises -137 of it, so nothing is named. Judged on the simulated flow alone the pair
    held and was named (this session's first try of the gust-rescaling fix)."""
    o = run_case(CASES["static_roll"], 1045, 1.0)
    assert o.named == [] and o.unexplained is True, o.named


def test_stated_sigma_of_a_fit_to_von_karman_turbulence_covers_zero() -> None:
    """A constant and a 7-s oscillation fitted to pure turbulence (L = 800 m at 70 m/s, 1-s
    blocks): the stated +-2 sigma must contain the true 0 in 95.4 % of 200 realisations, to
    within the binomial spread (two-sided: an overstated sigma covers too often)."""
    turb = Turbulence.isotropic(1.0, 800.0, "von_karman")
    nb = 1200
    t = np.arange(nb, dtype=float)
    X = np.stack([np.ones(nb), np.sin(2 * math.pi * t / 7.0)], axis=1)
    inside = np.zeros(2)
    n = 200
    for k in range(n):
        f = TurbulenceField(turb, 0.0, 70.0 * (nb + 2), 7.0, np.random.default_rng(100 + k))
        x = f.values[2, : 10 * nb].reshape(nb, 10).mean(1)  # 1-s means
        nm = NoiseModel(1, nb, np.ones(nb, bool)).fit(x)
        Xw, yw = nm.whiten(X), nm.whiten(x)
        G = Xw.T @ Xw
        beta = np.linalg.solve(G, Xw.T @ yw)
        se = np.sqrt(np.diag(np.linalg.inv(G)))
        inside += np.abs(beta) <= 2.0 * se
    # the counts a true 95.4 % gives but with probability 1 % (each side 0.5 %): 183..198 of 200
    p = 2.0 * stats.norm.cdf(2.0) - 1.0
    lo, hi = stats.binom.ppf(0.005, n, p), stats.binom.isf(0.005, n, p)
    assert np.all((lo <= inside) & (inside <= hi)), (inside / n, lo / n, hi / n)


def test_non_finite_inputs_are_refused_in_one_line() -> None:
    res = simulate(sim_config(CASES["clean"], 5, 0.1))
    st = {k: dict(v) for k, v in res.streams.items()}
    p = st["probe"]["p_si"].copy()
    p[100:110] = np.inf
    st["probe"]["p_si"] = p
    with pytest.raises(ValueError) as e:
        diagnose(st, file_installation(CASES["clean"]), name="rec.mcap")
    msg = str(e.value)
    assert "\n" not in msg and "rec.mcap" in msg and "probe.p_si" in msg and "10" in msg
    st["probe"]["p_si"] = np.where(np.arange(p.size) % 3 == 0, 1e30, res.streams["probe"]["p_si"])
    with pytest.raises(ValueError, match="impossible"):
        diagnose(st, file_installation(CASES["clean"]))
