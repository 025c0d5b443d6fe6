"""Body rates of an INS that gives none (VectorNav ``vnins``, NMEA PASHR, NovAtel INSPVA), from
its own attitude series: the driver's assembly turns consecutive attitude samples into the
rotation of the step of their device times (``ins_assembly.RatesFromAttitude``). Checked against
attitudes that scipy turns by known constant body rates and writes as the devices' sentences
(VectorNav angles to 0.001 deg), read with host latency and jitter, against the messages'
REP-145 marks, and against the simulator's truth through the whole estimator
(tests/physics/test_wind_covariance_coverage, tests/nodes/test_graph)."""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from msgs_adapters.convert import columns_to_streams
from wind_node.io.bag import read_bag
from wind_node.io.importers.serial_capture import import_serial_capture
from wind_node.io.parsers.ins_assembly import (
    ATTITUDE_COLUMNS,
    RATES_FROM_ATTITUDE,
    RATES_UNKNOWN,
    InsAssembler,
    RatesFromAttitude,
    ins_message_columns,
)
from wind_node.io.parsers.vectornav import VectorNavParser, encode_vnins, encode_vnymr

OMEGA = np.array([0.12, -0.05, 0.08])  # body FRD rad/s: rolling right, nose down, turning right


def _attitudes(n: int, dt: float) -> np.ndarray:
    """(n, 3) roll, pitch, heading (rad) of a body turned by OMEGA from a banked, pitched start
    heading across north."""
    r0 = Rotation.from_euler('ZYX', [math.radians(355.0), 0.05, 0.3])
    steps = [r0 * Rotation.from_rotvec(OMEGA * dt * k) for k in range(n)]
    return np.array([s.as_euler('ZYX')[::-1] for s in steps])


def _stamp(clock, t_sample, t_rx):
    return int(round((t_rx if clock is None else clock.stamp(t_sample, t_rx)) * 1e9))


def _vnins_lines(att: np.ndarray, dt: float, skip: range = range(0)) -> list:
    return [
        encode_vnins(200000.0 + dt * k, 2400, 2, heading, pitch, roll, 48.1, 11.3, 600.0, 60.0, 0.0, 0.5)
        for k, (roll, pitch, heading) in enumerate(att)
        if k not in skip
    ]


def _vnins_records(att: np.ndarray, dt: float, skip: range = range(0), latency=None) -> list:
    """The sentences as read: receive time = sample time + ``latency[k]`` (s; default 0)."""
    parser, out = VectorNavParser(), []
    kept = [k for k in range(len(att)) if k not in skip]
    for k, line in zip(kept, _vnins_lines(att, dt, skip)):
        out += parser.feed(line, 1000.0 + dt * k + (0.0 if latency is None else latency[k]))
    return out


def _columns(rows) -> dict:
    return {k: np.array(v) for k, v in zip(ATTITUDE_COLUMNS, zip(*rows))}


def test_vectornav_attitude_only_gets_the_rates_of_its_attitude_series() -> None:
    dt, n = 0.01, 120
    att = _attitudes(n, dt)
    asm = InsAssembler('vectornav', _stamp, imu_source='vnins')
    rows, _, _ = asm.rows(_vnins_records(att, dt, skip=range(60, 90)))  # a 0.31-s gap
    a = _columns(rows)
    known = a['known_rates']
    # unknown: the first two samples (no step to compare the first with) and the two after the
    # gap (a step longer than RATE_STEP_MAX_S, then one unlike it)
    assert list(np.flatnonzero(known == RATES_UNKNOWN)) == [0, 1, 60, 61]
    assert (known[known != RATES_UNKNOWN] == RATES_FROM_ATTITUDE).all()
    assert asm.extra['rates_from_attitude'] == n - 30 - 4 and asm.extra['rates_unknown'] == 4
    got = np.c_[a['p'], a['q'], a['r']][known == RATES_FROM_ATTITUDE]
    # the angles are written to 0.001 deg: a step's rate to ~2e-3 rad/s
    assert np.abs(got - OMEGA).max() < 4e-3
    assert np.abs(got.mean(axis=0) - OMEGA).max() < 3e-4
    # the messages: rates carried (covariance 0), acceleration unknown (-1); unknown rates -1
    streams = {'attitude': {k: v for k, v in a.items() if k != 'known_rates'}}
    cols = ins_message_columns(streams, known, None)['/ins/imu']
    assert list(np.flatnonzero(cols['angular_velocity_covariance'][:, 0] == -1.0)) == [0, 1, 60, 61]
    assert (cols['linear_acceleration_covariance'][:, 0] == -1.0).all()
    back = columns_to_streams({'/ins/imu': cols})['attitude']
    assert (
        np.isnan(back['p'][[0, 1, 60, 61]]).all() and np.isfinite(np.delete(back['p'], [0, 1, 60, 61])).all()
    )
    np.testing.assert_allclose(back['r'][known == RATES_FROM_ATTITUDE], got[:, 2], atol=1e-12)


def test_reset_and_switched_off_leave_the_rates_unknown() -> None:
    dt = 0.01
    recs = _vnins_records(_attitudes(10, dt), dt)
    asm = InsAssembler('vectornav', _stamp, imu_source='vnins')
    first, _, _ = asm.rows(recs[:5])
    asm.reset()  # a reconnect: the next sample has no previous one
    second, _, _ = asm.rows(recs[5:])
    assert [r[10] for r in first + second] == [0, 0, 2, 2, 2, 0, 0, 2, 2, 2]
    off = InsAssembler('vectornav', _stamp, imu_source='vnins', rates_from_attitude=False)
    rows, _, _ = off.rows(recs)
    assert len(rows) == 10
    assert all(r[10] == RATES_UNKNOWN and r[4:7] == (0.0, 0.0, 0.0) for r in rows)
    assert 'rates_from_attitude' not in off.extra


def test_a_source_with_rates_keeps_its_own() -> None:
    """$VNINS + $VNYMR (``imu_source: vnymr``): the gyro's rates as sent, nothing derived."""
    dt, att = 0.01, _attitudes(10, 0.01)
    parser, recs = VectorNavParser(), []
    for k, (line, (roll, pitch, heading)) in enumerate(zip(_vnins_lines(att, dt), att)):
        ymr = encode_vnymr(heading, pitch, roll, 0, 0, 0, 0.1, -0.2, -9.8, 0.3, 0.2, 0.1)
        recs += parser.feed(line + ymr, 1000.0 + dt * k)
    asm = InsAssembler('vectornav', _stamp)
    rows, _, _ = asm.rows(recs)
    assert len(rows) == 10 and all(r[10] == 1 for r in rows)
    np.testing.assert_allclose([r[4:7] for r in rows], np.tile([0.3, 0.2, 0.1], (10, 1)), atol=1e-6)
    assert asm.extra['rates_from_attitude'] == 0 and asm.extra['rates_unknown'] == 0


def test_the_step_is_the_devices_not_the_hosts() -> None:
    """Host stamps carry the read's latency (receive stamping, or a sample clock that has not
    yet seen a quick arrival): 0.1-5 ms of jitter on a 10-ms step made rates 2-10x too large
    (20 rad/s for 0.2, review of this change). The device's own sample times make the step:
    the rates are those of quiet reads, to the sentences' 0.001 deg."""
    dt, n = 0.01, 300
    att = _attitudes(n, dt)
    rng = np.random.default_rng(3)
    latency = rng.exponential(0.002, n) + np.where(rng.uniform(size=n) < 0.05, 0.03, 0.0)  # stalls
    for stamping in ('receive', 'sample_clock'):
        stamp = (lambda c, ts, rx: int(round(rx * 1e9))) if stamping == 'receive' else _stamp
        asm = InsAssembler('vectornav', stamp, imu_source='vnins')
        rows, _, _ = asm.rows(_vnins_records(att, dt, latency=latency))
        a = _columns(rows)
        steps = np.diff(a['t_ns']) / 1e9
        assert steps.min() < 0.5 * dt or stamping == 'sample_clock', steps.min()  # the jitter is there
        got = np.c_[a['p'], a['q'], a['r']][2:]
        assert (a['known_rates'][2:] == RATES_FROM_ATTITUDE).all()
        assert np.abs(got - OMEGA).max() < 4e-3, stamping


def test_a_device_time_that_jumps_repeats_or_goes_back_gives_no_rate() -> None:
    """The right rotation over the wrong time is a wrong rate (an audit of this change: a clock
    jump of 0.22 s made it 23x too small, one sample's time 0.1 s off 11x, a time field repeated
    every other sample halved it, all marked known)."""
    dt, att = 0.01, _attitudes(12, 0.01)
    t = 200000.0 + dt * np.arange(12)

    def run(times, angles=att):
        r = RatesFromAttitude({})
        return [r.step(float(x), *a) for x, a in zip(times, angles)], r.counters

    got, c = run(t)
    assert got[:2] == [None, None] and all(g is not None for g in got[2:])
    np.testing.assert_allclose(got[5], OMEGA, atol=1e-9)
    # a jump of the clock ahead: the step unlike the one before, and the one after it
    jumped = t + np.where(np.arange(12) >= 6, 0.21, 0.0)
    got, _ = run(jumped)
    assert [g is None for g in got] == [True, True] + [False] * 4 + [True, True] + [False] * 4
    # one sample's time 0.1 s off
    off = t.copy()
    off[6] += 0.1
    got, _ = run(off)
    assert all(got[k] is None for k in (6, 7, 8)) and got[9] is not None
    np.testing.assert_allclose(got[9], OMEGA, atol=1e-9)
    # a time field coarser than the samples (each time twice): the first of each time kept,
    # the rate over the right interval, not half of it
    coarse = 200000.0 + 0.02 * (np.arange(12) // 2)
    got, c = run(coarse)
    rates = [g for g in got if g is not None]
    assert len(rates) >= 4 and np.allclose(rates, OMEGA, atol=1e-9), rates
    # back in time (a week's rollover): unknown, and the series starts again
    back = np.r_[t[:6], t[6:] - 604800.0]
    got, _ = run(back)
    assert all(got[k] is None for k in (6, 7)) and got[8] is not None
    # an attitude that jumps (a heading re-alignment of 10 deg in one step): beyond any body rate
    jump = att.copy()
    jump[6:, 2] += np.radians(10.0)
    got, c = run(t, jump)
    assert got[6] is None and c['rates_out_of_range'] == 1
    assert all(g is None or np.all(np.abs(g) <= 10.0) for g in got)


def test_import_of_a_capture_without_vnymr_gives_the_attitude_and_its_rates(tmp_path) -> None:
    """``windcomp import serial-capture --format vectornav`` of a VectorNav sending $VNINS alone
    (the driver's ``imu_source: vnins``): its attitude, with the rates of its series, as the
    driver publishes them; before, no /ins/imu at all."""
    dt, n = 0.01, 50
    path = tmp_path / 'vnins.log'
    path.write_bytes(b''.join(_vnins_lines(_attitudes(n, dt), dt)))
    import_serial_capture(str(path), str(tmp_path / 'bag'), 'vectornav')
    imu = read_bag(tmp_path / 'bag')['/ins/imu']
    assert len(imu['stamp_ns']) == n
    assert list(np.flatnonzero(imu['angular_velocity_covariance'][:, 0] == -1.0)) == [0, 1]
    back = columns_to_streams({'/ins/imu': imu})['attitude']
    got = np.c_[back['p'], back['q'], back['r']][2:]
    assert np.abs(got - OMEGA).max() < 4e-3 and np.isnan(back['p'][:2]).all()
