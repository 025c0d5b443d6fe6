"""DLR calibration steps on a simulated calibration flight (turbulence + Table-3 noise), started
from a deliberately wrong installation; truth = the simulator's installation."""

import numpy as np
import pytest
from conftest import tower_reference, wrong_installation

from wind_node.analysis.calibration import dlr
from wind_node.analysis.calibration.flight import Flight
from wind_node.analysis.sim.scenarios import get_scenario
from wind_node.analysis.sim.simulate import simulate
from wind_node.physics.static_error import polyval


def test_offsets_eps_eta(cal_outcome, cal_sim):
    f, t = cal_outcome.fitted, cal_sim.installation
    assert abs(f.alpha_offset_deg - t.alpha_offset_deg) < 0.05
    assert abs(f.beta_offset_deg - t.beta_offset_deg) < 0.1
    # the start was off by more than the tolerance: the steps did the work
    s = cal_outcome.initial
    assert (
        abs(s.alpha_offset_deg - t.alpha_offset_deg) > 1.0
        and abs(s.beta_offset_deg - t.beta_offset_deg) > 1.0
    )


def test_upwash_and_sidewash_gains(cal_outcome, cal_sim):
    f, t = cal_outcome.fitted, cal_sim.installation
    assert abs(f.alpha_gain / t.alpha_gain - 1) < 0.01
    assert abs(f.beta_gain / t.beta_gain - 1) < 0.01


def test_static_source_error_over_speed_range(cal_outcome, cal_sim):
    f, t = cal_outcome.fitted, cal_sim.installation
    step = next(s for s in cal_outcome.steps["dlr"] if s.name == "static_source_error")
    q = step.points["q_c"]
    assert q.max() - q.min() > 2000.0  # 55..85 m/s flown
    qq = np.linspace(q.min(), q.max(), 50)
    # b0 and c0 both act at level flight; compare the level-flight error (beta_i = 0)
    err = (
        polyval(f.static_error_poly, qq)
        + polyval(f.static_error_beta_poly, 0.0)
        - polyval(t.static_error_poly, qq)
        - polyval(t.static_error_beta_poly, 0.0)
    )
    assert np.max(np.abs(err)) < 10.0
    assert step.notes and "absolute" in step.notes[0]


def test_sideslip_pressure_term_at_7_deg(cal_outcome, cal_sim):
    f, t = cal_outcome.fitted, cal_sim.installation
    for b in (-7.0, 7.0):
        fit = polyval(f.static_error_beta_poly, b) - polyval(f.static_error_beta_poly, 0.0)
        tru = polyval(t.static_error_beta_poly, b) - polyval(t.static_error_beta_poly, 0.0)
        assert abs(fit - tru) < 15.0, (b, fit, tru)
    # the truth has a real effect there (about -150 Pa at +7 deg): the test can fail
    assert abs(polyval(t.static_error_beta_poly, 7.0)) > 100.0


def test_every_step_reports_what_it_used(cal_outcome):
    for s in cal_outcome.steps["dlr"]:
        if s.name == "static_pressure_attack":
            continue  # may be "not significant"
        assert s.ok, s.reason
        assert s.n_points > 0 and s.intervals and s.found and s.sigma
        for k, _v in s.found.items():
            assert k in s.sigma


def test_sigmas_are_honest(cal_outcome, cal_sim):
    """The reported sigma covers the actual error (within 4 sigma) for gains and offsets."""
    t = cal_sim.installation
    by = {s.name: s for s in cal_outcome.steps["dlr"]}
    g = by["attack_gain"]
    assert abs(g.found["alpha_gain"] - t.alpha_gain) < 4 * g.sigma["alpha_gain"] + 1e-4
    o = by["flow_angle_offsets"]
    assert abs(o.found["alpha_offset_deg"] - t.alpha_offset_deg) < 4 * o.sigma["alpha_offset_deg"] + 0.01


@pytest.fixture(scope="module")
def level_only():
    return simulate(get_scenario("level", seed=4, duration_scale=0.3))


def test_refuses_without_manoeuvres(level_only):
    inst = wrong_installation(level_only.installation)
    fl = Flight.from_streams(level_only.streams, inst)
    fit, steps = dlr.calibrate(fl, inst)
    by = {s.name: s for s in steps}
    assert not by["attack_gain"].ok and "speed" in by["attack_gain"].reason
    assert not by["sideslip_gain"].ok and "sideslip" in by["sideslip_gain"].reason
    assert not by["static_pressure_sideslip"].ok
    assert not by["static_source_error"].ok and by["static_source_error"].reason
    # refused steps leave their parameters alone
    assert fit.alpha_gain == inst.alpha_gain and fit.beta_gain == inst.beta_gain
    assert fit.static_error_poly == inst.static_error_poly
    off = by["flow_angle_offsets"]
    assert off.ok and "beta_offset_deg" not in off.found and "no turns" in off.notes[0]


def test_static_refusal_at_one_speed_names_the_speeds(level_only):
    """A flight at one speed cannot give dps(q_c)'s shape, with or without a reference: the
    refusal says it needs test points at >= 2 speeds, not that a reference would do (a strong-
    turbulence flight with 46 tower points at one speed was told to get a reference)."""
    inst = wrong_installation(level_only.installation)
    for ref in (None, tower_reference(level_only)):
        st = dlr.static_source_error(Flight.from_streams(level_only.streams, inst, reference=ref), inst)
        assert not st.ok
        assert "1 speed level" in st.reason and ">= 2 speeds" in st.reason, st.reason
        assert "reference" not in st.reason, st.reason


def test_too_little_straight_flight_is_refused_not_a_crash(level_only):
    """Under 30 s of straight flight the <w> = 0 offset step refuses (it used to return a bare
    result that the calibration's unpacking turned into a TypeError)."""
    t0 = level_only.streams["probe"]["t"][0]
    short = {
        name: {
            k: (np.asarray(v)[np.asarray(s["t"]) < t0 + 20.0] if np.ndim(v) and len(v) == len(s["t"]) else v)
            for k, v in s.items()
        }
        for name, s in level_only.streams.items()
    }
    inst = wrong_installation(level_only.installation)
    fl = Flight.from_streams(short, inst)
    fit, steps = dlr.calibrate(fl, inst)
    off = {s.name: s for s in steps}["flow_angle_offsets"]
    assert not off.ok and "30 s" in off.reason
    assert fit.alpha_offset_deg == inst.alpha_offset_deg  # a refused step leaves its parameter


def test_gain_steps_report_the_same_fields(cal_outcome):
    # attack_gain and sideslip_gain record their gain/offset fit by one rule (dlr._gain_offset_found)
    by = {s.name: s for s in cal_outcome.steps["dlr"]}
    for step, angle, extra in (
        (
            "attack_gain",
            "alpha",
            [f"alpha_{k}_{part}" for k in ("gain", "offset_deg") for part in ("noise", "mean_w")]
            + ["cross_validation_deg"],
        ),
        ("sideslip_gain", "beta", []),
    ):
        s = by[step]
        assert s.ok and s.applied
        # the sideslip steps' reference wind is computed with the offset: only the gain is theirs
        offset = [f"{angle}_offset_deg"] if angle == "alpha" else []
        assert list(s.found) == [f"{angle}_gain", *offset]
        assert list(s.sigma) == [f"{angle}_gain", *offset, "point_residual_deg", "dof", *extra]
        assert all(v > 0 for v in s.sigma.values())
