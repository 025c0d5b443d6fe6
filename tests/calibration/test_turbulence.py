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
from conftest import wrong_installation
from test_wind_after import _rms_1hz

from wind_node.analysis.calibration.flight import PressureReference
from wind_node.analysis.calibration.pipeline import calibrate_streams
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
    atm = cal.config.atmosphere
    out = calibrate_streams(
        cal.streams,
        wrong_installation(cal.installation),
        reference=PressureReference(atm.p0, atm.ground_alt, atm.T0),
        do_checks=False,
        do_uncertainty=False,
    )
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
