"""`process` pairs inputs by header stamp and never turns an impossible value into a valid
wind (issue 18). The reference is the same flight processed from its clean recording: every
sample a fault does not touch is bit-identical to it; those it touches are NaN and flagged."""

from __future__ import annotations

import numpy as np
import pytest

from msgs_adapters.convert import PROBE_TOPICS, columns_to_streams
from wind_node.analysis.processing import process_recording
from wind_node.io.bag import BagWriter, read_bag
from wind_node.io.config import load_config
from wind_node.physics import estimator as est
from wind_node.physics.pipeline import estimate_streams

KEYS = ('twist.twist.linear.x', 'twist.twist.linear.y', 'twist.twist.linear.z')


def _rewrite(src, out, edit):
    """A copy of recording ``src`` with ``edit(topic, columns)`` applied (columns incl.
    log_time_ns), topics written one after another."""
    data = read_bag(src)
    with BagWriter(out, chunk_seconds=0.5) as w:
        for topic, cols in data.items():
            cols = edit(topic, dict(cols))
            if cols is not None:
                w.write_columns(topic, cols)


def _wind(bag):
    cols = read_bag(bag, ['/wind'])['/wind']
    return cols['stamp_ns'], np.stack([cols[k] for k in KEYS], axis=1)


@pytest.fixture(scope='module')
def reference(small_flight, tmp_path_factory):
    res, rec, inst_file = small_flight
    inst = load_config(inst_file)
    out = tmp_path_factory.mktemp('ref') / 'out'
    summary = process_recording(str(rec), inst, str(out), window_s=2.0)
    return inst, summary, _wind(out)


@pytest.mark.parametrize('how', ['stamps +5 s', 'receive-time jitter per topic'])
def test_pairing_by_stamp_whatever_the_log_time(small_flight, reference, tmp_path, how):
    res, rec, inst_file = small_flight
    inst, ref_summary, (t_ref, w_ref) = reference
    rng = np.random.default_rng(5)

    def edit(topic, cols):
        n = len(cols['stamp_ns'])
        if how == 'stamps +5 s':
            cols['log_time_ns'] = cols['stamp_ns'] - 5_000_000_000
        else:  # each message logged 0..300 ms after its stamp, in a topic's own way
            cols['log_time_ns'] = cols['stamp_ns'] + rng.integers(0, 300_000_000, n)
        return cols

    shifted = tmp_path / 'shifted'
    _rewrite(rec, shifted, edit)
    out = tmp_path / 'out'
    summary = process_recording(str(shifted), inst, str(out), window_s=2.0)
    assert summary['samples'] == ref_summary['samples'] == len(t_ref)
    t, w = _wind(out)
    order = np.argsort(t, kind='stable')
    np.testing.assert_array_equal(t[order], t_ref)
    assert w[order].tobytes() == w_ref.tobytes()
    assert summary['inputs'] == ref_summary['inputs']


def test_a_scan_missing_a_port_is_nan_and_counted(small_flight, reference, tmp_path):
    res, rec, inst_file = small_flight
    inst, ref_summary, (t_ref, w_ref) = reference
    stamps = read_bag(rec, ['/probe/alpha_pressure'])['/probe/alpha_pressure']['stamp_ns']
    gone = stamps[500]

    def edit(topic, cols):
        if topic == '/probe/alpha_pressure':  # one message lost on one port
            keep = cols['stamp_ns'] != gone
            cols = {k: (v if isinstance(v, str) else v[keep]) for k, v in cols.items()}
        return cols

    holed = tmp_path / 'holed'
    _rewrite(rec, holed, edit)
    out = tmp_path / 'out'
    summary = process_recording(str(holed), inst, str(out), window_s=2.0)
    assert summary['inputs'].get('probe scans missing a port') == 1
    t, w = _wind(out)
    np.testing.assert_array_equal(t, t_ref)
    hit = t == gone - int(round(inst.pressure_delay_s * 1e9))
    assert hit.sum() == 1 and np.isnan(w[hit]).all()
    assert w[~hit].tobytes() == w_ref[~hit].tobytes()  # nothing shifted onto other scans
    assert summary['flags'].get('nan_input', 0) == 1 + ref_summary['flags'].get('nan_input', 0)


def test_duplicate_stamps_with_a_missing_port_pair_by_occurrence():
    """Two scans share a stamp and the second lacks dp_beta: the first keeps all four of its
    values, the second is NaN on dp_beta only (not the first's values moved)."""
    from msgs_adapters.convert import probe_stream

    t = np.array([10, 20, 20, 30], np.int64)
    cols = {
        topic: {'stamp_ns': t, 'fluid_pressure': np.arange(4.0) + 10 * i}
        for i, topic in enumerate(PROBE_TOPICS)
    }
    beta = '/probe/beta_pressure'
    cols[beta] = {'stamp_ns': t[[0, 1, 3]], 'fluid_pressure': np.array([30.0, 31.0, 33.0])}
    probe, missing = probe_stream(cols)
    assert missing == 1
    np.testing.assert_array_equal(probe['t_ns'], t)
    np.testing.assert_array_equal(probe['p_si'], [0, 1, 2, 3])
    np.testing.assert_array_equal(probe['dp_beta'], [30, 31, np.nan, 33])


def _estimate(columns, inst):
    counts = {}
    streams = columns_to_streams(columns, counts)
    return estimate_streams(streams, inst, None), counts


@pytest.mark.parametrize('fault', ['T_total -999 C', 'body rate 100 rad/s', 'latitude 999'])
def test_impossible_values_are_rejected_not_interpolated(small_flight, reference, fault):
    res, rec, inst_file = small_flight
    inst = reference[0]
    clean = read_bag(rec)
    air_ref, counts_ref = _estimate(clean, inst)
    bad = {t: dict(c) for t, c in clean.items()}
    if fault.startswith('T_total'):
        topic, col, value, limit_name = '/air/total_temperature', 'temperature', -999.0, 'T_total'
    elif fault.startswith('body'):
        topic, col, value, limit_name = '/ins/imu', 'angular_velocity.x', 100.0, 'p'
    else:
        topic, col, value, limit_name = '/ins/fix', 'latitude', 999.0, 'lat'
    k = len(bad[topic]['stamp_ns']) // 2
    bad[topic][col] = bad[topic][col].copy()
    bad[topic][col][k] = value
    air, counts = _estimate(bad, inst)
    assert counts == {**counts_ref, f'rejected {limit_name}': counts_ref.get(f'rejected {limit_name}', 0) + 1}
    ts = bad[topic]['stamp_ns'] / 1e9
    # the outputs whose interpolation would have used sample k: between its neighbours
    touched = (air['t'] > ts[k - 1]) & (air['t'] < ts[k + 1])
    if fault.startswith('latitude'):  # position feeds no wind: nothing touched at all
        assert air['u'].tobytes() == air_ref['u'].tobytes()
        return
    assert touched.sum() > 0
    assert np.isnan(air['u'][touched]).all()  # no wind from an interpolated impossible value
    if fault.startswith('T_total'):
        assert np.isnan(air['tas'][touched]).all()
    assert np.all(air['flags'][touched] & est.NAN_BITS)
    for key in ('u', 'v', 'w', 'tas'):  # every other sample is the clean run's (to rounding: a
        # block holding a NaN may take the estimator's other backend)
        np.testing.assert_allclose(
            air[key][~touched], air_ref[key][~touched], rtol=1e-12, atol=1e-12, err_msg=key
        )
        assert not np.isnan(air[key][~touched]).any() or np.array_equal(
            np.isnan(air[key][~touched]), np.isnan(air_ref[key][~touched])
        )
