"""Sample-clock stamping: jitter removal, wraps, jumps, stalls, drift, coarse clocks."""

import math
import random

import numpy as np
import pytest

from wind_node.io.parsers import nmea
from wind_node.io.parsers.nmea import NmeaParser
from wind_node.io.parsers.stamping import SampleClock, stamp_records

OFFSET = 1.7e9  # host epoch minus device clock
LAT0 = 0.004  # minimum transport latency, s


def _arrivals(s, rng, spikes=0.02):
    """Host receive times: min latency + exponential jitter + occasional 50 ms spikes."""
    lat = LAT0 + rng.exponential(0.003, len(s))
    lat[rng.random(len(s)) < spikes] += 0.05
    return s + OFFSET + lat


def test_jitter_removed():
    rng = np.random.default_rng(1)
    s = np.arange(0, 60, 0.01)
    t_rx = _arrivals(s, rng)
    clk = SampleClock()
    st = np.array([clk.stamp(a, b) for a, b in zip(s, t_rx)])
    truth = s + OFFSET + LAT0  # what a perfect estimate gives (min latency is part of the offset)
    err = (st - truth)[100:]  # after the first second
    assert np.max(np.abs(err)) < 1e-3
    assert np.std(t_rx - truth) > 5 * np.std(err)  # far better than receive times
    assert np.all(st <= t_rx + 1e-9)  # never later than arrival
    assert clk.counters["clock_jumps"] == 0


def test_midnight_wrap_utc():
    rng = np.random.default_rng(2)
    s = 86390.0 + np.arange(200) * 0.1  # 86390 .. 86409.9 continuous
    t_rx = _arrivals(s, rng)
    clk = NmeaParser.make_sample_clock()
    st = np.array([clk.stamp(x % 86400.0, t) for x, t in zip(s, t_rx)])
    assert np.allclose(np.diff(st[20:]), 0.1, atol=1e-3)
    assert clk.counters["clock_wraps"] == 1 and clk.counters["clock_jumps"] == 0


def test_midnight_wrap_through_records():
    p = NmeaParser()
    recs = []
    for k, t in enumerate([86399.8, 86399.9, 0.0, 0.1]):
        recs += p.feed(nmea.encode_gga(t, 1.0, 2.0, 3.0), 1000.0 + 0.1 * k + 0.01)
    recs += p.feed(nmea.encode_hdt(0.3), 1000.55)  # no sample time: stamped with t_rx
    st = stamp_records(recs, NmeaParser.make_sample_clock())
    assert st[:4] == pytest.approx([1000.01, 1000.11, 1000.21, 1000.31], abs=1e-6)
    assert st[4] == 1000.55


@pytest.mark.parametrize("jump", [0.5, -0.5, -5000.0, 3600.0])
def test_clock_jumps_reanchor(jump):
    rng = np.random.default_rng(3)
    s = 5000.0 + np.arange(0, 30, 0.05)
    t_rx = _arrivals(s, rng)
    s_dev = s.copy()
    s_dev[300:] += jump  # the device clock jumps, the samples keep coming on time
    clk = SampleClock()
    st = np.array([clk.stamp(a, b) for a, b in zip(s_dev, t_rx)])
    truth = s + OFFSET + LAT0
    assert clk.counters["clock_jumps"] == 1
    err = np.abs(st - truth)
    assert np.max(err[40:300]) < 1e-3
    # After re-anchoring: within the jitter of one sample at once, and the window
    # minimum brings it back to < 1 ms within a couple of seconds.
    assert np.max(err[300:]) < 0.06 and np.max(err[340:]) < 1e-3


def test_backward_jump_hidden_in_a_gap_confirmed():
    # 1 Hz clock, a 3 s gap, then the clock is 0.5 s behind: only a persistent lag shows it.
    s = np.concatenate([np.arange(0, 20.0), np.arange(23.0, 40.0)])
    t_rx = s + OFFSET + LAT0
    s_dev = s.copy()
    s_dev[20:] -= 0.5
    clk = SampleClock(confirm_s=1.0)
    st = np.array([clk.stamp(a, b) for a, b in zip(s_dev, t_rx)])
    assert clk.counters["clock_jumps"] == 1
    assert np.max(np.abs(st[22:] - t_rx[22:])) < 1e-9


def test_host_stall_is_not_a_jump():
    s = np.arange(0, 20, 0.01)
    t_rx = s + OFFSET + LAT0
    stall = (s >= 10.0) & (s < 10.6)
    t_rx[stall] = 10.6 + OFFSET + LAT0 + 0.0001 * np.arange(stall.sum())  # delivered in a burst
    clk = SampleClock()
    st = np.array([clk.stamp(a, b) for a, b in zip(s, t_rx)])
    assert clk.counters["clock_jumps"] == 0
    assert np.max(np.abs(st - (s + OFFSET + LAT0))) < 1e-9  # the stalled samples keep their times


def test_clock_rate_error_tracked():
    s = np.arange(0, 120, 0.01)
    t_rx = s * (1 + 100e-6) + OFFSET + LAT0  # host clock runs 100 ppm fast
    clk = SampleClock(window_s=10.0)
    st = np.array([clk.stamp(a, b) for a, b in zip(s, t_rx)])
    assert np.max(np.abs(st - t_rx)) < 100e-6 * 10 + 1e-6


def test_coarse_clock_aimms_seconds():
    rng = random.Random(4)
    clk = SampleClock(wrap_s=86400.0, resolution_s=1.0)
    t_true = 40000.0 + np.arange(0, 30, 0.05)  # 20 Hz
    for k, tt in enumerate(t_true):
        t_rx = tt + OFFSET + LAT0 + rng.expovariate(1 / 0.003)
        if 400 <= k < 403:
            t_rx += 2.5  # stalled 2.5 s: clamped into its second
        stamp = clk.stamp(math.floor(tt), t_rx)
        assert stamp <= t_rx
        assert math.floor(tt) + OFFSET + LAT0 - 1e-9 <= stamp <= math.floor(tt) + OFFSET + LAT0 + 1.0 + 0.02
    assert clk.counters["clock_jumps"] == 0


def test_nan_sample_time_and_bad_args():
    clk = SampleClock()
    assert clk.stamp(float("nan"), 12.5) == 12.5 and clk.counters["unstamped"] == 1
    assert math.isnan(clk.offset)
    with pytest.raises(ValueError):
        SampleClock(window_s=0)
    with pytest.raises(ValueError):
        SampleClock(wrap_s=-1)


def test_gps_week_wrap():
    clk = SampleClock(wrap_s=604800.0)
    st = [clk.stamp(s % 604800.0, s + OFFSET) for s in np.arange(604799.0, 604801.0, 0.2)]
    assert np.allclose(np.diff(st), 0.2) and clk.counters["clock_wraps"] == 1


def test_slightly_reordered_samples_are_not_jumps():
    # A 20 Hz PASHR stream and a 1 Hz GGA of the same receiver; the GGA of epoch k
    # is sent after the PASHR of k + 0.05.
    clk = SampleClock()
    out = []
    for k in range(200):
        t = k * 0.05
        out.append((t, clk.stamp(t, t + OFFSET + LAT0)))
        if k % 20 == 1:
            g = t - 0.05
            out.append((g, clk.stamp(g, t + OFFSET + LAT0 + 0.001)))
    assert clk.counters["clock_jumps"] == 0
    assert max(abs(st - (s + OFFSET + LAT0)) for s, st in out) < 1e-9


@pytest.mark.parametrize("bad", [1e25, 1e300, 1e20, float("inf"), -5.0, 4.1e9])
def test_bad_sample_time_is_that_samples_problem_only(bad):
    """The issue's values: a corrupt-but-valid sample time is rejected (NaN, counted), the clock
    untouched: the samples before and after are stamped exactly as without it."""
    s = 100.0 + np.arange(200) * 0.01
    t_rx = s + OFFSET + LAT0
    ref = SampleClock()
    want = [ref.stamp(a, b) for a, b in zip(s, t_rx)]
    clk = SampleClock()
    got = []
    for k, (a, b) in enumerate(zip(s, t_rx)):
        if k == 100:
            assert math.isnan(clk.stamp(bad, b))
        got.append(clk.stamp(a, b))
    assert got == want
    assert clk.counters["bad_sample_time"] == 1 and clk.counters["clock_jumps"] == 0


def test_one_sample_time_outlier_in_range_moves_no_clock():
    """A sample time that jumps by an in-range amount for one sample (1e6 s ahead, later 50 s
    back) is stamped at its arrival; its neighbours keep the clock they had."""
    s = 100.0 + np.arange(300) * 0.01
    t_rx = s + OFFSET + LAT0 + np.where(np.arange(300) % 7 == 0, 0.0, 0.002)
    ref = SampleClock()
    want = [ref.stamp(a, b) for a, b in zip(s, t_rx)]
    clk = SampleClock()
    got = []
    for k, (a, b) in enumerate(zip(s, t_rx)):
        if k in (100, 200):
            out = clk.stamp(a + (1e6 if k == 100 else -50.0), b)
            assert out == pytest.approx(b, abs=1e-6)  # at its arrival
        got.append(clk.stamp(a, b))
    assert got == want
    assert clk.counters["clock_outliers"] == 2 and clk.counters["clock_jumps"] == 0


def test_utc_clock_outlier_across_a_wrap_boundary():
    # a time-of-day clock; the outlier reads 80000 s (in range), then the clock goes on at 3600 s
    clk = NmeaParser.make_sample_clock()
    s = 3600.0 + np.arange(100) * 0.1
    st = []
    for k, a in enumerate(s):
        if k == 50:
            clk.stamp(80000.0, a + OFFSET + LAT0)
        st.append(clk.stamp(a, a + OFFSET + LAT0))
    assert np.allclose(np.diff(st), 0.1, atol=1e-6)
    assert clk.counters["clock_wraps"] == 0 and clk.counters["clock_jumps"] == 0
    assert clk.counters["clock_outliers"] == 1


def test_stamp_to_ns_range():
    from wind_node.io.parsers.stamping import stamp_to_ns

    assert stamp_to_ns(1.5) == 1_500_000_000
    assert stamp_to_ns(float("nan")) is None and stamp_to_ns(2.2e9) is None and stamp_to_ns(-1.0) is None
