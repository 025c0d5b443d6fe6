"""The wind node on late, missing and bad input: it keeps running, flags and counts, outputs NaN
(never a stale value as fresh), and loses nothing that was valid.

Reference: ``windcomp process`` on a recording of the valid messages (the garbage payloads cannot
be in a bag); with the same alignment rule the live node must give the same samples."""

import time

import numpy as np
import pytest
from node_helpers import Collector, wait_until
from rclpy.node import Node
from test_wind_replay import VALUE_KEYS

from msgs_adapters import cdr
from msgs_adapters.convert import OUTPUT_TOPICS, PROBE_TOPICS, streams_to_columns
from msgs_adapters.ros import msg_class, publisher_qos
from msgs_adapters.topics import TOPICS
from wind_node.analysis.processing import process_recording
from wind_node.analysis.sim import get_scenario, simulate
from wind_node.io.bag import BagWriter, read_bag
from wind_node.live.graph import Graph
from wind_node.live.wind import WindNode

NS = 1_000_000_000
DIAG = 'diagnostic_msgs/msg/DiagnosticArray'


@pytest.fixture(scope='module')
def flight():
    res = simulate(get_scenario('level', seed=9, duration_scale=0.02))
    return res, streams_to_columns(res.streams)


def messages(cols):
    """[(stamp, order, topic, payload)] of every input message, in stamp order."""
    order = {t: i for i, t in enumerate(TOPICS)}
    out = []
    for topic, c in cols.items():
        spec = TOPICS[topic]
        p = cdr.encode(spec.msgtype, c, spec.frame_id)
        buf = cdr.as_u8(p.buffer).tobytes()
        for o, n, s in zip(p.offsets.tolist(), p.lengths.tolist(), c['stamp_ns'].tolist()):
            out.append((s, order[topic], topic, buf[o : o + n]))
    out.sort(key=lambda m: (m[0], m[1]))
    return out


def run_live(domain_id, msgs, inst, params, pace_s=0.0005, expect=None):
    """Publish ``msgs`` in order (``pace_s`` wall time per probe scan) into a wind node."""
    outs = {t: TOPICS[t].msgtype for t in OUTPUT_TOPICS}
    outs['/diagnostics'] = DIAG
    with Graph(domain_id) as g:
        src = g.add(Node('source', context=g.context))
        pubs = {
            t: src.create_publisher(msg_class(TOPICS[t].msgtype), t, publisher_qos(5000))
            for t in {m[2] for m in msgs}
        }
        wind = g.add(WindNode(inst, params, context=g.context))
        col = g.add(Collector(g.context, outs))
        g.start()
        assert wait_until(lambda: all(p.get_subscription_count() for p in pubs.values()), 10)
        assert wait_until(lambda: all(wind.pubs.subscribers(t) for t in OUTPUT_TOPICS), 10)
        for _s, _o, topic, raw in msgs:
            pubs[topic].publish(raw)
            if topic == '/probe/beta_pressure' and pace_s:
                time.sleep(pace_s)
        n = expect if expect is not None else sum(m[2] == '/probe/static_pressure' for m in msgs)
        assert wait_until(lambda: col.count('/wind') >= n, 20), (col.count('/wind'), n)
        time.sleep(1.2)  # one more diagnostics period
        assert g.alive() and g.error is None
        live = {t: col.columns(t) for t in OUTPUT_TOPICS}
        diag = col.columns('/diagnostics')['message']
        stats, flags = dict(wind.stats), dict(wind.flag_counts)
        inputs = {t: (i.bad, i.dups, i.jumps) for t, i in wind.inputs.items()}
    return live, diag, stats, flags, inputs


def reference(tmp_path, msgs, inst, name='ref'):
    bag, out = tmp_path / f'{name}_in', tmp_path / f'{name}_out'
    with BagWriter(bag) as w:
        for s, _o, topic, raw in msgs:
            w.write_raw(topic, s, raw)
    process_recording(str(bag), inst, str(out))
    return read_bag(out)


def assert_same(live, batch):
    for topic, keys in VALUE_KEYS.items():
        a, b = live[topic], batch[topic]
        ia, ib = np.argsort(a['stamp_ns'], kind='stable'), np.argsort(b['stamp_ns'], kind='stable')
        np.testing.assert_array_equal(a['stamp_ns'][ia], b['stamp_ns'][ib])
        for k in keys:
            np.testing.assert_allclose(
                a[k][ia], b[k][ib], rtol=1e-9, atol=1e-8, equal_nan=True, err_msg=f'{topic} {k}'
            )


def statuses(diag, part):
    return [st for arr in diag for st in arr.status if part in st.name]


def test_missing_ins_gives_nan_and_a_diagnostic_then_recovers(flight, tmp_path, domain_id):
    res, cols = flight
    msgs = messages(cols)
    t0 = msgs[0][0]
    gap = (t0 + 3 * NS, t0 + 5 * NS)  # the INS is silent for 2 s of the flight
    kept = [m for m in msgs if not (m[2].startswith('/ins/') and gap[0] <= m[0] < gap[1])]
    live, diag, stats, flags, _ = run_live(
        domain_id,
        kept,
        res.installation,
        # the INS goes silent (0.25 s) within the gap's 1 s of wall time; a stall of the publishing
        # thread shorter than that and than max_wait is waited for, as a slow CI host needs
        {'max_wait_s': 0.4, 'stream_timeout_s': 0.25, 'diagnostics_period_s': 0.2},
        pace_s=0.005,
    )
    batch = reference(tmp_path, kept, res.installation)
    assert_same(live, batch)  # nothing lost, nothing invented, the same NaN samples
    w = live['/wind']
    t = w['stamp_ns']
    u = w['twist.twist.linear.x']
    inside = (t >= gap[0] + NS // 10) & (t < gap[1])
    assert inside.sum() > 150 and np.isnan(u[inside]).all()  # NaN, never a stale value
    after = t > gap[1] + NS // 10
    assert np.isfinite(u[after][:-5]).all()  # valid again once the INS is back
    assert flags.get('no_ins', 0) >= inside.sum()
    assert stats['computed'] == len(t)
    # /diagnostics said so while it happened
    ins = statuses(diag, 'input /ins/imu')
    assert any(st.level in (2, b'\x02') and 'silent' in st.message for st in ins), [
        (st.level, st.message) for st in ins
    ]
    out = statuses(diag, 'outputs')
    assert any('no_ins' in st.message for st in out)


def test_garbage_nans_duplicates_and_clock_jumps(flight, tmp_path, domain_id):
    res, cols = flight
    msgs = messages(cols)
    rng = np.random.default_rng(4)
    bad, valid = [], []
    n_garbage = n_dup = 0
    for i, m in enumerate(msgs):
        s, o, topic, raw = m
        valid.append(m)
        bad.append(m)
        if i % 97 == 5:  # garbage on some topic: random bytes, a truncated payload
            junk = rng.bytes(int(rng.integers(0, 80)))
            bad.append((s, o, topic, junk))
            n_garbage += 1
        if topic == '/ins/imu' and i % 311 == 7:  # a duplicated INS sample
            bad.append(m)
            valid.append(m)
            n_dup += 1
    # a scan of NaN and absurd values, a duplicated scan, an INS stamp one hour ahead
    scans = sorted({m[0] for m in msgs if m[2] == '/probe/static_pressure'})
    extra = []
    for k, topic in enumerate(PROBE_TOPICS):
        for t, value in ((scans[300], np.nan), (scans[400], 1e12 if k == 0 else 10.0)):
            p = cdr.encode(TOPICS[topic].msgtype, {'stamp_ns': [t], 'fluid_pressure': [value]}, 'probe')
            extra.append((t, 0, topic, cdr.as_u8(p.buffer).tobytes()))
    dup = [m for m in msgs if m[0] == scans[500] and m[2] in PROBE_TOPICS]
    imu = [m for m in msgs if m[2] == '/ins/imu' and m[0] == scans[600]][0]
    jumped = cdr.decode('sensor_msgs/msg/Imu', [imu[3]])
    jumped['stamp_ns'] = jumped['stamp_ns'] + 3600 * NS
    p = cdr.encode('sensor_msgs/msg/Imu', jumped, 'base_link')
    jump_msg = (imu[0], imu[1], '/ins/imu', cdr.as_u8(p.buffer).tobytes())

    def inject(lst):
        out = []
        for m in lst:
            out.append(m)
            if m[2] == '/probe/beta_pressure':
                if m[0] == scans[500]:
                    out.extend(dup)
                if m[0] == scans[299] or m[0] == scans[399]:
                    t_next = scans[300] if m[0] == scans[299] else scans[400]
                    out.extend(e for e in extra if e[0] == t_next)
            if m is imu:
                out.append(jump_msg)
        return out

    # the NaN / absurd scans replace the good ones at those stamps
    drop = {scans[300], scans[400]}
    bad = inject([m for m in bad if not (m[2] in PROBE_TOPICS and m[0] in drop)])
    valid = inject([m for m in valid if not (m[2] in PROBE_TOPICS and m[0] in drop)])
    n_scans = len(scans) + 1  # the duplicate
    live, diag, stats, flags, inputs = run_live(domain_id, bad, res.installation, {}, expect=n_scans)
    batch = reference(tmp_path, valid, res.installation)
    assert_same(live, batch)  # every valid sample as in the batch, the bad ones NaN there too
    assert stats['computed'] == n_scans
    u = live['/wind']['twist.twist.linear.x']
    t = live['/wind']['stamp_ns']
    assert np.isnan(u[t == scans[300]]).all() and np.isnan(u[t == scans[400]]).all()
    assert flags.get('nan_input', 0) >= 1  # the NaN scan
    assert flags.get('out_of_range', 0) + flags.get('low_tas', 0) >= 1  # the absurd one
    assert stats['duplicate_scans'] >= 1
    # every garbage payload counted, none decoded into a value
    bad_counted = stats['bad_payloads'] + sum(b for b, _, _ in inputs.values())
    assert bad_counted + _probe_bad(diag) == n_garbage
    assert inputs['/ins/imu'][1] >= n_dup and inputs['/ins/imu'][2] >= 1
    # the samples after the hour-ahead INS stamp are valid again (the jump was not believed)
    after = (t > scans[605]) & (t < scans[-10])
    assert np.isfinite(u[after]).all()


def _probe_bad(diag):
    for arr in reversed(diag):
        for st in arr.status:
            if 'outputs' in st.name:
                return int({kv.key: kv.value for kv in st.values}['probe_bad_payloads'])
    return 0


def test_in_process_inputs_with_nans_duplicates_jumps_and_bad_stamps(flight, domain_id):
    """The in-process path (LocalBus, as `windcomp run` wires the drivers): the same rules.
    Reference: the simulation's own streams; each defect's effect is known."""
    from wind_node.live.local_bus import PROBE_SCAN, LocalBus

    res, _cols = flight
    s = res.streams
    inst = res.installation
    bus = LocalBus()
    for key in (
        PROBE_SCAN,
        *PROBE_TOPICS,
        '/ins/imu',
        '/ins/velocity',
        '/air/total_temperature',
        '/air/relative_humidity',
    ):
        bus.advertise(key)
    pr, att, vel, te, hu = s['probe'], s['attitude'], s['velocity'], s['temperature'], s['humidity']
    n = len(pr['t'])
    assert len(att['t']) == n  # the level scenario samples the INS with the probe

    def rec(stream, i, keys, t_ns=None):
        out = {'t_ns': [int(round(stream['t'][i] * NS)) if t_ns is None else t_ns]}
        for k in keys:
            out[k] = [float(stream[k][i])]
        return out

    att_keys = ('roll', 'pitch', 'heading', 'p', 'q', 'r', 'a_x', 'a_y', 'a_z')
    with Graph(domain_id) as g:
        wind = g.add(WindNode(inst, {}, context=g.context, bus=bus))
        g.start()
        assert wind.local_scans and set(wind.subs) == {'/ins/fix'}  # no local publisher of it
        bad_scan = 0
        for i in range(n):
            a = rec(att, i, att_keys)
            if i == 50:
                a['roll'] = [float('nan')]  # NaN attitude
            bus.deliver('/ins/imu', a)
            v = rec(vel, i, ('v_n', 'v_e', 'v_d'))
            bus.deliver('/ins/velocity', v)
            if i == 80:
                bus.deliver('/ins/velocity', v)  # duplicated stamp
            if i == 120:  # one glitched stamp far ahead: a clock jump, never confirmed
                bus.deliver(
                    '/ins/velocity', rec(vel, i, ('v_n', 'v_e', 'v_d'), t_ns=v['t_ns'][0] + 10_000 * NS)
                )
            bus.deliver('/air/total_temperature', rec(te, min(i, len(te['t']) - 1), ('T_total',)))
            bus.deliver('/air/relative_humidity', rec(hu, min(i, len(hu['t']) - 1), ('rh',)))
            scan = rec(pr, i, ('p_si', 'q_ci', 'dp_alpha', 'dp_beta'))
            if i == 150:
                scan['t_ns'] = [-1]  # a stamp that is no time
                bad_scan += 1
            bus.deliver(PROBE_SCAN, scan)
        wind.stop()
        st = dict(wind.stats)
        vel_in = wind.inputs['/ins/velocity']
        flags = dict(wind.flag_counts)
    assert st['local_errors'] == 0 and st['compute_errors'] == 0
    assert st['computed'] == n - bad_scan  # every scan with a time stamp left the node
    assert wind.probe_bad == 4 * bad_scan
    assert vel_in.dups >= 1 and vel_in.jumps >= 1
    # scans and INS share one time grid here (every target an exact hit): the NaN roll spoils
    # exactly its own scan, not the neighbours; the others lost are the first few, before the
    # temperature stream brackets them (no stale value, no invention)
    assert flags.get('nan_input', 0) == 1, flags
    assert flags.get('no_ins', 0) == 0, flags
    assert st['nan'] == 1 + flags.get('no_temperature', 0) and flags.get('no_temperature', 0) <= 5
    # the last computed sample is the truth's wind (noisy simulation: loose)
    i = n - 1
    assert abs(wind.last['u'] - float(res.truth['u'][i])) < 1.0
