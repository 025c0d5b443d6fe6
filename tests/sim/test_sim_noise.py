"""Sensor noise: σ as configured (Mallaun Table 3 by default), switchable per channel; seeds."""

import math

import numpy as np
import pytest
from sim_helpers import make_config, run

from wind_node.analysis.sim import Noise, Rates, get_scenario, level, simulate, turn

SEGS = [level(60), turn(90, 25), level(20)]


@pytest.fixture(scope="module")
def pair():
    clean = run(make_config(SEGS, noise=False, seed=4))
    noisy = run(make_config(SEGS, noise=Noise(), seed=4))
    return clean, noisy


EXPECT = {  # stream, column, σ in the column's unit (Mallaun et al. 2015, Table 3)
    ("probe", "p_si"): 25.0,
    ("probe", "q_ci"): 15.0,
    ("probe", "dp_alpha"): 10.0,
    ("probe", "dp_beta"): 10.0,
    ("temperature", "T_total"): 0.15,
    ("humidity", "rh"): 0.03,
    ("attitude", "roll"): math.radians(0.004),
    ("attitude", "pitch"): math.radians(0.004),
    ("attitude", "heading"): math.radians(0.01),
    ("velocity", "v_n"): 0.005,
    ("velocity", "v_e"): 0.005,
    ("velocity", "v_d"): 0.005,
    ("fix", "alt"): 0.05,
}


@pytest.mark.parametrize("key", list(EXPECT))
def test_noise_sigma_as_configured(pair, key):
    clean, noisy = pair
    s, c = key
    d = noisy.streams[s][c] - clean.streams[s][c]
    if c == "heading":
        d = np.mod(d + math.pi, 2 * math.pi) - math.pi
    n = d.size
    assert d.std() == pytest.approx(EXPECT[key], rel=4.0 / math.sqrt(n) + 0.01)
    assert abs(d.mean()) < 4.0 * EXPECT[key] / math.sqrt(n)


def test_position_noise_in_metres(pair):
    clean, noisy = pair
    R = 6371000.0
    dn = np.radians(noisy.streams["fix"]["lat"] - clean.streams["fix"]["lat"]) * R
    de = (
        np.radians(noisy.streams["fix"]["lon"] - clean.streams["fix"]["lon"])
        * R
        * math.cos(math.radians(clean.streams["fix"]["lat"][0]))
    )
    assert dn.std() == pytest.approx(0.05, rel=0.08)
    assert de.std() == pytest.approx(0.05, rel=0.08)


def test_noise_off_is_exact_and_truth_unchanged(pair):
    clean, noisy = pair
    for k in clean.truth:
        assert np.array_equal(clean.truth[k], noisy.truth[k]), k


def test_zeroing_one_channel_leaves_it_exact_and_others_unchanged(pair):
    clean, noisy = pair
    r = run(make_config(SEGS, noise=Noise(p_si=0.0, heading_deg=0.0), seed=4))
    assert np.array_equal(r.streams["probe"]["p_si"], clean.streams["probe"]["p_si"])
    assert np.array_equal(r.streams["attitude"]["heading"], clean.streams["attitude"]["heading"])
    assert np.array_equal(r.streams["probe"]["q_ci"], noisy.streams["probe"]["q_ci"])
    assert np.array_equal(r.streams["attitude"]["roll"], noisy.streams["attitude"]["roll"])


def test_seeds_reproducible():
    a = simulate(get_scenario("demo", seed=5, duration_scale=0.2))
    b = simulate(get_scenario("demo", seed=5, duration_scale=0.2))
    c = simulate(get_scenario("demo", seed=6, duration_scale=0.2))
    for s in a.streams:
        for col in a.streams[s]:
            assert np.array_equal(a.streams[s][col], b.streams[s][col]), (s, col)
    assert not np.array_equal(a.streams["probe"]["p_si"], c.streams["probe"]["p_si"])
    assert not np.array_equal(a.truth["w"], c.truth["w"])


def test_rates_and_stamps():
    r = run(make_config([level(10)], rates=Rates(probe=100, ins=200, fix=5, temperature=20, humidity=10)))
    st = r.streams
    for name, rate in (
        ("probe", 100),
        ("attitude", 200),
        ("velocity", 200),
        ("fix", 5),
        ("temperature", 20),
        ("humidity", 10),
    ):
        t = st[name]["t"]
        assert t.size == int(10 * rate)
        assert np.allclose(np.diff(t), 1.0 / rate, atol=1e-6)
        assert t[0] == r.epoch
        for col, v in st[name].items():
            assert v.dtype == np.float64 and v.ndim == 1 and v.size == t.size, (name, col)
    # default epoch 2026-06-01T10:00:00Z
    assert r.epoch == 1780308000.0
