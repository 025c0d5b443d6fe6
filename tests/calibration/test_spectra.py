"""The -5/3 spectrum check: fitted only where turbulence stands above the white-noise floor.

Independent references: the simulator's von Karman turbulence (inertial range -5/3), a laminar
flight (sensor noise only: nothing to test), synthetic power-law series of known slope and white
noise of known sigma (one-sided PSD floor 2 sigma^2 / fs), and Eq. 18's white-noise sigma.
"""

import math

import numpy as np
import pytest

from wind_node.analysis.calibration import checks, uncertainty
from wind_node.analysis.calibration.flight import Flight
from wind_node.analysis.sim.scenarios import get_scenario
from wind_node.analysis.sim.simulate import simulate

COMPS = ("spectrum u_f", "spectrum v_f", "spectrum w")


@pytest.fixture(scope="module")
def turbulent():
    r = simulate(get_scenario("turbulence", seed=1, duration_scale=0.5))
    return r, Flight.from_streams(r.streams, r.installation)


@pytest.fixture(scope="module")
def laminar():
    r = simulate(
        get_scenario(
            "level", seed=2, duration_scale=0.5, atmosphere={"turbulence": {"sigma": (0.0, 0.0, 0.0)}}
        )
    )
    return r, Flight.from_streams(r.streams, r.installation)


def _by(res):
    return {c.name: c for c in res}


def test_turbulent_leg_passes(turbulent):
    r, fl = turbulent
    spec, res = checks.spectra(fl, r.installation)
    by = _by(res)
    for k in COMPS:
        c = by[k]
        assert c.passed is True, c.detail
        v = c.values
        assert abs(v["slope"] + 5 / 3) < 0.2 and 0 < v["slope_sigma"] < 0.15, v
        # a wide band above the noise: more than a decade
        assert v["f_hi"] / v["f_lo"] > 10.0, v
        assert "white-noise floor" in c.detail and "Hz" in c.detail
    assert spec["w_noise_floor"] > 0 and np.isfinite(spec["w_slope"])


def test_laminar_leg_is_inconclusive(laminar):
    r, fl = laminar
    spec, res = checks.spectra(fl, r.installation)
    by = _by(res)
    for k in COMPS:
        assert by[k].passed is None and by[k].status == "INCONCLUSIVE", by[k].detail
        assert "not enough turbulence above the noise floor" in by[k].detail
    # the floor is the sensors' white noise: its sigma agrees with Eq. 18 on the same legs
    air = fl.run(r.installation)
    eq18 = uncertainty.white_noise_sigma(air["w"], lag=2)
    assert abs(spec["w_noise_sigma"] / eq18 - 1) < 0.15, (spec["w_noise_sigma"], eq18)


def _power_law(n, fs, slope, sigma, rng, f0=0.02):
    """Gaussian series whose PSD goes as f^slope above f0 (flat below), std `sigma`."""
    f = np.fft.rfftfreq(n, 1.0 / fs)
    amp = (f**2 + f0**2) ** (slope / 4.0)
    x = np.fft.irfft(np.fft.rfft(rng.standard_normal(n)) * amp, n)
    return x * sigma / x.std()


def _synthetic_air(fl, inst, slope, sigma=1.0, noise=0.2, seed=0):
    rng = np.random.default_rng(seed)
    air = dict(fl.run(inst))
    fs = 1.0 / fl.dt
    n = fl.t.size
    for c in ("u", "v", "w"):
        air[c] = _power_law(n, fs, slope, sigma, rng) + noise * rng.standard_normal(n)
    return air


@pytest.mark.parametrize(
    "slope, noise, expect", [(-5 / 3, 0.2, True), (-1.0, 0.2, False), (-2.5, 0.05, False)]
)
def test_synthetic_power_laws(turbulent, slope, noise, expect):
    r, fl = turbulent
    air = _synthetic_air(fl, r.installation, slope, noise=noise)
    spec, res = checks.spectra(fl, r.installation, air=air)
    for c in res:
        assert c.passed is expect, c.detail
        assert abs(c.values["slope"] - slope) < max(0.15, 3 * c.values["slope_sigma"]), c.detail
        # white noise at 100 Hz: one-sided floor 2 sigma^2 / fs (8e-4 m^2/s^2/Hz at 0.2 m/s). The
        # plateau holds whatever turbulence reaches 25-45 Hz too: an upper bound, exact when the
        # spectrum falls steeply, and no plateau at all under the -1 law
        ratio = c.values["noise_floor"] / (2 * noise**2 / 100.0)
        assert ratio > 0.95, c.values
        if slope < -2:
            assert ratio < 1.1 and c.values["floor_is_plateau"], c.values
        if slope == -1.0:
            assert not c.values["floor_is_plateau"] and "upper bound" in c.detail


def test_slope_test_refuses_a_narrow_band():
    # a -5/3 spectrum that sinks into the floor at 0.25 Hz: band 0.1-0.25 Hz is too narrow to test
    fs = 100.0
    f = np.fft.rfftfreq(2048, 1.0 / fs)[1:]
    floor = 1e-3
    P = floor + 3 * floor * (f / 0.25) ** (-5 / 3)
    c = checks.slope_test(f, P, 40, fs)
    assert c.passed is None and "not enough turbulence" in c.detail
    assert abs(c.values["noise_floor"] / floor - 1) < 0.01
    # the same law further above the noise is tested, and with the floor subtracted it is exact
    P = floor + 1e4 * floor * (f / 0.25) ** (-5 / 3)
    c = checks.slope_test(f, P, 40, fs)
    assert c.passed is True and abs(c.values["slope"] + 5 / 3) < 0.02, c.detail


def test_calibration_flight(cal_outcome):
    """The calm calibration flight (von Karman turbulence, sigma 0.15 m/s, L 200 m, -5/3 in the
    inertial range): the q_c noise swamps the along-wind turbulence above ~0.7 Hz, so u_f is fitted
    over a narrow band or not testable; across and vertical the fit finds the -5/3 law. Never FAIL."""
    by = _by(cal_outcome.checks_after)
    u = by["spectrum u_f"]
    assert u.passed is not False, u.detail
    assert u.values["noise_floor"] > 3 * by["spectrum w"].values["noise_floor"]
    if u.passed:
        assert abs(u.values["slope"] + 5 / 3) < 0.35, u.detail
    for k in ("spectrum v_f", "spectrum w"):
        v = by[k].values
        assert by[k].passed, by[k].detail
        assert abs(v["slope"] + 5 / 3) < 0.25 and v["f_hi"] / v["f_lo"] > 10.0, by[k].detail
        assert math.isfinite(v["noise_floor"]) and v["floor_is_plateau"]
