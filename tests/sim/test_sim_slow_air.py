"""Air that changes over the flight (slow mean vertical wind, drifting wind), slow sensor errors
and a bank-dependent static error: each against its definition, and nothing else changes.

Independent references: the process's defined variance and Gaussian correlation
exp(-dt^2/(2 T^2)) (sample estimates over many time scales), a linear drift's slope, the sin(roll)
law, and bit-identical outputs of the untouched channels when a feature is switched on.
"""

import dataclasses
import math

import numpy as np
import pytest
from sim_helpers import make_config

from wind_node.analysis.sim import Atmosphere, Noise, level, simulate, turn
from wind_node.analysis.sim.atmosphere import Turbulence, slow_process
from wind_node.analysis.sim.probe import StaticRollError
from wind_node.analysis.sim.simulate import Extras


def test_slow_process_variance_and_gaussian_correlation():
    T = 50.0
    t = np.arange(0.0, 2.0e5, 5.0)
    x = slow_process(t, T, np.random.default_rng(4), 1)[0]
    assert np.std(x) == pytest.approx(1.0, rel=0.08)
    assert abs(np.mean(x)) < 0.1
    for lag_s in (25.0, 50.0, 100.0):
        k = int(lag_s / 5.0)
        r = np.mean(x[k:] * x[:-k]) / np.mean(x * x)
        assert r == pytest.approx(math.exp(-0.5 * (lag_s / T) ** 2), abs=0.06)


def _pair(atm_changes=None, noise_changes=None, extras=None, segs=None):
    segs = segs or [level(120)]
    base = Atmosphere(turbulence=Turbulence.isotropic(0.5, 300.0, "von_karman"))
    a = simulate(make_config(segs, atm=base, noise=True, seed=3))
    atm = dataclasses.replace(base, **(atm_changes or {}))
    nz = dataclasses.replace(Noise(), **(noise_changes or {}))
    b = simulate(make_config(segs, atm=atm, noise=nz, seed=3, extras=extras))
    return a, b


def test_slow_vertical_wind_adds_to_the_truth_and_changes_nothing_else():
    a, b = _pair({"w_mean": 0.1, "w_slow_sigma": 0.2, "w_slow_time_s": 60.0})
    dw = b.truth["w"] - a.truth["w"]
    assert 0.02 < np.std(dw) < 0.5  # a realisation of sigma 0.2 over two time scales
    # by definition w_mean adds itself and the slow part scales with its sigma (one realisation
    # of the seed): 0.2 m/s more mean is 0.2 m/s everywhere, twice the sigma twice the slow part
    _, b_mean = _pair({"w_mean": 0.3, "w_slow_sigma": 0.2, "w_slow_time_s": 60.0})
    np.testing.assert_allclose(b_mean.truth["w"] - b.truth["w"], 0.2, atol=1e-9)
    _, b_sig = _pair({"w_mean": 0.1, "w_slow_sigma": 0.4, "w_slow_time_s": 60.0})
    np.testing.assert_allclose(b_sig.truth["w"] - a.truth["w"] - 0.1, 2.0 * (dw - 0.1), atol=1e-9)
    # the horizontal wind, the turbulence and the other sensors' noise are the same realisation
    assert np.array_equal(a.truth["u"], b.truth["u"])
    assert np.array_equal(a.streams["velocity"]["v_n"], b.streams["velocity"]["v_n"])
    assert np.array_equal(a.streams["fix"]["alt"], b.streams["fix"]["alt"])


def test_wind_drift_is_linear_in_time():
    a, b = _pair({"wind_drift_per_h": (3.6, -7.2)})
    t = b.truth["t"] - b.truth["t"][0]
    dn = b.truth["v"] - a.truth["v"]  # truth v = north component
    de = b.truth["u"] - a.truth["u"]
    # the aircraft flies relative to the air, so its path (and the profile it samples) is the
    # same; the drift adds exactly rate * t from the start
    assert np.polyfit(t, dn, 1)[0] * 3600.0 == pytest.approx(3.6, rel=0.02)
    assert np.polyfit(t, de, 1)[0] * 3600.0 == pytest.approx(-7.2, rel=0.02)
    assert np.array_equal(a.truth["w"], b.truth["w"])


def test_slow_sensor_errors_only_touch_their_stream():
    a, b = _pair(noise_changes={"alt_slow": 0.8, "alt_slow_time_s": 30.0, "velocity_slow": 0.05})
    d_alt = b.streams["fix"]["alt"] - a.streams["fix"]["alt"]
    assert 0.2 < np.std(d_alt) < 2.0
    dv = b.streams["velocity"]["v_e"] - a.streams["velocity"]["v_e"]
    assert 0.0 < np.max(np.abs(dv)) < 0.3
    assert np.array_equal(a.streams["probe"]["p_si"], b.streams["probe"]["p_si"])
    assert np.array_equal(a.truth["w"], b.truth["w"])


def test_static_roll_error_follows_sin_roll():
    segs = [level(10), turn(90, 30), level(10)]
    a, b = _pair(extras=Extras(static_roll_error=StaticRollError(pa=40.0)), segs=segs)
    d = b.streams["probe"]["p_si"] - a.streams["probe"]["p_si"]
    roll = np.interp(b.streams["probe"]["t"], b.truth["t"], b.truth["roll"])
    assert np.max(np.abs(d - 40.0 * np.sin(roll))) < 0.05
    assert np.max(d) > 15.0  # 30 deg of bank: 20 Pa


def test_bad_slow_air_settings_are_refused():
    for bad in (
        {"w_slow_sigma": -1.0},
        {"wind_slow_time_s": 0.0},
        {"wind_drift_per_h": (1.0,)},
        {"w_slow_sigma": float("nan")},
    ):
        with pytest.raises(ValueError):
            simulate(make_config([level(20)], atm=dataclasses.replace(Atmosphere(), **bad)))
