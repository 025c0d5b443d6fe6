"""DisplayState: decoding, NaN handling, garbage frames, decimation, time jumps, health."""

import json
import math

import numpy as np
import pytest
from display_helpers import COV_UU, COV_VV, DIAG_STREAMS, make_messages, ncar_table

from wind_node.live.display.params import DisplayParams
from wind_node.live.display.state import DisplayState


class FakeClock:
    def __init__(self):
        self.t = 1000.0

    def __call__(self):
        return self.t


def feed(state, messages):
    for _, topic, raw in messages:
        assert state.ingest_raw(topic, raw)


def test_values_from_ncar_record():
    tab = ncar_table(3)
    clock = FakeClock()
    st = DisplayState(DisplayParams(), clock=clock)
    feed(st, make_messages(tab))
    g = st.snapshot()['groups']
    i = 2
    assert g['wind']['t'] == pytest.approx(tab['t'][i])
    assert g['wind']['speed'] == pytest.approx(tab['WSC'][i], rel=1e-9)
    assert g['wind']['dir_deg'] == pytest.approx(tab['WDC'][i], abs=1e-4)
    assert g['wind']['sigma_u'] == pytest.approx(math.sqrt(COV_UU))
    assert g['wind']['sigma_v'] == pytest.approx(math.sqrt(COV_VV))
    assert g['flow']['tas'] == pytest.approx(tab['TASX'][i])
    assert g['flow']['alpha_deg'] == pytest.approx(tab['ATTACK'][i])
    assert g['flow']['beta_deg'] == pytest.approx(tab['SSLIP'][i])
    assert g['static_pressure']['p_s_hpa'] == pytest.approx(tab['PSXC'][i])
    assert g['dynamic_pressure']['q_c_hpa'] == pytest.approx(tab['QCXC'][i])
    assert g['static_temperature']['T_s_c'] == pytest.approx(tab['ATX'][i])
    assert g['total_temperature']['T_total_c'] == pytest.approx(tab['RTH1'][i])
    assert g['fix']['alt_m'] == pytest.approx(tab['GGALT'][i])
    # IWG1 carries whole seconds: the newest complete one (a stamp at or past its end came,
    # 0.3 s of wall time ago).
    clock.t += 0.5
    s = st.iwg1_sample()
    assert s['t'] == pytest.approx(tab['t'][1], abs=1e-6)
    assert s['wind_dir_deg'] == pytest.approx(tab['WDC'][1], abs=1e-4)
    assert st.iwg1_sample() is None  # handed out once


def test_diagnostics_rows_keep_levels():
    st = DisplayState(DisplayParams())
    feed(st, make_messages(ncar_table(1)))
    rows = {r['name']: r for r in st.snapshot()['streams']}
    for name, lvl, colour in DIAG_STREAMS:
        assert rows[name]['level'] == colour
        assert rows[name]['rate_hz'] == pytest.approx(100.0)
        assert rows[name]['rejected'] == 7 * lvl
    assert rows['/wind']['level'] == 'ok'


def test_garbage_is_counted_not_raised():
    st = DisplayState(DisplayParams())
    assert not st.ingest_raw('/wind', b'\x00\x01\x00\x00garbage')
    assert not st.ingest_raw('/wind', b'')
    assert not st.ingest_raw('/not/a/topic', b'1234')
    assert st.counts()['/wind'] == {'received': 0, 'rejected': 2}
    rows = {r['name']: r for r in st.snapshot()['streams']}
    assert rows['/wind']['rejected'] == 2 and rows['/wind']['level'] == 'error'


def test_nan_sample_is_json_null():
    tab = ncar_table(1)
    tab['u'][:] = np.nan
    tab['TASX'][:] = np.nan
    st = DisplayState(DisplayParams())
    feed(st, make_messages(tab))
    snap = st.snapshot(since_seq=0)
    text = json.dumps(snap, allow_nan=False)  # must not raise
    g = json.loads(text)['groups']
    assert g['wind']['u'] is None and g['wind']['speed'] is None and g['wind']['dir_deg'] is None
    assert g['wind']['v'] is not None
    assert g['flow']['tas'] is None
    json.dumps(st.history(), allow_nan=False)


def _wind_msgs(times):
    tab = ncar_table(len(times))
    tab['t'] = np.asarray(times, dtype=float)
    return [m for m in make_messages(tab) if m[1] in ('/wind', '/air_data/flow')]


def test_history_decimated_to_rate():
    st = DisplayState(DisplayParams(history_rate_hz=5.0, history_s=600.0))
    times = 1.5e9 + np.arange(0, 300) * 0.01  # 3 s at 100 Hz
    tab = ncar_table(1)
    msgs = []
    for t in times:
        one = {k: v.copy() for k, v in tab.items()}
        one['t'] = np.array([t])
        msgs += make_messages(one)[:2]
    feed(st, msgs)
    h = st.history()
    ts = np.array([p[1] for p in h['points']])
    assert len(ts) == 15  # 5 Hz over 3 s
    np.testing.assert_allclose(np.diff(ts), 0.2, atol=0.011)
    assert [p[0] for p in h['points']] == list(range(1, 16))


def test_time_jump_backwards_resets_trace():
    st = DisplayState(DisplayParams(history_rate_hz=1.0))
    feed(st, _wind_msgs([100.0, 101.0, 102.0]))
    e0 = st.history()['epoch']
    feed(st, _wind_msgs([50.0, 51.0, 52.0, 53.0]))  # replay restarted: a new timeline from its third
    h = st.history()
    assert h['epoch'] == e0 + 1
    assert [p[1] for p in h['points']] == [52.0, 53.0]


def test_an_isolated_bad_stamp_does_not_wipe_the_trace():
    """One or two samples stamped far off (+1e6 s, or 0: an INS before its time fix) wiped 300
    s of trace (an audit: 1505 points to 6); they are dropped and counted, the history stays."""
    st = DisplayState(DisplayParams(history_rate_hz=1.0, history_s=600.0))
    good = list(np.arange(1000.0, 1200.0))
    feed(
        st,
        _wind_msgs(good[:100] + [good[99] + 1e6, good[99] + 1e6 + 1.0] + good[100:150] + [0.0] + good[150:]),
    )
    h = st.history()
    assert [p[1] for p in h['points']] == good and st.trace_dropped == 6  # 3 stamps, of 2 topics


def test_history_ring_is_bounded():
    st = DisplayState(DisplayParams(history_rate_hz=1.0, history_s=10.0))
    feed(st, _wind_msgs(list(np.arange(1000.0, 1030.0))))
    pts = st.history()['points']
    assert len(pts) == 10 and pts[-1][1] == 1029.0


def test_health_goes_amber_then_red():
    clock = FakeClock()
    st = DisplayState(DisplayParams(age_warn_s=1.0, age_error_s=3.0, stale_s=5.0), clock=clock)
    feed(st, make_messages(ncar_table(1)))

    def level(name):
        return {r['name']: r for r in st.snapshot()['streams']}[name]['level']

    assert level('/wind') == 'ok' and level('probe') == 'ok'
    clock.t += 2.0
    assert level('/wind') == 'warn'
    clock.t += 2.0
    assert level('/wind') == 'error'
    assert level('probe') == 'ok'  # diagnostics still within stale_s
    clock.t += 2.0
    assert level('probe') == 'error'  # no diagnostics for 6 s
    assert st.snapshot()['groups']['wind']['stale'] is True
    assert st.iwg1_sample() is None  # stale wind: IWG1 goes quiet


def test_unknown_parameter_is_a_clear_error():
    with pytest.raises(ValueError, match='unknown display parameter'):
        DisplayParams.from_mapping({'web_prot': 1})
    with pytest.raises(ValueError, match='web_port'):
        DisplayParams.from_mapping({'web_port': 70000})
    with pytest.raises(ValueError, match='iwg1_rate_hz'):
        DisplayParams.from_mapping({'iwg1_rate_hz': 'fast'})
    assert DisplayParams.from_mapping({'web_enable': 'false'}).web_enable is False


def _diag_array(statuses):
    """statuses: (name, level, message, hardware_id, {key: value-string})."""
    from wind_node.live.display.state import typestore

    T = typestore().types
    return T['diagnostic_msgs/msg/DiagnosticArray'](
        header=T['std_msgs/msg/Header'](
            stamp=T['builtin_interfaces/msg/Time'](sec=1, nanosec=0), frame_id=''
        ),
        status=[
            T['diagnostic_msgs/msg/DiagnosticStatus'](
                level=lvl,
                name=name,
                message=msg,
                hardware_id=hw,
                values=[T['diagnostic_msgs/msg/KeyValue'](key=k, value=v) for k, v in vals.items()],
            )
            for name, lvl, msg, hw, vals in statuses
        ],
    )


def _rows(st):
    return {r['name']: r for r in st.snapshot()['streams']}


def test_diagnostics_about_a_topic_merge_into_its_row():
    clock = FakeClock()
    st = DisplayState(DisplayParams(), clock=clock)
    for _ in range(20):
        st.note('/probe/static_pressure')
        clock.t += 0.01
    # As the wind node reports an input: name and hardware_id carry the topic.
    st.ingest(
        '/diagnostics',
        _diag_array(
            [
                (
                    'wind_node: input /probe/static_pressure',
                    1,
                    '3 bad payloads',
                    '/probe/static_pressure',
                    {'rate_hz': '100', 'messages': '20', 'bad_payloads': '3', 'max_gap_s': '0.01'},
                ),
                (
                    'wind_node: outputs',
                    0,
                    '100.0 Hz',
                    'wind_node',
                    {'rate_hz': '100', 'messages': '5000', 'probe_bad_payloads': '2'},
                ),
            ]
        ),
    )
    rows = _rows(st)
    r = rows['/probe/static_pressure']
    assert r['level'] == 'warn' and r['message'] == '3 bad payloads'
    assert r['rejected'] == 3.0
    assert r['rate_hz'] == pytest.approx(100.0, rel=0.1)  # measured here, not reported
    assert 'wind_node: input /probe/static_pressure' not in rows
    out = rows['wind_node: outputs']
    assert out['level'] == 'ok' and out['rate_hz'] == 100.0 and out['rejected'] == 2.0
    assert out['age_s'] is None  # 'messages' is not an age


def test_diagnostics_of_several_publishers_do_not_replace_each_other():
    st = DisplayState(DisplayParams())
    st.ingest(
        '/diagnostics',
        _diag_array(
            [
                (
                    'probe_driver: probe',
                    0,
                    '',
                    '/dev/ttyS0',
                    {
                        'frame_rate_hz': '100',
                        'checksum_errors': '4',
                        'length_errors': '1',
                        'last_error': 'crc',
                    },
                )
            ]
        ),
    )
    st.ingest('/diagnostics', _diag_array([('ins_driver: ins', 2, 'absent', '', {})]))
    rows = _rows(st)
    assert rows['probe_driver: probe']['rejected'] == 5.0
    assert rows['probe_driver: probe']['rate_hz'] == 100.0
    assert rows['ins_driver: ins']['level'] == 'error'


def test_age_thresholds_scale_with_a_slow_stream():
    clock = FakeClock()
    st = DisplayState(
        DisplayParams(age_warn_s=1.0, age_error_s=3.0, expected_topics=['/air/total_temperature']),
        clock=clock,
    )
    assert _rows(st)['/air/total_temperature']['level'] == 'error'  # expected, none yet
    assert '/air/relative_humidity' not in _rows(st)  # not expected
    for _ in range(5):  # a 1 Hz sensor
        st.note('/air/total_temperature')
        _rows(st)
        clock.t += 1.0
    clock.t += 1.0  # 2 s since the last one: normal for 1 Hz
    assert _rows(st)['/air/total_temperature']['level'] == 'ok'
    clock.t += 1.0  # 3 s
    assert _rows(st)['/air/total_temperature']['level'] == 'warn'
    clock.t += 3.0  # 6 s
    assert _rows(st)['/air/total_temperature']['level'] == 'error'


def test_rclpy_style_byte_level():
    from wind_node.live.display.state import _level

    assert _level(b'\x01') == 1 and _level(2) == 2


def test_trace_pairs_batches_by_stamp():
    # The wind node publishes a batch of /wind, then the same stamps on /air_data/flow.
    st = DisplayState(DisplayParams(history_rate_hz=5.0))
    tab = ncar_table(1)
    times = 1.5e9 + np.arange(300) * 0.01  # a 3 s batch at 100 Hz
    winds, flows = [], []
    for t in times:
        one = {k: v.copy() for k, v in tab.items()}
        one['t'] = np.array([t])
        msgs = make_messages(one)
        winds.append(msgs[0])
        flows.append(msgs[1])
    feed(st, winds)
    feed(st, [f for i, f in enumerate(flows) if i != 20])  # one flow lost
    pts = st.history()['points']
    ts = [p[1] for p in pts]
    assert ts == sorted(ts) and len(ts) == 15  # in order, 5 Hz, no reset
    assert st.history()['epoch'] == 0
    tas = [p[5] for p in pts]
    assert tas[1] is None  # the lost one (t0 + 0.2 s)
    assert all(x == pytest.approx(tab['TASX'][0]) for i, x in enumerate(tas) if i != 1)


def test_a_fast_stream_is_stale_when_its_chip_says_no_data():
    """A 100-Hz /wind that stops is marked stale when its stream shows red (age_error_s, 3 s),
    not only after stale_s (5 s): the dial showed 5.0 m/s from 217 as current while the chip
    already said NO DATA (an audit)."""
    clock = FakeClock()
    st = DisplayState(DisplayParams(age_error_s=3.0, stale_s=5.0), clock=clock)
    for _, topic, raw in _wind_msgs(list(1.7e9 + np.arange(100) * 0.01)):
        if topic == '/wind':
            clock.t += 0.01
        assert st.ingest_raw(topic, raw)
    clock.t += 2.5
    assert not st.snapshot()['groups']['wind']['stale']
    clock.t += 1.0  # 3.5 s silent
    snap = st.snapshot()
    assert snap['groups']['wind']['stale']
    assert {r['name']: r for r in snap['streams']}['/wind']['level'] == 'error'
