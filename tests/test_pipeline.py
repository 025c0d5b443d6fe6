"""The estimator with covariance, and the installation file's `uncertainty` parameters."""

import numpy as np
import pytest

from wind_node.analysis.sim import get_scenario, simulate
from wind_node.io.config import ConfigError, load_sigmas, sigmas_from_params
from wind_node.physics.covariance import InputSigmas
from wind_node.physics.pipeline import estimate_streams


@pytest.fixture(scope="module")
def flight():
    res = simulate(get_scenario("level", seed=2, duration_scale=0.1))
    return res.streams, res.installation


def test_first_order_covariance_scales_with_the_input_sigmas(flight):
    # linear propagation: every input sigma doubled -> every wind variance four times larger
    streams, inst = flight
    base = InputSigmas()
    double = InputSigmas(**{k: 2 * v for k, v in base.to_dict().items()})
    a = estimate_streams(streams, inst, base)
    b = estimate_streams(streams, inst, double)
    ok = np.isfinite(a["var_u"])
    assert ok.mean() > 0.95
    for k in ("var_u", "var_v", "var_w", "cov_uv", "var_ua_x"):
        np.testing.assert_allclose(b[k][ok], 4 * a[k][ok], rtol=1e-9, atol=1e-15)
    # a valid covariance: the 3x3 wind matrix is positive semi-definite
    i = np.flatnonzero(ok)[len(np.flatnonzero(ok)) // 2]
    m = np.array(
        [
            [a["var_u"][i], a["cov_uv"][i], a["cov_uw"][i]],
            [a["cov_uv"][i], a["var_v"][i], a["cov_vw"][i]],
            [a["cov_uw"][i], a["cov_vw"][i], a["var_w"][i]],
        ]
    )
    assert np.all(np.linalg.eigvalsh(m) >= -1e-12)
    none = estimate_streams(streams, inst, None)
    assert "var_u" not in none and np.array_equal(none["u"], a["u"], equal_nan=True)


def test_uncertainty_parameters(tmp_path):
    assert sigmas_from_params({}) == InputSigmas()
    s = sigmas_from_params({"uncertainty": {"p_s": 40.0}, "uncertainty.heading_deg": 0.05})
    assert s.p_s == 40.0 and s.heading_deg == 0.05 and s.q_c == InputSigmas().q_c
    cfg = tmp_path / "c.yaml"
    cfg.write_text(
        "wind_node:\n  ros__parameters:\n    lever_arm: [0.0, 0.0, 0.0]\n"
        "    uncertainty:\n      pressure: 3.0\n"
    )
    with pytest.raises(ConfigError, match="unknown uncertainty parameter 'pressure'"):
        load_sigmas(str(cfg))
    cfg.write_text("wind_node:\n  ros__parameters:\n    uncertainty:\n      p_s: -1.0\n")
    with pytest.raises(ConfigError, match="uncertainty.p_s must be a number >= 0"):
        load_sigmas(str(cfg))
