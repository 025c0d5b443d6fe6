"""Body rates of an INS that gives none (VectorNav ``vnins``, NMEA PASHR, NovAtel INSPVA, the
AIMMS-20 as the INS), from its own attitude series: the driver's assembly turns consecutive
attitude samples into the rotation of the step (``ins_assembly.RatesFromAttitude``). Checked
against attitudes that scipy turns by known constant body rates and writes as the devices'
sentences (VectorNav angles to 0.001 deg), against the messages' REP-145 marks, and against
the simulator's truth through the whole estimator (tests/physics/test_wind_covariance_coverage)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
from scipy.spatial.transform import Rotation

from msgs_adapters.convert import columns_to_streams
from wind_node.io.parsers.aimms_topics import state_columns, state_rates
from wind_node.io.parsers.ins_assembly import (
    ATTITUDE_COLUMNS,
    RATES_FROM_ATTITUDE,
    RATES_UNKNOWN,
    InsAssembler,
    RatesFromAttitude,
    ins_message_columns,
)
from wind_node.io.parsers.vectornav import VectorNavParser, encode_vnins

OMEGA = np.array([0.12, -0.05, 0.08])  # body FRD rad/s: rolling right, nose down, turning right


def _attitudes(n: int, dt: float) -> np.ndarray:
    """(n, 3) roll, pitch, heading (rad) of a body turned by OMEGA from a banked, pitched start
    heading across north."""
    r0 = Rotation.from_euler('ZYX', [math.radians(355.0), 0.05, 0.3])
    steps = [r0 * Rotation.from_rotvec(OMEGA * dt * k) for k in range(n)]
    return np.array([s.as_euler('ZYX')[::-1] for s in steps])


def _stamp(clock, t_sample, t_rx):
    return int(round((t_rx if clock is None else clock.stamp(t_sample, t_rx)) * 1e9))


def _vnins_records(att: np.ndarray, dt: float, skip: range = range(0)) -> list:
    parser, out = VectorNavParser(), []
    for k, (roll, pitch, heading) in enumerate(att):
        if k in skip:
            continue
        line = encode_vnins(
            200000.0 + dt * k, 2400, 2, heading, pitch, roll, 48.1, 11.3, 600.0, 60.0, 0.0, 0.5
        )
        out += parser.feed(line, 1000.0 + dt * k)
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
    # unknown: the first sample and the one after the gap (a step longer than RATE_STEP_MAX_S)
    assert list(np.flatnonzero(known == RATES_UNKNOWN)) == [0, 60]
    assert (known[known != RATES_UNKNOWN] == RATES_FROM_ATTITUDE).all()
    assert asm.extra['rates_from_attitude'] == n - 30 - 2 and asm.extra['rates_unknown'] == 2
    got = np.c_[a['p'], a['q'], a['r']][known == RATES_FROM_ATTITUDE]
    # the angles are written to 0.001 deg: a step's rate to ~2e-3 rad/s
    assert np.abs(got - OMEGA).max() < 4e-3
    assert np.abs(got.mean(axis=0) - OMEGA).max() < 3e-4
    # the messages: rates carried (covariance 0), acceleration unknown (-1); unknown rates -1
    streams = {'attitude': {k: v for k, v in a.items() if k != 'known_rates'}}
    cols = ins_message_columns(streams, known, None)['/ins/imu']
    assert list(np.flatnonzero(cols['angular_velocity_covariance'][:, 0] == -1.0)) == [0, 60]
    assert (cols['linear_acceleration_covariance'][:, 0] == -1.0).all()
    back = columns_to_streams({'/ins/imu': cols})['attitude']
    assert np.isnan(back['p'][[0, 60]]).all() and np.isfinite(np.delete(back['p'], [0, 60])).all()
    np.testing.assert_allclose(back['r'][known == RATES_FROM_ATTITUDE], got[:, 2], atol=1e-12)


def test_reset_and_switched_off_leave_the_rates_unknown() -> None:
    dt = 0.01
    recs = _vnins_records(_attitudes(10, dt), dt)
    asm = InsAssembler('vectornav', _stamp, imu_source='vnins')
    first, _, _ = asm.rows(recs[:5])
    asm.reset()  # a reconnect: the next sample has no previous one
    second, _, _ = asm.rows(recs[5:])
    assert [r[10] for r in first + second] == [0, 2, 2, 2, 2, 0, 2, 2, 2, 2]
    off = InsAssembler('vectornav', _stamp, imu_source='vnins', rates_from_attitude=False)
    rows, _, _ = off.rows(recs)
    assert all(r[10] == RATES_UNKNOWN and r[4:7] == (0.0, 0.0, 0.0) for r in rows)
    assert 'rates_from_attitude' not in off.extra
    # a source that gives rates (VNYMR) keeps them: nothing derived
    assert InsAssembler('vectornav', _stamp).extra['rates_from_attitude'] == 0


def test_a_stamp_that_goes_back_gives_no_rate() -> None:
    r = RatesFromAttitude({})
    assert r.step(10_000_000, 0.0, 0.0, 0.0, True) is None
    assert r.step(20_000_000, 0.001, 0.0, 0.0, True) is not None
    assert r.step(15_000_000, 0.002, 0.0, 0.0, True) is None  # back in time
    assert r.step(15_000_000, 0.002, 0.0, 0.0, True) is None  # the same stamp
    assert r.counters == {'rates_from_attitude': 1, 'rates_unknown': 3}


def test_aimms_state_packets_get_the_rates_of_their_attitude() -> None:
    dt, n = 0.05, 40  # the AIMMS-20's state packets at up to 20 Hz
    att = _attitudes(n, dt)
    t_ns = (np.arange(n) * dt * 1e9).astype(np.int64) + 1_700_000_000_000_000_000
    states = [SimpleNamespace(roll=r, pitch=p, heading=h % (2 * math.pi)) for r, p, h in att]
    rates = state_rates(RatesFromAttitude({}), t_ns, states)
    assert rates[3][0] == RATES_UNKNOWN and (rates[3][1:] == RATES_FROM_ATTITUDE).all()
    np.testing.assert_allclose(np.c_[rates[0], rates[1], rates[2]][1:], np.tile(OMEGA, (n - 1, 1)), atol=1e-9)
    full = [
        SimpleNamespace(
            **vars(s), v_n=50.0, v_e=0.0, v_d=0.0, lat=48.0, lon=11.0, alt=500.0, tas=50.0, sideslip=0.0
        )
        for s in states
    ]
    imu = state_columns(t_ns, full, rates)['/ins/imu']
    assert list(np.flatnonzero(imu['angular_velocity_covariance'][:, 0] == -1.0)) == [0]
    assert (imu['linear_acceleration_covariance'][:, 0] == -1.0).all()
    back = columns_to_streams({'/ins/imu': imu})['attitude']
    np.testing.assert_allclose(back['q'][1:], OMEGA[1], atol=1e-9)
    # without rates (the old call): every sample unknown
    none = state_columns(t_ns, full)['/ins/imu']
    assert (none['angular_velocity_covariance'][:, 0] == -1.0).all()
