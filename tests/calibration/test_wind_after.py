"""The fitted installation applied to a separate simulated flight, for each method (DLR, UND,
Aventech) with the same thresholds: the truth is the simulator's wind."""

import numpy as np
import pytest

from wind_node.analysis.sim.scenarios import get_scenario
from wind_node.analysis.sim.simulate import simulate
from wind_node.physics import estimator


def _rms_1hz(air, truth):
    n = 100  # 100 Hz probe: 1-s means, as Delene & Kruse's 1-Hz statistics
    N = (len(truth["t"]) // n) * n
    d = {c: np.nanmean((air[c] - truth[c])[:N].reshape(-1, n), axis=1) for c in "uvw"}
    g = np.isfinite(d["u"] + d["v"] + d["w"])
    return float(np.sqrt(np.mean(d["u"][g] ** 2 + d["v"][g] ** 2))), float(np.sqrt(np.mean(d["w"][g] ** 2)))


@pytest.fixture(scope="module")
def other():
    return simulate(get_scenario("calibration", seed=77, duration_scale=0.3))


@pytest.mark.parametrize("method", ["dlr", "und", "aventech"])
def test_separate_flight_after_calibration(cal_outcome, other, method):
    fitted = cal_outcome.fitted_by[method]
    h_after, w_after = _rms_1hz(estimator.estimate(other.streams, fitted), other.truth)
    assert h_after < 0.15 and w_after < 0.1, (method, h_after, w_after)
    if method == "dlr":
        h_before, w_before = _rms_1hz(estimator.estimate(other.streams, cal_outcome.initial), other.truth)
        assert h_before > 0.5 and w_before > 0.5  # the wrong start is clearly worse
