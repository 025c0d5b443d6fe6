"""Alignment: analytic interpolation cases, and the one-scan path (Python floats, used by the live
node) against the array path, bit for bit, on windows that exercise every branch."""

import math

import numpy as np
import pytest

from wind_node.physics import estimator as est
from wind_node.physics.alignment import align_stream, align_stream_one
from wind_node.physics.installation import Installation

INST = Installation(pressure_delay_s=0.004, heading_offset_deg=0.3, ins_max_gap_s=0.05, slow_max_gap_s=1.5)


def test_linear_interpolation_and_gap_rule_analytic():
    s = {'t': np.array([0.0, 0.01, 0.2]), 'x': np.array([1.0, 2.0, 3.0])}
    for t, want, ok in (
        (0.0025, 1.25, True),
        (0.01, 2.0, True),
        (0.1, math.nan, False),
        (-0.001, math.nan, False),
        (0.3, math.nan, False),
        (0.2, 3.0, True),
    ):
        one, valid = align_stream_one(t, s, ('x',), 0.05)
        arr, valid_a = align_stream(np.array([t]), s, ('x',), 0.05)
        assert valid is ok and bool(valid_a[0]) is ok
        if ok:
            assert one['x'] == pytest.approx(want, abs=1e-15)
        else:
            assert math.isnan(one['x']) and math.isnan(arr['x'][0])


def test_exact_hit_is_the_sample_itself_whatever_its_neighbours():
    """A target on a sample takes that sample's value: a NaN (or inf) neighbour does not spoil
    it, so the live node (which may not have the next sample yet) and the batch agree."""
    s = {'t': np.array([0.0, 0.01, 0.02]), 'x': np.array([np.nan, 2.0, np.inf])}
    one, ok = align_stream_one(0.01, s, ('x',), 0.05)
    arr, ok_a = align_stream(np.array([0.01, 0.005]), s, ('x',), 0.05)
    assert ok and ok_a.all()
    assert one['x'] == 2.0 and arr['x'][0] == 2.0
    assert math.isnan(arr['x'][1])  # between the NaN and 2.0: NaN, never invented
    only_left = {'t': np.array([0.0, 0.01]), 'x': np.array([np.nan, 2.0])}
    assert align_stream_one(0.01, only_left, ('x',), 0.05)[0]['x'] == 2.0


def test_heading_interpolates_across_north():
    s = {'t': np.array([0.0, 0.01]), 'h': np.array([2 * math.pi - 0.01, 0.01])}
    one, ok = align_stream_one(0.005, s, ('h',), 0.05, unwrap=('h',))
    assert ok and min(one['h'], 2 * math.pi - one['h']) < 1e-12  # north, not south


def _same(a, b):
    return (math.isnan(a) and math.isnan(b)) or a == b


def _random_streams(rng, t):
    def win(names, dt, wrap=False):
        m = int(rng.integers(0, 4))
        t0 = t - rng.uniform(0, dt)
        ts = t0 + dt * np.arange(m) + (rng.uniform(0, dt) if rng.random() < 0.2 else 0.0)
        if m and rng.random() < 0.15:
            ts[int(rng.integers(0, m))] = t  # an exact hit
        if m > 1 and rng.random() < 0.15:
            ts[-1] = ts[-1] + rng.uniform(0.05, 0.2)  # a gap beyond the limit
        d = {'t': ts}
        for k in names:
            v = rng.normal(0, 1, m)
            if k in ('heading', 'roll'):
                v = np.mod(v * 3.5, 2 * math.pi) if wrap else v
            elif m and rng.random() < 0.1:
                v[int(rng.integers(0, m))] = np.nan
            d[k] = v
        return d

    return {
        'attitude': win(('roll', 'pitch', 'heading', 'p', 'q', 'r'), 0.01, wrap=True),
        'velocity': win(('v_n', 'v_e', 'v_d'), 0.01),
        'temperature': win(('T_total',), 0.01),
        'humidity': win(('rh',), 1.0),
        'fix': win(('alt', 'lat', 'lon'), 0.2),
    }


def test_one_scan_path_equals_array_path_bit_for_bit():
    rng = np.random.default_rng(3)
    scalar_used = 0
    for _ in range(3000):
        stamp = 1000.0 + rng.uniform(0, 1)
        streams = _random_streams(rng, stamp - INST.pressure_delay_s)
        one_probe = {
            't': np.array([stamp]),
            't_ns': np.array([int(stamp * 1e9)]),
            'p_si': np.array([8e4]),
            'q_ci': np.array([2e3]),
            'dp_alpha': np.array([1.0]),
            'dp_beta': np.array([-1.0]),
        }
        # the array path: the same scan followed by a far one (sample 0 is unaffected)
        two = {k: np.concatenate((v, v + (1e6 if k == 't' else 0))) for k, v in one_probe.items()}
        a1 = est.align({**streams, 'probe': one_probe}, INST)
        a2 = est.align({**streams, 'probe': two}, INST)
        # the live node hands the windows over as lists of floats: the same numbers
        lists = {name: {k: v.tolist() for k, v in st.items()} for name, st in streams.items()}
        a1l = est.align({**lists, 'probe': one_probe}, INST)
        for k in a1:
            assert _same(float(a1[k][0]), float(a1l[k][0])), (k, a1[k][0], a1l[k][0])
        scalar_used += est._align_streams_one(float(stamp - INST.pressure_delay_s), streams, INST) is not None
        assert set(a1) == set(a2)
        for k in a1:
            assert a1[k].shape == (1,)
            if k == 'flags':
                assert int(a1[k][0]) == int(a2[k][0])
            elif k == 't_ns':
                assert int(a1[k][0]) == int(a2[k][0])
            else:
                assert _same(float(a1[k][0]), float(a2[k][0])), (k, a1[k][0], a2[k][0])
    assert scalar_used > 1500  # most windows are clean: the scalar path was exercised


def test_unclean_window_falls_back_to_the_array_path():
    s = {'t': np.array([0.0, 0.0, 0.01]), 'x': np.array([1.0, 5.0, 2.0])}  # duplicate stamp
    assert align_stream_one(0.005, s, ('x',), 0.05) is None
    s = {'t': np.array([0.0, 0.01]), 'h': np.array([np.nan, 1.0])}
    assert align_stream_one(0.005, s, ('h',), 0.05, unwrap=('h',)) is None


# ---------------------------------------------------------------------------------------------
# The compiled one-scan path (estimator.estimate_scan: kernel.scan on the live node's history
# rows) against the array path: alignment bit for bit, outputs equal to the kernel's.


def _rows(stream, names):
    """A stream as the live node's history keeps it: sorted unique stamps, rows t + names."""
    t = np.asarray(stream['t'], dtype=float)
    order = np.argsort(t, kind='stable')
    keep = np.ones(len(t), bool)
    keep[1:] = t[order][1:] != t[order][:-1]
    idx = order[keep]
    cols = [t[idx]] + [np.asarray(stream[k], dtype=float)[idx] for k in names]
    extra = np.full(len(idx), 7.0)  # a column the alignment does not use, after the lead rows
    rows = np.ascontiguousarray(np.vstack(cols + [extra])) if len(idx) else np.zeros((len(cols) + 1, 1))
    return rows, len(idx), {'t': t[idx], **{k: c for k, c in zip(names, cols[1:])}}


def _window(stream, t):
    """wind_node.live.scheduler.History.window(t, t): the last sample at or before t to the first
    at or after it."""
    ts = stream['t']
    lo = max(0, int(ts.searchsorted(t, 'right')) - 1)
    hi = min(len(ts), int(ts.searchsorted(t, 'left')) + 1)
    return {k: v[lo:hi] for k, v in stream.items()}


def test_compiled_scan_equals_align_and_estimator():
    from wind_node.physics import kernel

    if kernel.warm_up() is None:
        pytest.skip(f'numba kernel unavailable: {kernel.unavailable_reason()}')
    rng = np.random.default_rng(11)
    taken = unclean = 0
    for _ in range(3000):
        stamp_ns = int(1.7e18) + int(rng.integers(0, 10**9))
        stamp = stamp_ns / 1e9
        streams = _random_streams(rng, stamp - INST.pressure_delay_s)
        att = streams['attitude']
        if len(att['t']) and rng.random() < 0.1:  # a NaN angle: both one-scan paths refuse it
            att['heading' if rng.random() < 0.5 else 'roll'][int(rng.integers(0, len(att['t'])))] = np.nan
        hist, clean = {}, {}
        for name, names, _gap, _unwrap in est.ALIGNED_STREAMS:
            rows, n, st = _rows(streams[name], names)
            if rng.random() < 0.05:
                continue  # a stream never heard of
            hist[name] = (rows, n)
            clean[name] = st
        probe = (8e4 + rng.normal(0, 100), 2e3 + rng.normal(0, 50), rng.normal(0, 20), rng.normal(0, 20))
        got = est.estimate_scan(stamp_ns, probe, hist, INST)
        one_probe = {
            't': np.array([stamp_ns]) / 1e9,
            't_ns': np.array([stamp_ns]),
            **{k: np.array([v]) for k, v in zip(('p_si', 'q_ci', 'dp_alpha', 'dp_beta'), probe)},
        }
        # the reference: what the live node's Python path computes, align on the histories'
        # windows (unwrapping within the window, as the compiled scan does)
        t = float(one_probe['t'][0] - INST.pressure_delay_s)
        windows = {name: _window(st, t) for name, st in clean.items()}
        two = {
            k: np.concatenate((v, v + (10**15 if k == 't_ns' else 1e6 if k == 't' else 0)))
            for k, v in one_probe.items()
        }
        ref = est.align({**windows, 'probe': two}, INST)
        scalar = est._align_streams_one(t, windows, INST)
        if got is None:  # only where the float path refuses the window too (a NaN angle)
            assert scalar is None
            unclean += 1
            continue
        taken += 1
        aligned, air = got
        _same_first_sample(aligned, ref)
        _same_first_sample(
            air, est.estimate_aligned({k: v[:1] for k, v in ref.items()}, INST, backend='numba')
        )
    assert taken > 2500 and unclean > 10


def _same_first_sample(got, want):
    """Every column's first sample bit for bit (NaN as NaN), the integer ones as integers."""
    assert set(got) == set(want)
    for k in want:
        if k in ('flags', 't_ns'):
            assert int(got[k][0]) == int(want[k][0]), k
        else:
            assert _same(float(got[k][0]), float(want[k][0])), (k, got[k][0], want[k][0])


def test_a_rejected_sample_is_never_interpolated_across():
    """A value rejected where it entered (NaN, as msgs_adapters.convert leaves an impossible
    T_total or body rate) makes NaN every target whose interpolation would use it, in the array
    path, the one-scan path and the compiled twin (kernel._align_rows) alike; targets on the
    good samples keep their values."""
    from wind_node.physics import kernel

    ts = np.array([0.0, 0.01, 0.02, 0.03])
    x = np.array([1.0, 2.0, np.nan, 4.0])
    s = {'t': ts, 'x': x}
    targets = np.array([0.005, 0.01, 0.015, 0.02, 0.025, 0.03])
    want = [1.5, 2.0, np.nan, np.nan, np.nan, 4.0]
    arr, ok = align_stream(targets, s, ('x',), 0.05)
    assert ok.all()  # the gap rule holds; the NaN makes the estimator flag nan_input
    H = np.vstack([ts, x])
    for t, w, a in zip(targets, want, arr['x']):
        one, _ = align_stream_one(float(t), s, ('x',), 0.05)
        A = np.zeros((1, 1))
        kernel._align_rows(float(t), H, 4, 1, np.zeros(1, np.bool_), 0.05, A, 0)
        for got in (a, one['x'], A[0, 0]):
            assert _same(got, w), (t, got, w)


# ---------------------------------------------------------------------------------------------
# The compiled batch alignment (kernel.align_batch, estimator.align(backend='numba')) against the
# array path (alignment.align_stream), bit for bit: unsorted, duplicated and NaN stamps in the
# probe and in every stream, NaN and inf values, angles that wrap, gaps, exact hits, empty and
# missing streams.


def _batch_case(rng):
    m = int(rng.integers(2, 60))
    t0 = 1000.0
    stamps = t0 + np.sort(rng.uniform(0, 1, m))
    if rng.random() < 0.3:
        stamps = rng.permutation(stamps)  # out-of-order probe scans
    if rng.random() < 0.2:
        stamps[int(rng.integers(0, m))] = np.nan
    if rng.random() < 0.2:
        stamps[1] = stamps[0]
    probe = {
        't': stamps,
        'p_si': rng.uniform(7e4, 9e4, m),
        'q_ci': rng.uniform(1e3, 3e3, m),
        'dp_alpha': rng.normal(0, 1, m),
        'dp_beta': rng.normal(0, 1, m),
    }

    def stream(names, dt, angles=(), like=None):
        k = int(rng.integers(0, 40)) if like is None else len(like['t'])
        ts = t0 - 0.1 + np.cumsum(rng.uniform(0, 2 * dt, k))
        if like is not None:  # stamped as another stream (one walk for both in align_batch)
            d = {'t': like['t'].copy(), **{name: rng.normal(0, 1, k) for name in names}}
            if k and rng.random() < 0.3:
                d[names[0]][int(rng.integers(0, k))] = np.nan
            return d
        if k and rng.random() < 0.3:
            ts = rng.permutation(ts)
        if k > 2 and rng.random() < 0.2:
            ts[2] = ts[1]
        if k and rng.random() < 0.2:
            ts[int(rng.integers(0, k))] = np.nan
        if k and rng.random() < 0.3:  # an exact hit on a target
            ts[int(rng.integers(0, k))] = stamps[int(rng.integers(0, m))] - INST.pressure_delay_s
        d = {'t': ts}
        for name in names:
            v = rng.normal(0, 1, k)
            if name in angles:  # a wrapped path, or jumps of several turns
                walk = np.mod(np.cumsum(rng.normal(0, 2.0, k)), 2 * np.pi)
                v = walk if rng.random() < 0.7 else rng.normal(0, 40, k)
            if k and rng.random() < 0.2:
                v[int(rng.integers(0, k))] = np.nan
            if k and rng.random() < 0.05:
                v[int(rng.integers(0, k))] = np.inf
            d[name] = v
        return d if rng.random() > 0.05 else None

    att = stream(('roll', 'pitch', 'heading', 'p', 'q', 'r'), 0.02, ('roll', 'heading'))
    tem = stream(('T_total',), 0.02)
    shared = rng.random() < 0.5
    streams = {
        'probe': probe,
        'attitude': att,
        'velocity': stream(('v_n', 'v_e', 'v_d'), 0.02, like=att if shared and att else None),
        'temperature': tem,
        'humidity': stream(('rh',), 0.5, like=tem if shared and tem else None),
        'fix': stream(('alt', 'lat', 'lon'), 0.3),
    }
    return {k: v for k, v in streams.items() if v is not None}


def test_compiled_batch_alignment_equals_array_path_bit_for_bit():
    from wind_node.physics import kernel

    if kernel.warm_up() is None:
        pytest.skip(f'numba kernel unavailable: {kernel.unavailable_reason()}')
    rng = np.random.default_rng(5)
    for _ in range(400):
        streams = _batch_case(rng)
        with np.errstate(all='ignore'):
            want = est.align(streams, INST, backend='numpy')
            got = est.align(streams, INST, backend='numba')
        assert list(got) == list(want)  # the same keys in the same order
        for k in want:
            assert got[k].dtype == want[k].dtype and got[k].shape == want[k].shape, k
            if got[k].dtype.kind != 'f':
                assert np.array_equal(got[k], want[k]), k
                continue
            # bit for bit: the same numbers, the same signs of zero, NaN where NaN (a NaN's sign
            # bit is not a value: numpy's and the compiled code's differ)
            nan = np.isnan(want[k])
            assert np.array_equal(np.isnan(got[k]), nan), (k, want[k], got[k])
            assert np.array_equal(got[k].view(np.int64)[~nan], want[k].view(np.int64)[~nan]), (
                k,
                want[k],
                got[k],
            )


def test_compiled_mod_2pi_is_numpys_mod():
    """kernel._mod_2pi (a remainder by fma, the exact % where it is not sure) against numpy.mod,
    at the edges, the multiples of 2 pi and the signs of zero."""
    from wind_node.physics import kernel

    if kernel.warm_up() is None:
        pytest.skip(f'numba kernel unavailable: {kernel.unavailable_reason()}')
    two_pi = 2 * np.pi
    edges = [0.0, -0.0, two_pi, -two_pi, 2 * two_pi, -2 * two_pi, np.pi, -np.pi, 1e-300, -1e-300, 5e-324]
    edges += [
        np.nextafter(x, d) for x in (two_pi, -two_pi, 2 * two_pi, -2 * two_pi) for d in (0.0, 50.0, -50.0)
    ]
    rand = np.random.default_rng(0).uniform(-20, 20, 2000)
    # the remainder by k = floor(x / 2 pi) and one rounding: next to the multiples of 2 pi a k
    # off by one, and values of every size
    turns = np.arange(-1000, 1001) * two_pi
    near = np.concatenate([turns, np.nextafter(turns, np.inf), np.nextafter(turns, -np.inf)])
    sizes = np.random.default_rng(1).normal(0, 1, 3000) * 10.0 ** np.random.default_rng(2).integers(
        -20, 20, 3000
    )
    xs = np.concatenate([edges, [np.nan, np.inf, -np.inf, 1e20, -1e20], rand, near, sizes])
    with np.errstate(invalid='ignore'):
        want = np.mod(xs, two_pi)
    got = np.array([kernel._mod_2pi(float(x)) for x in xs])
    nan = np.isnan(want)
    assert np.array_equal(np.isnan(got), nan)
    assert np.array_equal(got.view(np.int64)[~nan], want.view(np.int64)[~nan])  # signs of zero too


def _long_case(rng):
    """A recording's streams over several walk chunks: the INS 3 ms after each probe scan (the
    regular chunks), with dropped samples, a gap, an exact hit and out-of-order scans in some
    chunks (the gathered ones), a heading over many turns both ways, humidity every 10th."""
    m = int(rng.integers(3000, 6000))
    stamps = 500.0 + np.arange(m) * 0.01
    probe = {'t': stamps.copy(), **{k: rng.normal(0, 1, m) for k in ('p_si', 'q_ci', 'dp_alpha', 'dp_beta')}}
    if rng.random() < 0.5:
        i = int(rng.integers(0, m - 10))
        probe['t'][i : i + 3] = probe['t'][i : i + 3][::-1]  # out of order
    ti = stamps + 0.003 - INST.pressure_delay_s
    keep = rng.random(m) > (0.02 if rng.random() < 0.5 else 0.0)
    g = int(rng.integers(0, m - 200))
    keep[g : g + int(rng.integers(0, 60))] = False  # a gap
    ti = ti[keep]
    if rng.random() < 0.5:
        ti[int(rng.integers(0, ti.size))] = stamps[int(rng.integers(0, m))] - INST.pressure_delay_s
        ti = np.sort(ti)
    k = ti.size
    turns = np.cumsum(rng.normal(0, 0.05, k)) + rng.choice([0.0, 1.0, -1.0]) * np.linspace(0, 40 * np.pi, k)
    att = {
        't': ti,
        # a roll that crosses 0 (wrapped to [0, 2 pi): unwrapped) or one that never steps by pi
        'roll': np.mod(rng.normal(0, 0.3, k) + 2 * np.pi * rng.integers(-3, 4), 2 * np.pi)
        if rng.random() < 0.5
        else rng.normal(0, 0.3, k),
        'pitch': rng.normal(0, 0.1, k),
        'heading': np.mod(turns, 2 * np.pi),
        **{c: rng.normal(0, 0.05, k) for c in ('p', 'q', 'r')},
    }
    if rng.random() < 0.3:
        att['heading'][int(rng.integers(0, k))] = np.nan
    vel = {
        't': ti.copy() if rng.random() < 0.7 else ti + 0.001,
        **{c: rng.normal(0, 50, k) for c in ('v_n', 'v_e', 'v_d')},
    }
    slow = stamps[::10] + 0.002
    return {
        'probe': probe,
        'attitude': att,
        'velocity': vel,
        'temperature': {'t': slow, 'T_total': rng.uniform(260, 300, slow.size)},
        'humidity': {'t': slow, 'rh': rng.uniform(0, 1, slow.size)},
    }


def test_compiled_batch_alignment_over_many_chunks_bit_for_bit():
    """kernel.align_batch's chunks (unit-stride loads where a chunk's targets fall between
    consecutive samples, gathers elsewhere; angles by selects, the exact % where unsure) against
    the array path on recordings longer than several chunks."""
    from wind_node.physics import kernel

    if kernel.warm_up() is None:
        pytest.skip(f'numba kernel unavailable: {kernel.unavailable_reason()}')
    rng = np.random.default_rng(11)
    for _ in range(20):
        streams = _long_case(rng)
        assert streams['probe']['t'].size > 2 * kernel.WALK_CHUNK
        with np.errstate(all='ignore'):
            want = est.align(streams, INST, backend='numpy')
            got = est.align(streams, INST, backend='numba')
        for k in want:
            if want[k].dtype.kind != 'f':
                assert np.array_equal(got[k], want[k]), k
                continue
            nan = np.isnan(want[k])
            assert np.array_equal(np.isnan(got[k]), nan), k
            assert np.array_equal(got[k].view(np.int64)[~nan], want[k].view(np.int64)[~nan]), k


def test_compiled_batch_alignment_takes_read_only_and_strided_columns_without_a_new_compile():
    """Columns as a bag decoder may hand them (read-only views of a buffer, float32, strided):
    the same numbers as the array path, and no compile beyond the warm-up's types."""
    from wind_node.physics import kernel

    if kernel.warm_up() is None:
        pytest.skip(f'numba kernel unavailable: {kernel.unavailable_reason()}')
    streams = _long_case(np.random.default_rng(12))
    odd = {}
    for name, st in streams.items():
        d = {}
        for k, v in st.items():
            if k == 't' or name == 'probe':
                d[k] = v
            elif k in ('pitch', 'v_e'):
                d[k] = np.repeat(v, 2)[::2]  # strided
            else:
                ro = np.frombuffer(np.ascontiguousarray(v).tobytes(), dtype=float)
                assert not ro.flags.writeable
                d[k] = ro
        odd[name] = d
    before = len(kernel.align_batch.signatures)
    with np.errstate(all='ignore'):
        want = est.align(streams, INST, backend='numpy')
        got = est.align(odd, INST, backend='numba')
    assert len(kernel.align_batch.signatures) == before
    for k in want:
        if want[k].dtype.kind != 'f':
            assert np.array_equal(got[k], want[k]), k
            continue
        nan = np.isnan(want[k])
        assert np.array_equal(got[k].view(np.int64)[~nan], want[k].view(np.int64)[~nan]), k
