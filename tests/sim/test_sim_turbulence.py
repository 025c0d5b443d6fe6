"""Turbulence statistics: σ and integral scale as configured (MIL-F-8785C Dryden forms and the
von Kármán correlation written here with scipy.special), within sampling error."""

import math

import numpy as np
import pytest
from scipy.special import gamma, kv
from sim_helpers import make_config, run

from wind_node.analysis.sim import Atmosphere, Turbulence, level
from wind_node.analysis.sim.atmosphere import TurbulenceField


def acf(x, max_lag):
    x = x - x.mean()
    n = x.size
    f = np.fft.rfft(x, 2 * n)
    r = np.fft.irfft(f * np.conj(f))[: max_lag + 1] / np.arange(n, n - max_lag - 1, -1)
    return r / r[0], x.var()


@pytest.fixture(scope="module")
def dryden_field():
    turb = Turbulence((1.0, 0.7, 0.5), (200.0, 200.0, 100.0), "dryden")
    return TurbulenceField(turb, 0.0, 1.0e6, 1.0, np.random.default_rng(5))


def test_dryden_sigma(dryden_field):
    v = dryden_field.values[:, :1_000_000]
    for i, sig in enumerate((1.0, 0.7, 0.5)):
        assert v[i].std() == pytest.approx(sig, rel=0.04)
        assert abs(v[i].mean()) < 0.1 * sig


def test_dryden_longitudinal_scale(dryden_field):
    r, _ = acf(dryden_field.values[0, :1_000_000], 800)
    L = 200.0
    # R(ξ)/σ² = exp(−ξ/L): integral scale L
    for lag in (50, 200, 400):
        assert r[lag] == pytest.approx(math.exp(-lag / L), abs=0.03)
    assert np.trapezoid(r[:800], dx=1.0) == pytest.approx(L, rel=0.15)


def test_dryden_transverse_correlation(dryden_field):
    r, _ = acf(dryden_field.values[2, :1_000_000], 600)
    L = 100.0
    # R(ξ)/σ² = exp(−ξ/L)(1 − ξ/(2L)): zero at 2L, integral scale L/2
    for lag in (25, 100, 200, 300):
        assert r[lag] == pytest.approx(math.exp(-lag / L) * (1 - lag / (2 * L)), abs=0.03)


def test_von_karman_correlation():
    L = 150.0
    turb = Turbulence((1.0, 1.0, 1.0), (L, L, L), "von_karman")
    f = TurbulenceField(turb, 0.0, 6.0e5, 1.0, np.random.default_rng(9))
    r, var = acf(f.values[0, :600_000], 600)
    assert math.sqrt(var) == pytest.approx(1.0, rel=0.05)
    a = 1.339 * L
    for lag in (30, 150, 300):
        x = lag / a
        ref = 2 ** (2 / 3) / gamma(1 / 3) * x ** (1 / 3) * kv(1 / 3, x)
        assert r[lag] == pytest.approx(ref, abs=0.04)


def test_sim_sigma_and_laminar():
    sig = (1.0, 0.8, 0.6)
    atm = Atmosphere(wind_profile=((0.0, 5.0, 300.0),), turbulence=Turbulence(sig, (150.0,) * 3))
    res = run(make_config([level(600)], atm=atm, heading_deg=0.0, alt=1500.0, seed=3))
    tr = res.truth
    # heading north: along-path = v (north), across (right) = u (east), vertical = w
    mean_u, mean_v = -5.0 * math.sin(math.radians(300)), -5.0 * math.cos(math.radians(300))
    along, across, up = tr["v"] - mean_v, tr["u"] - mean_u, tr["w"]
    for comp, s in ((along, sig[0]), (across, sig[1]), (up, sig[2])):
        assert comp.std() == pytest.approx(s, rel=0.15)
    # turbulence shows in α, β, TAS; the aircraft does not follow it
    lam = run(
        make_config(
            [level(600)],
            atm=Atmosphere(wind_profile=((0.0, 5.0, 300.0),)),
            heading_deg=0.0,
            alt=1500.0,
            seed=3,
        )
    )
    assert np.array_equal(lam.streams["attitude"]["pitch"], res.streams["attitude"]["pitch"])
    assert np.array_equal(lam.streams["velocity"]["v_n"], res.streams["velocity"]["v_n"])
    assert np.allclose(lam.truth["u"], mean_u) and np.allclose(lam.truth["w"], 0.0)
    assert (res.truth["alpha"] - lam.truth["alpha"]).std() == pytest.approx(0.6 / 70.0, rel=0.2)
    assert (res.truth["beta"] - lam.truth["beta"]).std() == pytest.approx(0.8 / 70.0, rel=0.2)
    assert (res.truth["tas"] - lam.truth["tas"]).std() == pytest.approx(1.0, rel=0.2)


def test_frozen_field_is_seeded():
    atm = Atmosphere(turbulence=Turbulence.isotropic(0.5, 200.0))
    a = run(make_config([level(30)], atm=atm, seed=1))
    b = run(make_config([level(30)], atm=atm, seed=1))
    c = run(make_config([level(30)], atm=atm, seed=2))
    assert np.array_equal(a.truth["w"], b.truth["w"])
    assert not np.allclose(a.truth["w"], c.truth["w"])


def test_bad_turbulence_rejected():
    with pytest.raises(ValueError, match="turbulence model"):
        bad = Turbulence((1, 1, 1), (1, 1, 1), "x")
        run(make_config([level(5)], atm=Atmosphere(turbulence=bad)))
    with pytest.raises(ValueError, match="sigma"):
        run(make_config([level(5)], atm=Atmosphere(turbulence=Turbulence((-1, 1, 1)))))
