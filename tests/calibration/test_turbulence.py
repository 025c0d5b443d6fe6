"""DLR, UND and Aventech calibrations in moderate and strong turbulence, each applied to an
independent flight in the same air: the truth is the simulator's wind.

Air as the diagnosis grid's (wind_node.analysis.diagnosis.concealed.TURBULENCE, von Karman, isotropic):
moderate sigma 0.5 m/s, L 500 m; strong sigma 1.0 m/s, L 800 m. The calibration flight is the
``calibration`` programme (40 min), from the deliberately wrong start, tower reference. Every
method is held to the same thresholds, per air: the calm air's (1-s rms < 0.15 m/s horizontal,
< 0.1 m/s vertical, test_wind_after.py) are not reached by the DLR steps themselves on every
flight in moderate air, nor on most in strong air, so the thresholds are per air (THRESHOLDS),
and UND and Aventech must also be within a third of the DLR's own error on the same flight.
"""

import pytest
from conftest import calibrated_from_wrong_start, tower_reference, wrong_installation
from test_wind_after import _rms_1hz

from wind_node.analysis.sim.scenarios import get_scenario
from wind_node.analysis.sim.simulate import simulate
from wind_node.physics import estimator

AIR = {"moderate": (0.5, 500.0, 41), "strong": (1.0, 800.0, 42)}


def _air(sigma, L):
    return {
        "atmosphere": {"turbulence": {"sigma": (sigma,) * 3, "length_scale": (L,) * 3, "model": "von_karman"}}
    }


@pytest.fixture(scope="module", params=sorted(AIR))
def turbulent(request):
    sigma, L, seed = AIR[request.param]
    cal = simulate(get_scenario("calibration", seed=seed, **_air(sigma, L)))
    val = simulate(get_scenario("calibration", seed=10_000 + seed, duration_scale=0.3, **_air(sigma, L)))
    out = calibrated_from_wrong_start(cal)
    err = {m: _rms_1hz(estimator.estimate(val.streams, out.fitted_by[m]), val.truth) for m in out.fitted_by}
    err["truth"] = _rms_1hz(estimator.estimate(val.streams, cal.installation), val.truth)
    err["start"] = _rms_1hz(estimator.estimate(val.streams, out.initial), val.truth)
    return request.param, err


# 1-s wind error rms (horizontal, vertical) m/s every method is held to, per air. Moderate: what
# the DLR steps reached on every calibration flight tried (0.05-0.19 / 0.04-0.08 over 7 flights:
# not the calm air's 0.15 on all). Strong: no fixed bound holds for any method (DLR 0.09-0.94
# horizontal over 5 flights, the sideslip offset from the turns +-0.5 deg there, and its sigma
# says so); on this flight a sanity bound, the test being the comparison with the DLR steps.
THRESHOLDS = {"moderate": (0.25, 0.12), "strong": (0.35, 0.4)}


def test_every_method_meets_the_same_thresholds(turbulent):
    air, err = turbulent
    assert err["start"][0] > 0.5 and err["start"][1] > 0.5  # the wrong start is clearly worse
    hmax, wmax = THRESHOLDS[air]
    dh, dw = err["dlr"]
    for m in ("dlr", "und", "aventech"):
        h, w = err[m]
        assert h < hmax and w < wmax, (air, m, err)
        # and as good as the DLR steps within a third (or the calm air's thresholds)
        assert h < max(1.33 * dh, 0.15) and w < max(1.33 * dw, 0.1), (air, m, err)


def test_static_curve_from_a_strong_air_flight_whose_points_fill_the_range():
    """Strong air, seed 316: the speed changes' test points fill every gap between the level legs'
    speeds, and the static step, counting levels over all points, saw one level and refused (the
    file kept the start's zero static error: 3.3 m/s of validation wind). Counted on the level
    legs, it fits the curve: within 2 sigma of the truth over the flown range."""
    import numpy as np

    from wind_node.analysis.calibration import dlr
    from wind_node.analysis.calibration.flight import Flight
    from wind_node.physics.static_error import polyval

    sigma, L, _ = AIR["strong"]
    sim = simulate(get_scenario("calibration", seed=316, **_air(sigma, L)))
    start = wrong_installation(sim.installation)
    fl = Flight.from_streams(sim.streams, start, reference=tower_reference(sim))
    st = dlr.static_source_error(fl, start)
    assert st.ok, st.reason
    lo, hi = st.info["valid_q_c_pa"]
    assert hi - lo > 2000.0
    q = np.linspace(lo, hi, 9)
    err = polyval(st.found["static_error_poly"], q) - polyval(sim.installation.static_error_poly, q)
    assert np.all(np.abs(err) < 2 * st.sigma["curve_max_pa"] + 1.0), err


def test_speed_levels_are_counted_on_the_level_legs():
    """Two level legs (2000 and 3000 Pa) with a speed change's points every 50 Pa between them:
    two levels (a count over every point chains them into one); a speed change alone, one."""
    from wind_node.analysis.calibration import dlr
    from wind_node.analysis.calibration.common import Interval

    leg = Interval("straight_level", 0.0, 30.0)
    change = Interval("speed_change", 30.0, 40.0)
    rows = [(q, 0.0, 0, False, leg) for q in (1990.0, 2000.0, 2010.0, 2990.0, 3000.0, 3010.0)]
    rows += [(q, 0.0, 0, False, change) for q in range(2050, 3000, 50)]
    assert dlr._distinct_levels([r[0] for r in rows], 100.0) == 1  # the chaining
    assert dlr._speed_levels(rows, 100.0) == 2
    assert dlr._speed_levels([r for r in rows if r[4] is change], 100.0) == 1


def test_fly_bys_found_in_a_drifting_wind():
    """The diagnosis grid's drifting air, seed 507: the crosswind near the ground held beta_i
    ~2 deg off the flight's baseline on the fly-by legs, which the detection took for sideslip
    steps: no fly-by, the static level undetermined, 3 m/s of validation wind from the wrong
    start. Legs at fly-by height are fly-bys whatever their sideslip: the level is found, within
    2 sigma of the truth."""
    from wind_node.analysis.calibration import dlr
    from wind_node.analysis.calibration.flight import Flight
    from wind_node.analysis.diagnosis.concealed import DRIFT_AIR
    from wind_node.physics.static_error import polyval

    sim = simulate(get_scenario("calibration", seed=507, atmosphere=DRIFT_AIR))
    start = wrong_installation(sim.installation)
    fl = Flight.from_streams(sim.streams, start, reference=tower_reference(sim))
    assert len(fl.of("tower_flyby")) >= 2
    st = dlr.static_source_error(fl, start)
    assert st.ok and st.info["level_determined"], st.notes
    qa = st.info["anchor_q_c_pa"]
    err = polyval(st.found["static_error_poly"], qa) - polyval(sim.installation.static_error_poly, qa)
    assert abs(err) <= 2.0 * st.sigma["dps_at_anchor_pa"], (err, st.sigma)
