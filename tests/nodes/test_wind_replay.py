"""The wind node on a replayed recording gives, sample for sample, what ``windcomp process`` gives.

"The same" is to 1e-9 (relative): numpy's vectorised transcendental functions (SIMD) and its
scalar tail loop differ in the last bits, so one sample computed alone and the same sample inside
a 10^4-sample block can differ by ~1e-11 after the iterative static-error solution, and the
vertical wind (a small difference of ~100 m/s terms) by ~1e-9 m/s: atol 1e-8 m/s.

Independent reference: ``windcomp process`` (batch estimator over the whole recording, windowed
reader) versus the live path (player -> raw DDS -> wind node's streaming alignment -> recorder).
"""

import numpy as np
import pytest
from node_helpers import wait_until

from msgs_adapters.convert import INPUT_TOPICS, OUTPUT_TOPICS
from wind_node.analysis.processing import process_recording
from wind_node.analysis.sim import get_scenario, simulate
from wind_node.analysis.sim.recording import write_simulation
from wind_node.io.bag import read_bag
from wind_node.live.graph import Graph
from wind_node.live.player import PlayerNode
from wind_node.live.recorder import RecorderNode
from wind_node.live.wind import WindNode

VALUE_KEYS = {
    '/wind': ('twist.twist.linear.x', 'twist.twist.linear.y', 'twist.twist.linear.z'),
    '/air_data/flow': ('vector.x', 'vector.y', 'vector.z'),
    '/air_data/velocity': ('twist.twist.linear.x', 'twist.twist.linear.y', 'twist.twist.linear.z'),
    '/air_data/static_pressure': ('fluid_pressure',),
    '/air_data/dynamic_pressure': ('fluid_pressure',),
    '/air_data/static_temperature': ('temperature',),
}


@pytest.fixture(scope='module')
def simulated(tmp_path_factory):
    d = tmp_path_factory.mktemp('sim')
    res = simulate(get_scenario('level', seed=3, duration_scale=0.05))
    write_simulation(res, str(d / 'flight'))
    rec = d / 'flight' / 'recording'
    ref = d / 'processed'
    process_recording(str(rec), res.installation, str(ref))
    return res, rec, ref


def replay_through_graph(domain_id, recording, inst, out, rate=0.0, sigmas=None):
    topics = [t for t in INPUT_TOPICS if t in read_bag(recording, None).keys()]
    n_probe = len(read_bag(recording, ['/probe/static_pressure'])['/probe/static_pressure']['stamp_ns'])
    with Graph(domain_id) as g:
        rec = g.add(
            RecorderNode('recorder', {'out': str(out), 'topics': list(OUTPUT_TOPICS)}, context=g.context)
        )
        wind = g.add(WindNode(inst, {}, context=g.context, sigmas=sigmas))
        assert wait_until(lambda: all(wind.pubs.subscribers(t) for t in OUTPUT_TOPICS), 10)
        player = g.add(
            PlayerNode(
                'player',
                {
                    'bag': str(recording),
                    'rate': rate,
                    'topics': topics,
                    'pace_topic': '/wind' if rate == 0 else '',
                    'wait_for_subscribers_s': 5.0,
                },
                context=g.context,
            )
        )
        g.start()
        assert wait_until(lambda: player.done.is_set(), 60), 'player did not finish'
        # the wind node counts a scan after its publication: wait for both
        assert wait_until(
            lambda: all(rec.counts.get(t, 0) >= n_probe for t in OUTPUT_TOPICS)
            and wind.stats['computed'] >= n_probe,
            20,
        ), f'recorded {rec.counts}, expected {n_probe} each; computed {wind.stats["computed"]}'
        stats = dict(wind.stats)
    return n_probe, stats


def test_replay_matches_process_sample_for_sample(simulated, tmp_path, domain_id):
    res, rec, ref = simulated
    out = tmp_path / 'live'
    n_probe, stats = replay_through_graph(domain_id, rec, res.installation, out)
    assert stats['computed'] == n_probe
    # only the last scans, after the last temperature sample, wait in vain (NaN in both paths)
    assert stats['computed_waiting'] <= 5
    live = read_bag(out)
    batch = read_bag(ref)
    for topic, keys in VALUE_KEYS.items():
        a, b = live[topic], batch[topic]
        assert len(a['stamp_ns']) == len(b['stamp_ns']) == n_probe, topic
        np.testing.assert_array_equal(a['stamp_ns'], b['stamp_ns'])
        for k in keys:
            np.testing.assert_allclose(
                a[k], b[k], rtol=1e-9, atol=1e-8, equal_nan=True, err_msg=f'{topic} {k}'
            )
    # the comparison is not NaN against NaN: all valid but the ends (no INS before the first
    # scan, no temperature after the last 20 Hz sample)
    u = live['/wind']['twist.twist.linear.x']
    assert np.isfinite(u[1:-5]).all()
    # and it is the true wind of the simulation (independent of both code paths)
    assert abs(np.nanmean(u) - np.mean(res.truth['u'])) < 0.3


def test_live_covariance_uses_the_given_input_sigmas(simulated, tmp_path, domain_id):
    """First-order propagation: every input sigma doubled -> every covariance element x4. The
    live node with doubled sigmas against `windcomp process` with Table 3's: where the node
    computed a sample's own covariance (a replay batch past the refresh period) the ratio is 4
    to rounding; in between it holds the latest one (turbulence moves that by a few %)."""
    from dataclasses import fields

    from wind_node.physics.covariance import InputSigmas

    res, rec, ref = simulated
    base = InputSigmas()
    double = InputSigmas(**{f.name: 2.0 * getattr(base, f.name) for f in fields(InputSigmas)})
    out = tmp_path / 'live2'
    replay_through_graph(domain_id, rec, res.installation, out, sigmas=double)
    live, batch = read_bag(out)['/wind'], read_bag(ref)['/wind']
    cov_live = np.asarray(live['twist.covariance'], float)
    cov_ref = np.asarray(batch['twist.covariance'], float)
    for k in (0, 7, 14, 1, 2, 8):  # var_u, var_v, var_w and the three cross terms (ENU)
        ok = np.isfinite(cov_live[:, k]) & np.isfinite(cov_ref[:, k]) & (np.abs(cov_ref[:, k]) > 0)
        assert ok.sum() > 0.9 * len(ok)
        ratio = cov_live[ok, k] / cov_ref[ok, k]
        assert np.mean(np.abs(ratio - 4.0) < 1e-9) > 0.1, k
        if k in (0, 7):  # the horizontal variances vary slowly: held values stay close
            assert np.all(np.abs(ratio - 4.0) < 0.4), k


@pytest.mark.parametrize('in_process', [True, False])
def test_windcomp_run_replay_records_what_process_gives(simulated, tmp_path, domain_id, in_process):
    """``windcomp run --replay REC --rate 0 --record OUT``, the command of the replay benchmark:
    in-process (the player's payloads handed to the wind node and the recorder on the LocalBus,
    the default) and over DDS (``graph.in_process_inputs: false``). Every input message is
    recorded once, every scan's outputs are there, and they are ``windcomp process``'s."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    res, rec, ref = simulated
    cfg = Path(__file__).resolve().parents[2] / 'config'
    from wind_node.io.config import save_config

    inst_file = tmp_path / 'inst.yaml'
    save_config(res.installation, inst_file)  # the installation `process` used
    graph = tmp_path / 'graph.yaml'
    graph.write_text(
        (cfg / 'graph.yaml')
        .read_text()
        .replace('in_process_inputs: true', f'in_process_inputs: {"true" if in_process else "false"}')
    )
    out = tmp_path / 'replayed'
    run = (
        'import sys, argparse; from wind_node.commands.run import add_arguments, main; '
        'p = argparse.ArgumentParser(); add_arguments(p); sys.exit(main(p.parse_args()))'
    )
    proc = subprocess.run(
        [
            sys.executable,
            '-c',
            run,
            '--config',
            str(inst_file),
            '--graph',
            str(graph),
            '--replay',
            str(rec),
            '--rate',
            '0',
            '--record',
            str(out),
            '--domain-id',
            str(domain_id),
            '--quiet',
            '--no-display',
        ],
        capture_output=True,
        text=True,
        timeout=120,
        env=dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST'),
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    got = read_bag(out)
    inputs = read_bag(rec)
    for topic in INPUT_TOPICS:
        if topic in inputs:  # each once, in the recording's order of stamps
            np.testing.assert_array_equal(
                np.sort(got[topic]['stamp_ns']), np.sort(inputs[topic]['stamp_ns']), err_msg=topic
            )
    batch = read_bag(ref)
    n_probe = len(inputs['/probe/static_pressure']['stamp_ns'])
    for topic, keys in VALUE_KEYS.items():
        a, b = got[topic], batch[topic]
        assert len(a['stamp_ns']) == len(b['stamp_ns']) == n_probe, topic
        order = np.argsort(a['stamp_ns'], kind='stable')
        np.testing.assert_array_equal(a['stamp_ns'][order], b['stamp_ns'])
        for k in keys:
            np.testing.assert_allclose(
                a[k][order], b[k], rtol=1e-9, atol=1e-8, equal_nan=True, err_msg=f'{topic} {k}'
            )
    assert np.isfinite(got['/wind']['twist.twist.linear.x'][1:-5]).all()
    from wind_node.io.bag import BagReader

    # the player's /clock too, one a 10 ms of recorded time; over DDS it is BEST_EFFORT (the
    # contract's QoS), so some may drop at a fast replay; in-process every one is recorded
    with BagReader(out) as r:
        clock = r.message_counts()['/clock']
    assert clock > (0.9 * n_probe if in_process else 0)
    # and the path was the one asked for (the wind node says so on /diagnostics)
    from msgs_adapters import cdr
    from wind_node.live.replay import iter_bag_messages

    said = set()
    for _t, _type, _ns, raw in iter_bag_messages(out, ['/diagnostics']):
        for st in cdr.decode('diagnostic_msgs/msg/DiagnosticArray', [raw])['message'][0].status:
            said.update(kv.value for kv in st.values if kv.key == 'probe_delivery')
    assert said == {'in-process' if in_process else 'DDS'}
