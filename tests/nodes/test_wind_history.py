"""The wind node's stream history (rows of one 2-D array): order, duplicates, compaction and
growth against a sorted reference, and the row order the compiled one-scan path takes."""

import numpy as np

from wind_node.live.scheduler import SCAN_LEAD
from wind_node.live.scheduler import History as _History


def test_history_keeps_sorted_unique_recent_samples():
    rng = np.random.default_rng(5)
    h = _History(50, SCAN_LEAD['velocity'])
    kept = {}
    t_next = 0.0
    for _ in range(400):
        kind = rng.random()
        if kind < 0.7:  # one live sample in order
            t_next += 0.01
            ts = np.array([t_next])
        elif kind < 0.85:  # a batch in order
            ts = t_next + 0.01 * np.arange(1, int(rng.integers(2, 30)))
            t_next = float(ts[-1])
        else:  # late and duplicated samples
            ts = t_next - 0.01 * rng.integers(0, 20, int(rng.integers(1, 5)))
        # the record's own column order is not the history's
        new = {
            'v_d': ts * 3,
            't': ts.tolist() if len(ts) == 1 else ts,
            'v_e': ts * 2,
            'known': ts * 0 + 1,
            'v_n': ts * 1,
        }
        h.append(new)
        for t in ts:
            kept.setdefault(float(t), float(t))  # the first received wins
        n = h.n
        assert h.names[:4] == ['t', 'v_n', 'v_e', 'v_d'] and h.scan_rows
        got_t = h.data[0, :n]
        assert np.all(np.diff(got_t) > 0)
        want = np.array(sorted(kept))[-n:]
        assert n >= min(len(kept), 50)  # at least cap samples kept
        np.testing.assert_array_equal(got_t, want)
        np.testing.assert_array_equal(h.data[1, :n], got_t)
        np.testing.assert_array_equal(h.data[2, :n], 2 * got_t)
        np.testing.assert_array_equal(h.data[3, :n], 3 * got_t)
    w = h.window(float(h.data[0, 10]) + 0.001, float(h.data[0, 12]))
    np.testing.assert_array_equal(w['t'], h.data[0, 10:13])
    assert list(h.window(float(h.data[0, 10]), float(h.data[0, 10]), lists=True)['v_e']) == [
        2 * float(h.data[0, 10])
    ]


def test_a_stream_without_its_lead_columns_is_not_for_the_compiled_scan():
    h = _History(10, SCAN_LEAD['attitude'])
    h.append({'t': [0.0], 'roll': [0.0], 'pitch': [0.0], 'heading': [1.0]})  # no rates
    assert not h.scan_rows and h.names == ['t', 'roll', 'pitch', 'heading']


def test_a_record_goes_in_as_its_columns_would():
    """append_record (the in-process drivers' physics records: t_ns in ns) against append of the
    same samples with t in s: the same rows, in order or not, one sample or several."""
    rng = np.random.default_rng(8)
    a, b = _History(20, SCAN_LEAD['temperature']), _History(20, SCAN_LEAD['temperature'])
    t_ns = 1_700_000_000_000_000_000
    for _ in range(200):
        m = 1 if rng.random() < 0.8 else int(rng.integers(2, 6))
        step = rng.integers(-3, 10, m) * 10_000_000
        ts = (t_ns + np.cumsum(step)).tolist()
        t_ns = max(ts)
        vals = rng.normal(280, 5, m).tolist()
        a.append_record({'t_ns': ts, 'T_total': vals})
        b.append({'t': np.array(ts, dtype=np.int64) / 1e9, 'T_total': np.array(vals)})
        assert a.n == b.n
        np.testing.assert_array_equal(a.data[:, : a.n], b.data[:, : b.n])
