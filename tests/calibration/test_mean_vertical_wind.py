"""A mean vertical wind on the calibration flight: Mallaun's alpha_ref and <w> = 0 assume none, and
the flight cannot tell one from an angle-of-attack offset. Against the simulator's truth: with a
slowly varying mean vertical wind (0.15 m/s, 0.1 m/s over 240 s, as the diagnosis grid's "w" air)
the offset came out 0.21 deg off with a stated sigma of 0.025 deg (z = -8.4, seed 101); its sigma
now carries the prior of such a wind (dlr.widen_for_mean_w) and covers it, and the report says
what the flight assumed. The same for UND's and Aventech's a0 (D&K Eq. 1's offset)."""

import pytest
from conftest import calibrated_from_wrong_start

from wind_node.analysis.calibration.und import to_aventech
from wind_node.analysis.diagnosis.concealed import W_AIR
from wind_node.analysis.sim.scenarios import get_scenario
from wind_node.analysis.sim.simulate import simulate


def _calibrated(methods):
    """The grid's w air flight (seed 101) calibrated from the wrong start by ``methods``."""
    sim = simulate(get_scenario("calibration", seed=101, atmosphere=W_AIR))
    return sim, calibrated_from_wrong_start(sim, run_methods=methods)


@pytest.fixture(scope="module")
def w_outcome():
    return _calibrated(("dlr",))


def test_the_offset_sigma_covers_a_mean_vertical_wind(w_outcome):
    sim, out = w_outcome
    by = {s.name: s for s in out.steps["dlr"]}
    off = by["flow_angle_offsets"]
    err = out.fitted.alpha_offset_deg - sim.installation.alpha_offset_deg
    assert abs(err) > 0.1  # the wind does move it: the case is not trivial
    assert abs(err) <= 2.0 * off.sigma["alpha_offset_deg"], (err, off.sigma)
    # the scatter alone would not have covered it
    assert abs(err) > 2.0 * off.sigma["alpha_offset_deg_noise"], (err, off.sigma)
    gain = by["attack_gain"]
    assert abs(out.fitted.alpha_gain - sim.installation.alpha_gain) <= 2.0 * gain.sigma["alpha_gain"]


def test_the_report_says_what_the_flight_assumed(w_outcome):
    _sim, out = w_outcome
    by = {s.name: s for s in out.steps["dlr"]}
    for name in ("attack_gain", "flow_angle_offsets"):
        assert any("assumes no mean vertical wind" in n for n in by[name].notes), by[name].notes


def test_the_written_file_and_the_terminal_say_it(w_outcome):
    # validity_lines: the fitted file's header and the command's last lines
    _sim, out = w_outcome
    lines = [ln for ln in out.validity_lines() if "assumes no mean vertical wind" in ln]
    assert len(lines) == 1 and "per" not in lines[0] and "0.1 m/s of it is 0.0" in lines[0], lines


@pytest.fixture(scope="module")
def w_forms():
    return _calibrated(("und", "aventech"))


@pytest.mark.parametrize(("method", "step"), [("und", "und_attack"), ("aventech", "aventech")])
def test_und_and_aventech_a0_sigma_covers_a_mean_vertical_wind(w_forms, method, step):
    # D&K's Eq. 1 fits (UND: w of zero mean; Aventech: alpha_ref with w = 0) rest on the same
    # assumption: a0 came out 0.17-0.18 deg off with a stated sigma of 0.019-0.029 deg (z -6, -9)
    sim, out = w_forms
    st = next(s for s in out.steps[method] if s.name == step)
    a0 = st.found["a0"] if "a0" in st.found else st.found["aventech_coefficients"][0]
    err = a0 - to_aventech(sim.installation).aventech_coefficients[0]
    assert abs(err) > 0.1
    assert abs(err) <= 2.0 * st.sigma["a0"], (err, st.sigma)
    assert abs(err) > 2.0 * st.sigma["a0_noise"], (err, st.sigma)
    assert any("assumes no mean vertical wind" in n for n in st.notes), st.notes
