"""The static source error: what a calibration flight can and cannot tell, against the simulator's truth.

Without an absolute pressure reference only the differences of dps between speeds are observable:
the level must stay the installation file's (at a q_c inside the flown range), never one made by
extrapolating the polynomial to q_c = 0. A ground pressure (tower fly-by) or a reference static
pressure series (trailing cone) fixes the level. The start file here is the truth with its level
shifted by +40 Pa (and the sideslip term true, so that nothing else moves the level).
"""

import numpy as np
import pytest
from conftest import tower_reference

from wind_node.analysis.calibration import dlr
from wind_node.analysis.calibration.common import CalibrationError
from wind_node.analysis.calibration.flight import Flight, PressureReference, StaticPressureSeries
from wind_node.physics.static_error import polyval

SHIFT = 40.0  # Pa


def _shifted(truth):
    c = list(truth.static_error_poly)
    c[0] += SHIFT
    return truth.replace(static_error_poly=tuple(c))


def _error(step, truth):
    """fitted - true dps (Pa) at 9 points over the flown range."""
    lo, hi = step.info["valid_q_c_pa"]
    q = np.linspace(lo, hi, 9)
    return polyval(step.found["static_error_poly"], q) - polyval(truth.static_error_poly, q)


def _fit(cal_sim, reference):
    start = _shifted(cal_sim.installation)
    fl = Flight.from_streams(cal_sim.streams, start, reference=reference)
    st = dlr.static_source_error(fl, start)
    st.flight, st.start = fl, start
    return st


def test_level_is_kept_without_reference(cal_sim):
    truth = cal_sim.installation
    st = _fit(cal_sim, None)
    assert st.ok and not st.info["level_determined"]
    err = _error(st, truth)
    # the level is the start file's at the anchor (inside the flown range) ...
    lo, hi = st.info["valid_q_c_pa"]
    qa = st.info["anchor_q_c_pa"]
    assert lo < qa < hi
    assert (
        abs(polyval(st.found["static_error_poly"], qa) - polyval(_shifted(truth).static_error_poly, qa))
        < 1e-6
    )
    # ... and the shape around it is the truth's: the whole curve is off by the start's +40 Pa
    assert np.all(np.abs(err - SHIFT) < 3.0), err
    # said so, with no sigma for the level
    assert any("NOT DETERMINED" in n for n in st.notes)
    assert np.isnan(st.sigma["dps_at_anchor_pa"])
    assert any("valid for q_c" in n for n in st.notes)
    # the reverse-heading ground speeds, a check under a steady-wind assumption, see the +40 Pa
    dlr.reverse_heading_level(st.flight, st.start, st)
    corr, sig, n = st.info["reverse_heading_level_pa"]
    assert n >= 4 and abs(corr + SHIFT) < 2 * sig + 3.0, (corr, sig)
    assert any("check, not applied" in x for x in st.notes)


def test_ground_reference_fixes_the_level(cal_sim):
    truth = cal_sim.installation
    st = _fit(cal_sim, tower_reference(cal_sim))
    assert st.info["level_determined"]
    err = _error(st, truth)
    assert np.all(np.abs(err) < 3.0), err  # the +40 Pa of the start are gone
    # the truth is quadratic (c3 = 0): leave-one-leg-out cross-validation takes degree 2
    assert st.info["degree"] == 2, st.sigma["cross_validation_pa"]
    cv = st.sigma["cross_validation_pa"]
    assert cv[1] > 1.3 * cv[2]  # a straight line is clearly worse: the choice is not a default


def test_trailing_cone_series_fixes_the_level(cal_sim):
    """A reference static pressure 30 m below the probe (a trailing cone), 10 Hz, 3 Pa noise."""
    truth = cal_sim.installation
    T = cal_sim.truth
    k = slice(None, None, 10)
    rng = np.random.default_rng(5)
    dz = -30.0
    # the cone's pressure at its own height (the simulator's atmosphere is hydrostatic, dry air)
    p_cone = T["p_s"][k] * np.exp(9.80665 * -dz / (287.05 * T["T_s"][k])) + rng.normal(0, 3.0, T["t"][k].size)
    ref = StaticPressureSeries(T["t"][k], p_cone, dz)
    st = _fit(cal_sim, ref)
    assert st.info["level_determined"]
    err = _error(st, truth)
    assert np.all(np.abs(err) < 3.0), err
    # the wrong height offset shows: 30 m of height is ~330 Pa
    bad = _fit(cal_sim, StaticPressureSeries(T["t"][k], p_cone, 0.0))
    assert np.all(np.abs(_error(bad, truth)) > 200.0)


def test_series_rejects_impossible_values():
    t = np.arange(10.0)
    p = np.full(10, 90000.0)
    p[3], p[5] = np.nan, -1e30
    s = StaticPressureSeries(t, p)
    assert s.rejected == 2 and s.t.size == 8
    with pytest.raises(CalibrationError, match="fewer than 2 usable"):
        StaticPressureSeries(t, np.full(10, np.inf))
    # gaps are not bridged
    s = StaticPressureSeries([0.0, 0.5, 10.0, 10.5], [90000.0, 90000.0, 91000.0, 91000.0])
    v = s.at_probe(np.array([0.25, 5.0, 10.25]), np.zeros(3), np.full(3, 280.0))
    assert np.isfinite(v[0]) and np.isnan(v[1]) and np.isfinite(v[2])


def test_a_ground_reference_without_a_fly_by_says_so(cal_sim):
    """A ground pressure whose height no level leg comes near: no absolute point, and the note
    says that the fly-by is missing, not that no reference was given (a drifting-wind flight whose
    fly-by legs were not detected as level was told it had no reference)."""
    atm = cal_sim.config.atmosphere
    ref = PressureReference(atm.p0, atm.ground_alt - 5000.0, atm.T0)
    st = _fit(cal_sim, ref)
    assert st.ok and not st.info["level_determined"]
    note = next(n for n in st.notes if "NOT DETERMINED" in n)
    assert "no tower fly-by" in note and "no absolute pressure reference" not in note, note
    assert "no tower fly-by" in st.info["level_missing"]  # the terminal's and the file header's line
