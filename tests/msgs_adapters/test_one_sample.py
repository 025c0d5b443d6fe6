"""msgs_adapters.one_sample and ros.FixedEncoder: the live path's payloads, byte for byte those of
the batch path (convert's columns through cdr.encode), with NaN, signed zeros and the INS
driver's unknown-rate marks; and decoded back by cdr to the values the contract defines."""

import math

import numpy as np
import pytest

from msgs_adapters import cdr
from msgs_adapters.convert import OUTPUT_TOPICS, PROBE_TOPICS, air_to_columns, streams_to_columns
from msgs_adapters.one_sample import FIX, IMU, VEL, ins_payloads, output_payloads, probe_payloads
from msgs_adapters.ros import FixedEncoder, fixed_encoder
from msgs_adapters.topics import topic_spec

T0 = 1_700_000_000 * 10**9


def _payloads(msgtype, cols, frame):
    p = cdr.encode(msgtype, cols, frame)
    buf = cdr.as_u8(p.buffer).tobytes()
    return [buf[o : o + n] for o, n in zip(p.offsets.tolist(), p.lengths.tolist())]


def _specials(rng, n):
    x = rng.normal(scale=50.0, size=n)
    x[::7] = np.nan
    x[3::11] = -0.0
    x[5::13] = 0.0
    return x


def _ins_records(n, seed):
    rng = np.random.default_rng(seed)
    t = T0 + np.arange(n, dtype=np.int64) * 10_000_000
    att = {
        't_ns': t.tolist(),
        'roll': rng.uniform(-1, 1, n).tolist(),
        'pitch': rng.uniform(-0.5, 0.5, n).tolist(),
        'heading': rng.uniform(0, 2 * math.pi, n).tolist(),
    }
    for k in ('p', 'q', 'r', 'a_x', 'a_y', 'a_z'):
        att[k] = _specials(rng, n).tolist()
    att['roll'][-1] = math.nan if n > 1 else att['roll'][-1]
    vel = {'t_ns': t.tolist(), **{k: _specials(rng, n).tolist() for k in ('v_n', 'v_e', 'v_d')}}
    fix = {
        't_ns': t.tolist(),
        'lat': rng.uniform(-90, 90, n).tolist(),
        'lon': rng.uniform(-180, 180, n).tolist(),
        'alt': _specials(rng, n).tolist(),
    }
    known = rng.integers(0, 3, n).tolist()  # ins_assembly: 0 unknown, 1 given, 2 from the attitude
    return att, vel, fix, known


@pytest.mark.parametrize('n', [1, 40])
def test_ins_payloads_are_those_of_the_batch_path(n):
    att, vel, fix, known = _ins_records(n, n)
    got = ins_payloads({IMU: att, VEL: vel, FIX: fix}, known_rates=known, known_vd=known)
    cols = streams_to_columns(
        {
            'attitude': {k: np.asarray(v) for k, v in att.items()},
            'velocity': {k: np.asarray(v) for k, v in vel.items()},
            'fix': {k: np.asarray(v) for k, v in fix.items()},
        }
    )
    unknown = np.asarray(known) == 0
    # the INS driver's mark of a source without body rates / vertical velocity (ins_node); rates
    # from the attitude series (2) are carried, the acceleration is still unknown
    for key, mark in (
        ('angular_velocity_covariance', unknown),
        ('linear_acceleration_covariance', np.asarray(known) != 1),
    ):
        c = np.array(cols[IMU][key], dtype=float)
        c[mark, 0] = -1.0
        cols[IMU][key] = c
    c = np.array(cols[VEL]['twist.covariance'], dtype=float)
    c[unknown, 14] = -1.0
    cols[VEL]['twist.covariance'] = c
    for topic in (IMU, VEL, FIX):
        spec = topic_spec(topic)
        assert got[topic] == _payloads(spec.msgtype, cols[topic], spec.frame_id), topic
    # and the contract's frames, decoded: ENU velocity, FLU rates, a unit quaternion
    dec = cdr.decode(topic_spec(VEL).msgtype, got[VEL])
    np.testing.assert_array_equal(dec['twist.twist.linear.x'], vel['v_e'])
    np.testing.assert_array_equal(dec['twist.twist.linear.z'], -np.asarray(vel['v_d']))
    imu = cdr.decode(topic_spec(IMU).msgtype, got[IMU])
    np.testing.assert_array_equal(imu['angular_velocity.y'], -np.asarray(att['q']))
    q = np.stack([imu[f'orientation.{c}'] for c in 'xyzw'])
    ok = np.isfinite(att['roll'])
    np.testing.assert_allclose(np.sum(q[:, ok] ** 2, axis=0), 1.0, rtol=1e-12)


def _air(n, seed, covariance=True):
    rng = np.random.default_rng(seed)
    keys = ['u', 'v', 'w', 'tas', 'alpha', 'beta', 'p_s', 'q_c', 'T_s', 'ua_x', 'ua_y', 'ua_z']
    if covariance:
        keys += [
            'var_u',
            'var_v',
            'var_w',
            'cov_uv',
            'cov_uw',
            'cov_vw',
            'var_ua_x',
            'var_ua_y',
            'var_ua_z',
            'cov_ua_xy',
            'cov_ua_xz',
            'cov_ua_yz',
        ]
    air = {k: _specials(rng, n) for k in keys}
    air['t_ns'] = T0 + np.arange(n, dtype=np.int64) * 10_000_000
    return air


@pytest.mark.parametrize('n,covariance', [(1, True), (5, True), (1, False)])
def test_output_payloads_are_those_of_the_batch_path(n, covariance):
    air = _air(n, 10 * n + covariance, covariance)
    got = output_payloads(air, OUTPUT_TOPICS)
    cols = air_to_columns(air)
    assert set(got) == set(OUTPUT_TOPICS)
    for topic in OUTPUT_TOPICS:
        spec = topic_spec(topic)
        assert got[topic] == _payloads(spec.msgtype, cols[topic], spec.frame_id), topic
    # a subset and another frame_id
    sub = output_payloads(air, ['/air_data/flow'], frames={'/air_data/flow': 'x'})
    assert list(sub) == ['/air_data/flow']
    assert sub['/air_data/flow'] == _payloads(
        topic_spec('/air_data/flow').msgtype, cols['/air_data/flow'], 'x'
    )


def test_fixed_encoder_refuses_variable_types_and_matches_cdr():
    with pytest.raises(ValueError):
        FixedEncoder('diagnostic_msgs/msg/DiagnosticArray', '')
    enc = fixed_encoder('sensor_msgs/msg/NavSatFix', 'a_longer_frame')
    vals = [-3, 65535, 1.5, -2.5, 3.25, *range(9), 2]
    cols = {
        'stamp_ns': np.array([T0 + 123]),
        'status.status': np.array([-3], np.int8),
        'status.service': np.array([65535], np.uint16),
        'latitude': np.array([1.5]),
        'longitude': np.array([-2.5]),
        'altitude': np.array([3.25]),
        'position_covariance': np.arange(9.0)[None, :],
        'position_covariance_type': np.array([2], np.uint8),
    }
    assert enc.encode(T0 + 123, vals) == _payloads('sensor_msgs/msg/NavSatFix', cols, 'a_longer_frame')[0]


@pytest.mark.parametrize('n', [1, 6])
def test_probe_payloads_are_those_of_the_batch_path(n):
    rng = np.random.default_rng(100 + n)
    t = (T0 + np.arange(n, dtype=np.int64) * 10_000_000).tolist()
    scan = {
        't_ns': t,
        **{k: _specials(rng, n).tolist() for k in PROBE_TOPICS.values()},
        'temperature': {'t_ns': t, 'T_total': (250 + _specials(rng, n)).tolist()},
        'humidity': {'t_ns': t, 'rh': rng.uniform(0, 1, n).tolist()},
    }
    topics = [*PROBE_TOPICS, '/air/total_temperature', '/air/relative_humidity']
    got = probe_payloads(scan, topics)
    cols = streams_to_columns(
        {
            'probe': {'t_ns': np.asarray(t), **{k: np.asarray(scan[k]) for k in PROBE_TOPICS.values()}},
            'temperature': {k: np.asarray(v) for k, v in scan['temperature'].items()},
            'humidity': {k: np.asarray(v) for k, v in scan['humidity'].items()},
        }
    )
    for topic in topics:
        spec = topic_spec(topic)
        assert got[topic] == _payloads(spec.msgtype, cols[topic], spec.frame_id), topic
    # deg C on the wire
    dec = cdr.decode(topic_spec('/air/total_temperature').msgtype, got['/air/total_temperature'])
    np.testing.assert_allclose(dec['temperature'], np.asarray(scan['temperature']['T_total']) - 273.15)
