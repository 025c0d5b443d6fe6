"""Harmonic-oscillation checks: pass when calibrated, fail naming the component when a gain or
the pressure delay is wrong (simulated pitch and yaw oscillations, Mallaun Sect. 5)."""

import pytest

from wind_node.analysis.calibration import checks
from wind_node.analysis.calibration.flight import Flight
from wind_node.analysis.sim.scenarios import get_scenario
from wind_node.analysis.sim.simulate import simulate


@pytest.fixture(scope="module")
def osc():
    r = simulate(get_scenario("oscillations", seed=3, duration_scale=1.0))
    return r, Flight.from_streams(r.streams, r.installation)


def _osc(fl, inst):
    res = checks.oscillation_checks(fl, inst)
    kinds = {c.name for c in res}
    assert kinds == {"pitch_oscillation", "yaw_oscillation"}, kinds
    return res


def test_pass_when_well_calibrated(osc):
    r, fl = osc
    res = _osc(fl, r.installation)
    assert all(c.passed for c in res), [c.detail for c in res]


def test_wrong_sidewash_gain_fails_in_cross_wind(osc):
    r, fl = osc
    res = _osc(fl, r.installation.replace(beta_gain=r.installation.beta_gain * 1.2))
    yaw = [c for c in res if c.name == "yaw_oscillation"]
    assert yaw and all(not c.passed for c in yaw)
    assert all("cross-wind v_f" in c.detail and "gain" in c.detail for c in yaw)
    assert all(c.passed for c in res if c.name == "pitch_oscillation")


def test_wrong_upwash_gain_fails_in_vertical_wind(osc):
    r, fl = osc
    res = _osc(fl, r.installation.replace(alpha_gain=r.installation.alpha_gain * 1.3))
    pitch = [c for c in res if c.name == "pitch_oscillation"]
    assert pitch and all(not c.passed for c in pitch)
    assert all("vertical wind w" in c.detail for c in pitch)


def test_wrong_delay_fails_as_a_delay(osc):
    r, fl = osc
    res = _osc(fl, r.installation.replace(pressure_delay_s=0.3))
    failed = [c for c in res if not c.passed]
    assert failed
    assert any("vertical wind w" in c.detail and "delay" in c.detail for c in failed)


def test_reverse_heading_and_correlations(cal_outcome):
    after = {c.name: c for c in cal_outcome.checks_after}
    rh = [c for c in cal_outcome.checks_after if c.name == "reverse_heading"]
    assert len(rh) >= 3 and all(c.passed for c in rh)
    rh0 = [c for c in cal_outcome.checks_before if c.name == "reverse_heading"]
    assert any(not c.passed for c in rh0)  # the wrong installation shows in reverse headings
    for name in ("correlation w-pitch", "correlation u-beta", "correlation v-beta"):
        assert name in after and after[name].passed


def test_leg_statistics_tables(cal_outcome):
    legs = cal_outcome.legs_after
    assert legs["legs"] and {"level", "porpoise", "sideslip"} <= set(legs["summary"])
    lev = legs["summary"]["level"]["w"]
    assert abs(lev["mean_of_means"]) < 0.1 and 0.0 < lev["mean_std"] < 0.5
    row = legs["legs"][0]["w"]
    assert row["p5"] <= row["p25"] <= row["median"] <= row["p75"] <= row["p95"]


def test_spectra_slope_in_turbulence():
    r = simulate(get_scenario("turbulence", seed=1, duration_scale=0.5))
    fl = Flight.from_streams(r.streams, r.installation)
    spec, res = checks.spectra(fl, r.installation)
    by = {c.name: c for c in res}
    # strong von Karman turbulence: the inertial range shows in every component
    for k in ("spectrum v_f", "spectrum w"):
        assert by[k].passed, by[k].detail
    assert -2.1 < spec["v_f_slope"] < -1.3
