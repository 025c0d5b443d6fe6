"""The whole graph: a simulated recording through the serial drivers (pseudo-terminals), the wind
node and the recorder; the NCAR recording through the nodes.

References: ``windcomp process`` (the batch estimator) on the same messages, the original
recording (what the fake devices were fed with), and the simulation's truth."""

from pathlib import Path

import numpy as np
import pytest
from node_helpers import wait_until
from test_wind_replay import VALUE_KEYS, replay_through_graph

from msgs_adapters.convert import OUTPUT_TOPICS, PROBE_TOPICS, columns_to_streams
from wind_node.analysis.processing import process_recording
from wind_node.analysis.sim import get_scenario, simulate
from wind_node.analysis.sim.recording import write_simulation
from wind_node.io.bag import read_bag
from wind_node.io.config import load_config
from wind_node.live.devices import FlightEncoder, SimulatedDevices
from wind_node.live.drivers.ins_node import InsDriver
from wind_node.live.drivers.probe_node import ProbeDriver
from wind_node.live.graph import Graph
from wind_node.live.local_bus import LocalBus
from wind_node.live.recorder import RecorderNode
from wind_node.live.wind import WindNode

NCAR = Path(__file__).resolve().parents[3] / 'shared' / 'data' / 'ncar-gv-rafdata.nc'
CONFIG = Path(__file__).resolve().parents[2] / 'config'


def _drivers(g, devs, bus, **ins_params):
    """The probe and INS drivers of graph ``g`` on the simulated devices' ports."""
    probe = g.add(
        ProbeDriver(
            'probe_driver', {'port': devs.paths['probe'], 'replay': 'never'}, context=g.context, bus=bus
        )
    )
    params = {'port': devs.paths['ins'], 'replay': 'never', **ins_params}
    return probe, g.add(InsDriver('ins_driver', params, context=g.context, bus=bus))


def _fly(devs, rec, wind, n_scans: int) -> None:
    """Feed the devices' flight and wait until every scan is computed and recorded (the wind
    node counts a scan after its publication: both)."""
    devs.start()
    assert devs.done.wait(30)
    assert wait_until(
        lambda: rec.counts.get('/wind', 0) >= n_scans and wind.stats['computed'] >= n_scans, 10
    ), (rec.counts, wind.stats)


@pytest.mark.parametrize('delivery', ['dds', 'in_process', 'in_process_recorder'])
def test_simulated_recording_through_drivers_wind_node_and_recorder(tmp_path, domain_id, delivery):
    """``dds``: every hop over DDS; ``in_process``: the drivers hand their records to the wind
    node on a LocalBus (as ``windcomp run`` wires them) while the recorder takes DDS;
    ``in_process_recorder``: the recorder takes the graph's topics from the bus too (as
    ``windcomp run --record``), where no DDS reader asks for them: it encodes every live read's
    messages itself (``local_bus.Deferred``); the cabin display takes them from the bus as well
    and shows the last published sample."""
    res = simulate(get_scenario('level', seed=5, duration_scale=0.02))  # 10 s at 100 Hz
    write_simulation(res, str(tmp_path / 'flight'))
    original = read_bag(tmp_path / 'flight' / 'recording')
    streams = columns_to_streams(original)
    n_scans = len(streams['probe']['t'])
    enc = FlightEncoder(streams, devices=('probe', 'ins'))
    devs = SimulatedDevices(enc, tmp_path / 'pty', rate=1.0)
    out = tmp_path / 'live'
    inst = res.installation
    try:
        bus = LocalBus() if delivery != 'dds' else None
        with Graph(domain_id) as g:
            probe, ins = _drivers(g, devs, bus)
            wind = g.add(WindNode(inst, {}, context=g.context, bus=bus))
            if bus is not None:  # the inputs really come in-process: no DDS subscription
                assert wind.local_scans and not wind.subs
                assert set(wind.local_topics) == set(PROBE_TOPICS) | set(wind.inputs)
            display = None
            if delivery == 'in_process_recorder':
                local = {**probe.pubs.types, **ins.pubs.types, **wind.pubs.types}
                rec = g.add(
                    RecorderNode(
                        'recorder', {'out': str(out)}, context=g.context, bus=bus, local_topics=local
                    )
                )
                # and the cabin display as `windcomp run` feeds it: the same topics off the bus
                from wind_node.live.display import start_display

                display = start_display(
                    g.context,
                    {'web_enable': False, 'iwg1_enable': False, 'foxglove_enable': False},
                    bus=bus,
                    local_topics=local,
                )
            else:
                rec = g.add(RecorderNode('recorder', {'out': str(out)}, context=g.context))
            g.start()
            assert wait_until(lambda: probe.mode == 'live' and ins.mode == 'live', 5)
            if delivery == 'in_process_recorder':  # nobody on DDS: nothing encoded in the reads
                assert not any(wind.pubs.subscribers(t) for t in OUTPUT_TOPICS)
            else:
                assert wait_until(lambda: all(wind.pubs.subscribers(t) for t in OUTPUT_TOPICS), 5)
            _fly(devs, rec, wind, n_scans)
            stats = dict(wind.stats)
            assert stats['local_errors'] == 0
            if delivery == 'in_process_recorder':  # every message of the graph encoded there
                assert wait_until(lambda: rec.encoded_here >= n_scans * 13, 5), rec.encoded_here
                assert rec.errors == 0
                assert wait_until(
                    lambda: display.state.counts()['/wind']['received'] >= n_scans, 5
                ), display.state.counts()['/wind']
                counts = display.state.counts()
                for topic in ('/wind', '/air_data/flow', '/ins/imu', '/probe/static_pressure'):
                    assert counts[topic] == {
                        'received': n_scans if topic != '/ins/imu' else len(streams['attitude']['t']),
                        'rejected': 0,
                    }, topic
                shown = display.state.snapshot()['groups']['wind']
                display.stop()
    finally:
        devs.stop()
    assert devs.dropped == {'probe': 0, 'ins': 0}
    live = read_bag(out)
    # no sample lost anywhere: every scan in, every output out
    for topic in PROBE_TOPICS:
        assert len(live[topic]['stamp_ns']) == n_scans, topic
    assert len(live['/ins/imu']['stamp_ns']) == len(streams['attitude']['t'])
    assert stats['computed'] == n_scans
    for topic in OUTPUT_TOPICS:
        assert len(live[topic]['stamp_ns']) == n_scans, topic
    # the driver outputs are the recording's readings (to the formats' resolution)
    st = columns_to_streams(live)
    for k, tol in (('p_si', 0.006), ('q_ci', 6e-4), ('dp_alpha', 6e-4), ('dp_beta', 6e-4)):
        np.testing.assert_allclose(st['probe'][k], streams['probe'][k], atol=tol, rtol=0, err_msg=k)
    for k, tol in (('roll', 1e-5), ('pitch', 1e-5), ('p', 1e-6), ('q', 1e-6), ('r', 1e-6)):
        np.testing.assert_allclose(st['attitude'][k], streams['attitude'][k], atol=tol, err_msg=k)
    np.testing.assert_allclose(st['velocity']['v_n'], streams['velocity']['v_n'], atol=6e-4)
    # stamps follow the device clocks: the scan spacing of the recording, not the pty's jitter
    d_live = np.diff(st['probe']['t_ns'])[50:] / 1e9
    assert np.median(np.abs(d_live - 0.01)) < 1e-5
    # sample for sample what `windcomp process` computes from the same recorded inputs
    inputs_only = tmp_path / 'inputs'
    _write_inputs(live, inputs_only)
    ref = tmp_path / 'processed'
    process_recording(str(inputs_only), inst, str(ref))
    batch = read_bag(ref)
    for topic, keys in VALUE_KEYS.items():
        a, b = live[topic], batch[topic]
        np.testing.assert_array_equal(a['stamp_ns'], b['stamp_ns'])
        for k in keys:
            np.testing.assert_allclose(
                a[k], b[k], rtol=1e-9, atol=1e-8, equal_nan=True, err_msg=f'{topic} {k}'
            )
    # and close to processing the original recording (format resolution, independent clocks)
    orig = tmp_path / 'orig_processed'
    process_recording(str(tmp_path / 'flight' / 'recording'), inst, str(orig))
    o = read_bag(orig)['/wind']
    w = live['/wind']
    ok = np.isfinite(w['twist.twist.linear.x']) & np.isfinite(o['twist.twist.linear.x'])
    assert ok.sum() > 0.98 * n_scans
    # after the first 0.5 s, as the stamps above: until a quick arrival has been seen, each
    # driver's sample-clock offset may still hold its first frames' delay (tens of ms on a
    # loaded host), and probe and INS are then aligned that far apart
    ok[:50] = False
    for k in VALUE_KEYS['/wind']:
        assert np.max(np.abs(w[k][ok] - o[k][ok])) < 0.02, k
    if delivery == 'in_process_recorder':  # the display shows the last published sample
        last_u = w['twist.twist.linear.x'][-1]
        if np.isfinite(last_u):
            assert shown['u'] == pytest.approx(last_u, abs=1e-12)
        else:  # a NaN sample (the flight's end) is shown as no value
            assert shown['u'] is None
        assert shown['t'] == pytest.approx(w['stamp_ns'][-1] / 1e9, abs=1e-6)


def test_an_ins_without_rates_gives_wind_through_the_lever_arm(tmp_path, domain_id):
    """The INS driver in ``imu_source: vnins`` (attitude without body rates) on the pty flight of
    a 4-m lever arm: the rates of the attitude series (``rates_from_attitude``) give a wind at
    every scan where unknown rates gave none; it is what ``windcomp process`` computes from the
    recorded messages, and within the derived rates' noise of the wind from the gyro's rates."""
    res = simulate(get_scenario('level', seed=5, duration_scale=0.02))
    write_simulation(res, str(tmp_path / 'flight'))
    streams = columns_to_streams(read_bag(tmp_path / 'flight' / 'recording'))
    n_scans = len(streams['probe']['t'])
    devs = SimulatedDevices(FlightEncoder(streams, devices=('probe', 'ins')), tmp_path / 'pty', rate=1.0)
    out = tmp_path / 'live'
    inst = res.installation
    assert any(inst.lever_arm)
    try:
        bus = LocalBus()
        with Graph(domain_id) as g:
            probe, ins = _drivers(g, devs, bus, imu_source='vnins')
            wind = g.add(WindNode(inst, {}, context=g.context, bus=bus))
            rec = g.add(RecorderNode('recorder', {'out': str(out)}, context=g.context))
            g.start()
            assert wait_until(lambda: probe.mode == 'live' and ins.mode == 'live', 5)
            assert wait_until(lambda: all(wind.pubs.subscribers(t) for t in OUTPUT_TOPICS), 5)
            _fly(devs, rec, wind, n_scans)
            extra = dict(ins.extra)
    finally:
        devs.stop()
    n_att = len(streams['attitude']['t'])
    assert extra['rates_from_attitude'] == n_att - 2 and extra['rates_unknown'] == 2
    live = read_bag(out)
    imu = live['/ins/imu']
    assert (imu['angular_velocity_covariance'][2:, 0] == 0.0).all()
    w = live['/wind']
    u = w['twist.twist.linear.x']
    assert np.isfinite(u).mean() > 0.98
    # sample for sample `windcomp process` of the recorded messages (the derived rates in them)
    _write_inputs(live, tmp_path / 'inputs')
    process_recording(str(tmp_path / 'inputs'), inst, str(tmp_path / 'processed'))
    batch = read_bag(tmp_path / 'processed')['/wind']
    for k in VALUE_KEYS['/wind']:
        np.testing.assert_allclose(w[k], batch[k], rtol=1e-9, atol=1e-8, equal_nan=True, err_msg=k)
    # against the gyro's rates (the original recording): the attitude's white noise (0.004 deg,
    # heading 0.01 deg) differenced at 100 Hz, 0.04-0.08 m/s rms through the lever arm; no bias
    process_recording(str(tmp_path / 'flight' / 'recording'), inst, str(tmp_path / 'orig'))
    o = read_bag(tmp_path / 'orig')['/wind']
    ok = np.isfinite(u) & np.isfinite(o['twist.twist.linear.x'])
    ok[:50] = False
    for axis in 'xyz':
        k = f'twist.twist.linear.{axis}'
        d = w[k][ok] - o[k][ok]
        assert np.sqrt(np.mean(d * d)) < 0.15 and abs(np.mean(d)) < 0.02, (axis, d.std(), d.mean())


def _write_inputs(columns, out):
    from msgs_adapters.convert import INPUT_TOPICS
    from wind_node.io.bag import BagWriter

    with BagWriter(out) as w:
        for topic in INPUT_TOPICS:
            if topic in columns:
                cols = {k: v for k, v in columns[topic].items() if k != 'log_time_ns'}
                w.write_columns(topic, cols)


@pytest.mark.skipif(not NCAR.exists(), reason='shared NCAR recording not present')
def test_ncar_recording_replays_through_the_nodes(tmp_path, domain_id):
    from wind_node.io.importers.recordings import import_ncar

    bag = tmp_path / 'ncar'
    import_ncar(str(NCAR), str(bag))
    inst = load_config(CONFIG / 'ncar-gv.yaml')
    ref = tmp_path / 'processed'
    process_recording(str(bag), inst, str(ref))
    out = tmp_path / 'live'
    n, stats = replay_through_graph(domain_id, bag, inst, out)
    assert n == 301 and stats['computed'] == 301
    live, batch = read_bag(out), read_bag(ref)
    for topic, keys in VALUE_KEYS.items():
        np.testing.assert_array_equal(live[topic]['stamp_ns'], batch[topic]['stamp_ns'])
        for k in keys:
            np.testing.assert_allclose(
                live[topic][k], batch[topic][k], rtol=1e-9, atol=1e-8, equal_nan=True, err_msg=f'{topic} {k}'
            )
    # NCAR's own solution for the same seconds (nimbus; independent of this code)
    ncar = read_bag(bag, ['/ncar/wind'])['/ncar/wind']
    u = live['/wind']['twist.twist.linear.x']
    ok = np.isfinite(u)
    assert ok.sum() > 290
    du = u[ok] - ncar['twist.twist.linear.x'][ok]
    dv = live['/wind']['twist.twist.linear.y'][ok] - ncar['twist.twist.linear.y'][ok]
    assert np.sqrt(np.mean(du**2 + dv**2)) < 0.5
