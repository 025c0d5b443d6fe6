"""What a calibration flight cannot determine is said, not fitted with a small sigma (an audit of
``windcomp calibrate`` on simulated flights against their truth, 2026-12-22):

- the sideslip steps' reference wind is computed with the sidewash offset being fitted: the step
  handed back the start value (1.5 deg from the truth, sigma 0.1); only the eta_b step (turns)
  determines it, and without turns it is kept and named as kept;
- a pressure reference that the reverse-heading pairs contradict (a tower 300 Pa off: the level
  279 Pa off at a sigma of 1.2 Pa) is named in a warning;
- two straight legs give no scatter: the offset's sigma is unknown, not the gain's part alone;
- a method run beside the chosen one that fails on a flight (the tower flight's Aventech fit) is
  refused with its reason and does not take the chosen method's result with it; a sensor dropout
  or an INS gap does not stop the calibration.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from conftest import tower_reference, wrong_installation

from wind_node.analysis.calibration.flight import PressureReference
from wind_node.analysis.calibration.pipeline import calibrate_streams
from wind_node.analysis.sim.scenarios import get_scenario
from wind_node.analysis.sim.simulate import simulate


def _step(outcome, name, method="dlr"):
    return next(s for s in outcome.steps[method] if s.name == name)


@pytest.fixture(scope="module")
def sideslip_sim():
    return simulate(get_scenario("sideslip", seed=5))


@pytest.mark.parametrize("start", [-1.2, 1.5])
def test_sideslip_steps_do_not_determine_the_sidewash_offset(sideslip_sim, start):
    truth = sideslip_sim.installation
    inst = dataclasses.replace(wrong_installation(truth), beta_offset_deg=start)
    out = calibrate_streams(
        sideslip_sim.streams, inst, run_methods=("dlr",), do_checks=False, do_uncertainty=False
    )
    r4 = _step(out, "sideslip_gain")
    assert r4.ok and "beta_offset_deg" not in r4.found and "beta_offset_deg" not in r4.sigma
    assert abs(r4.found["beta_gain"] - truth.beta_gain) < 3 * r4.sigma["beta_gain"]  # the gain is its own
    r5 = _step(out, "flow_angle_offsets")
    assert "beta_offset_deg" not in r5.found  # this flight has no turns to both sides
    assert out.fitted.beta_offset_deg == start  # kept, and said so:
    kept = [line for line in out.validity_lines() if line.startswith("kept from the start file")]
    assert len(kept) == 1 and "beta_offset_deg" in kept[0]
    assert any("pressure_delay_s" in line for line in out.validity_lines())


def test_a_pressure_reference_that_the_pairs_contradict_is_named(cal_sim, cal_outcome):
    st = _step(cal_outcome, "static_source_error")
    assert "reference_conflict_pa" not in st.info  # the right tower: no warning
    corr, sig, _ = st.info["reverse_heading_check_pa"]
    assert abs(corr) < 50.0 + 3 * sig
    atm = cal_sim.config.atmosphere
    wrong = PressureReference(atm.p0 + 300.0, atm.ground_alt, atm.T0)
    out = calibrate_streams(
        cal_sim.streams,
        wrong_installation(cal_sim.installation),
        reference=wrong,
        run_methods=("dlr",),
        do_checks=False,
        do_uncertainty=False,
    )
    st = _step(out, "static_source_error")
    corr, sig, n = st.info["reference_conflict_pa"]
    assert corr > 200 and n >= 2  # the pairs see the level ~280 Pa too high
    assert any(line.startswith("WARNING") and "reverse-heading" in line for line in out.validity_lines())


def test_two_straight_legs_leave_the_offsets_sigma_unknown(cal_sim, cal_outcome):
    legs = [iv for iv in cal_outcome.flight.intervals if iv.label == "straight_level"]
    straight = ("straight_level", "tower_flyby", "speed_change")  # what eps_b takes as legs
    others = [iv for iv in cal_outcome.flight.intervals if iv.label not in straight]
    out = calibrate_streams(
        cal_sim.streams,
        wrong_installation(cal_sim.installation),
        intervals=[legs[1], legs[4], *others],
        reference=tower_reference(cal_sim),
        run_methods=("dlr",),
        do_checks=False,
        do_uncertainty=False,
    )
    r5 = _step(out, "flow_angle_offsets")
    assert r5.ok and math.isnan(r5.sigma["alpha_offset_deg"])
    assert any("sigma of eps_b not determined" in n for n in r5.notes)


def test_a_method_beside_the_chosen_one_that_fails_is_refused(tmp_path):
    sim = simulate(get_scenario("tower", seed=5))
    out = calibrate_streams(
        sim.streams,
        wrong_installation(sim.installation),
        reference=tower_reference(sim),
        run_methods=("dlr", "aventech"),
        do_checks=False,
        do_uncertainty=False,
    )
    assert _step(out, "static_source_error").ok  # the chosen method's result stands
    av = out.steps["aventech"]
    assert not av[0].ok and av[0].reason


@pytest.fixture(scope="module")
def audit_sim():
    return simulate(get_scenario("calibration", seed=5))


@pytest.mark.parametrize("gap", ["probe", "ins"])
def test_a_dropout_does_not_stop_the_calibration(audit_sim, gap):
    cal_sim = audit_sim  # the audit's flight: a leg and the turns inside the 900-1500 s cut
    streams = {k: {c: np.array(v, copy=True) for c, v in s.items()} for k, s in cal_sim.streams.items()}
    s = streams["probe" if gap == "probe" else "attitude"]
    cut = (s["t"] - s["t"][0] > 900.0) & (s["t"] - s["t"][0] < 1500.0)
    if gap == "probe":
        for c in ("p_si", "q_ci", "dp_alpha", "dp_beta"):
            s[c][cut] = np.nan
    else:
        for name in ("attitude", "velocity"):
            st = streams[name]
            keep = ~((st["t"] - s["t"][0] > 900.0) & (st["t"] - s["t"][0] < 1500.0))
            streams[name] = {c: v[keep] for c, v in st.items()}
    out = calibrate_streams(
        streams, wrong_installation(cal_sim.installation), reference=tower_reference(cal_sim)
    )
    truth = cal_sim.installation
    r2 = _step(out, "attack_gain")
    assert r2.ok and abs(r2.found["alpha_gain"] - truth.alpha_gain) < 4 * r2.sigma["alpha_gain"]


def test_a_straight_interval_with_turns_in_it_is_refused(cal_sim, cal_outcome):
    """``--intervals`` is the user's word for what was flown, but a "straight_level" over turns
    made eps_b of the turns' w (z 3.7, accepted): refused, one line."""
    from wind_node.analysis.calibration.common import CalibrationError, Interval

    t = cal_outcome.flight.t
    whole = Interval("straight_level", float(t[0]), float(t[-1]))
    with pytest.raises(CalibrationError, match="is not straight flight") as err:
        calibrate_streams(
            cal_sim.streams,
            wrong_installation(cal_sim.installation),
            intervals=[whole],
            reference=tower_reference(cal_sim),
            run_methods=("dlr",),
            do_checks=False,
            do_uncertainty=False,
        )
    assert "\n" not in str(err.value)
    # the detected legs themselves pass (cal_outcome was calibrated from them)
    legs = [iv for iv in cal_outcome.flight.intervals if iv.label == "straight_level"]
    assert legs
