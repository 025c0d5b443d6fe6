"""Error propagation: white noise (Mallaun Sect. 6) and the analytic first-order form."""

import math

import numpy as np
import pytest

from wind_node.analysis.calibration import uncertainty as U
from wind_node.analysis.sim.scenarios import get_scenario
from wind_node.analysis.sim.simulate import simulate
from wind_node.physics import covariance as CV
from wind_node.physics import estimator


def test_eq18_recovers_white_noise_on_red_signal():
    rng = np.random.default_rng(0)
    n = 20000
    red = np.cumsum(rng.standard_normal(n)) * 0.01  # smooth, strongly correlated
    red = red - np.convolve(red, np.ones(2001) / 2001, "same")
    x = red + 0.3 * rng.standard_normal(n)
    assert abs(U.white_noise_sigma(x, lag=2) - 0.3) < 0.01
    assert U.white_noise_sigma(red, lag=2) < 0.02


@pytest.fixture(scope="module")
def caravan_leg():
    # Caravan-like: 70 m/s at 3000 m, alpha ~ 2.6 deg, truth installation of Mallaun's values
    r = simulate(get_scenario("level", seed=5, duration_scale=0.4))
    aligned = estimator.align(r.streams, r.installation)
    return r, aligned


def test_table5_reproduced(caravan_leg):
    r, aligned = caravan_leg
    res = U.white_noise_propagation(aligned, r.installation, CV.InputSigmas(), per_input=False)
    c = res["combined"]
    # Mallaun Table 5: along- and cross-wind 0.3 m/s, vertical 0.25 m/s (within 20 %)
    assert abs(c["u_f"] / 0.3 - 1) < 0.2, c
    assert abs(c["v_f"] / 0.3 - 1) < 0.2, c
    assert abs(c["w"] / 0.25 - 1) < 0.2, c


def test_analytic_agrees_with_white_noise(caravan_leg):
    r, aligned = caravan_leg
    wn = U.white_noise_propagation(aligned, r.installation, CV.InputSigmas())
    air = estimator.estimate_aligned(aligned, r.installation)
    an = CV.analytic_sigmas(aligned, air, r.installation, CV.InputSigmas())
    for k in ("u_f", "v_f", "w", "u", "v"):
        assert abs(an["combined"][k] / wn["combined"][k] - 1) < 0.1, (k, an["combined"][k], wn["combined"][k])
    # per input, for the ones that matter (>= 0.05 m/s)
    for src, d in wn["per_input"].items():
        for k in ("u_f", "v_f", "w"):
            if d[k] >= 0.05:
                assert abs(an["per_input"][src][k] / d[k] - 1) < 0.15, (src, k)


def test_covariance_for_the_outputs(caravan_leg):
    r, aligned = caravan_leg
    air = estimator.estimate_aligned(aligned, r.installation)
    cw, ca = CV.wind_covariance(aligned, air, r.installation)
    n = len(aligned["t"])
    assert cw.shape == (n, 3, 3) and ca.shape == (n, 3, 3)
    i = n // 2
    assert np.allclose(cw[i], cw[i].T) and np.all(np.linalg.eigvalsh(cw[i]) >= -1e-12)
    # heading north: along-wind = v (north), cross-wind = u (east); w variance ~ 0.25^2
    assert 0.15 < math.sqrt(cw[i, 2, 2]) < 0.35
    assert 0.15 < math.sqrt(ca[i, 0, 0]) < 0.4  # TAS along body x


@pytest.mark.parametrize("model", ["k_factor", "aventech", "radome"])
@pytest.mark.parametrize("moist", [False, True])
def test_one_sample_compiled_covariance_equals_the_array_path(model, moist):
    """The live node's one-sample refresh (kernel.covariance_one, scalar code) against the numpy
    array path on a whole flight: every element to rounding, for every flow-angle model, dry and
    moist air, a lever arm and a cubic static-error polynomial; NaN where the sample is invalid."""
    from wind_node.physics import kernel

    if kernel.warm_up() is None:
        pytest.skip(f"numba kernel unavailable: {kernel.unavailable_reason()}")
    res = simulate(get_scenario("demo", seed=3))
    inst = res.installation.replace(
        flow_angle_model=model,
        moist_air=moist,
        lever_arm=(3.0, -0.4, 0.5),
        static_error_poly=(1.0, 0.01, 1e-6, 1e-10),
    )
    sig = CV.InputSigmas(p_s=30.0, dp_beta=0.2, heading_deg=0.3, v_d=0.05)
    al = estimator.align(res.streams, inst)
    air = estimator.estimate_aligned(al, inst)
    n = len(al["t"])
    air["flags"] = air["flags"].copy()
    air["flags"][n // 3] |= estimator.LOW_TAS  # one invalid sample: NaN in both paths
    cw_ref, ca_ref = CV.covariance_elements(al, air, inst, sig)
    checked = 0
    for i in list(np.linspace(0, n - 1, 40).astype(int)) + [n // 3]:
        a1 = {
            k: (v[i : i + 1] if isinstance(v, np.ndarray) and v.shape[:1] == (n,) else v)
            for k, v in al.items()
        }
        r1 = {
            k: (v[i : i + 1] if isinstance(v, np.ndarray) and v.shape[:1] == (n,) else v)
            for k, v in air.items()
        }
        cw, ca = CV._covariance_one(a1, r1, inst, sig, CV.SOURCES)
        scale = abs(cw_ref[0, 0][i]) + abs(ca_ref[0, 0][i])
        for ij in cw:
            for got, ref in ((cw[ij][0], cw_ref[ij][i]), (ca[ij][0], ca_ref[ij][i])):
                if i == n // 3 or math.isnan(ref):
                    assert math.isnan(got) and math.isnan(ref)
                else:
                    assert abs(got - ref) <= 1e-13 * scale, (ij, got, ref)
                    checked += 1
                    valid = (a1, r1)
    assert checked > 30 * 12
    assert kernel.covariance_warm()  # and covariance_elements takes it for one sample
    one = CV.covariance_elements(*valid, inst, sig)
    assert one[0][0, 0][0] == CV._covariance_one(*valid, inst, sig, CV.SOURCES)[0][0, 0][0]
