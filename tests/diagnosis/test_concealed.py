"""Proof on concealed data: every effect of the contract's list hidden in a simulated recording.

Each case (wind_node.analysis.diagnosis.concealed.CASES) simulates a flight with the Caravan-like truth
installation (lever arm, upwash, sidewash, offsets, static source error, asymmetric sideslip
error, recovery factor all non-zero) and hands the diagnosis an installation file that equals
the truth except for one effect, sized comparably to the turbulence and noise and visible only
in some manoeuvres; programmes and seeds differ between cases. Asserted, against the simulator's
truth (independent of the estimator):

- the concealed effect is named first;
- its parameter is recovered within the stated tolerance (CASES[..].check);
- reprocessing with the *written* installation file brings the wind at least 50 % closer to the
  true wind. Distance = RMS of |estimated - true wind| over 1-s means, beyond the floor that the
  true installation itself leaves on the same readings (noise and interpolation):
  sqrt(d(file)^2 - d(true file)^2).

Plus: two effects at once are both found; a clean recording yields no explanation and
``unexplained`` false; effects outside the list (tube resonance, boom vibration) yield
``unexplained`` true and no explanation. Flights are shortened (scale 0.5: 4-11 minutes).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from wind_node.analysis.diagnosis.concealed import CASES, LISTED, run_case

SCALE = 0.5
SEED = {name: 101 + 7 * i for i, name in enumerate(CASES)}


@pytest.mark.parametrize("name", LISTED)
def test_concealed_effect_named_first_recovered_and_wind_closer(name: str, tmp_path: Path) -> None:
    case = CASES[name]
    o = run_case(case, SEED[name], SCALE, config_path=str(tmp_path / "fitted.yaml"))
    assert o.named[:1] == [case.effect], f"{name}: named {o.named}"
    for p, (true_v, tol) in case.check.items():
        assert abs(o.fitted[p] - true_v) <= tol, f"{name}: {p} = {o.fitted[p]:.4g}, truth {true_v} +- {tol}"
    assert o.closer_pct is not None and o.closer_pct >= 50.0, f"{name}: only {o.closer_pct:.0f} % closer"


def test_two_effects_at_once_are_both_found(tmp_path: Path) -> None:
    case = CASES["two_effects"]
    o = run_case(case, SEED["two_effects"], SCALE, config_path=str(tmp_path / "fitted.yaml"))
    assert set(o.named[:2]) == {"static_pressure_sideslip", "pressure_delay"}, o.named
    assert o.params_ok, o.fitted
    assert o.closer_pct >= 50.0


def test_clean_recording_yields_no_explanation() -> None:
    o = run_case(CASES["clean"], SEED["clean"], SCALE, keep=True)
    assert o.named == []
    assert o.unexplained is False
    assert o.diagnosis.mismatches == []


@pytest.mark.parametrize("name", ["tube_resonance", "boom_vibration"])
def test_effect_outside_the_list_is_unexplained_not_attributed(name: str) -> None:
    o = run_case(CASES[name], SEED[name], SCALE, keep=True)
    assert o.named == [], f"{name} attributed to {o.named}"
    assert o.unexplained is True
    lines = o.diagnosis.lines
    assert lines and all(15.0 <= ln["freq_hz"] <= 19.5 for ln in lines), lines


def test_an_effect_the_manoeuvres_cannot_reveal_is_not_named() -> None:
    """A stagnation loss acts only off axis: in a flight without sideslip (speed changes,
    reverse legs, a turn) it cannot be identified, so it must not be named (nor anything else)."""
    import dataclasses

    case = dataclasses.replace(CASES["stagnation_loss"], programme="speeds")
    o = run_case(case, 77, SCALE, keep=True)
    assert o.named == []
    stag = next(c for c in o.diagnosis.rounds[0] if c.effect == "stagnation_loss")
    assert "not identifiable" in stag.reason


def test_gaps_and_missing_streams_do_not_stop_the_diagnosis() -> None:
    import numpy as np

    from wind_node.analysis.diagnosis.concealed import file_installation, sim_config
    from wind_node.analysis.diagnosis.core import diagnose
    from wind_node.analysis.sim.simulate import simulate

    case = CASES["static_pressure_sideslip"]
    res = simulate(sim_config(case, 3, SCALE))
    st = {k: dict(v) for k, v in res.streams.items()}
    t = st["probe"]["t"]
    gap = (t > t[0] + 100) & (t < t[0] + 130)
    for k in ("p_si", "q_ci", "dp_alpha", "dp_beta"):
        st["probe"][k] = np.where(gap, np.nan, st["probe"][k])
    ta = st["attitude"]["t"]
    keep = ~((ta > t[0] + 200) & (ta < t[0] + 215))
    st["attitude"] = {k: v[keep] for k, v in st["attitude"].items()}
    del st["fix"], st["humidity"]  # no altitude: no static pressure reference
    d = diagnose(st, file_installation(case))
    assert "p_s" not in d.channels
    assert [e.effect for e in d.explanations][:1] == ["static_pressure_sideslip"]
    assert abs(d.inst_fit.static_error_beta_poly[2] + 1.63) < 0.2
