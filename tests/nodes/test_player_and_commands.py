"""``windcomp play`` (recorded timing, rate, loop, /clock) and ``windcomp run`` on a machine
without serial hardware (the simulated flight through the drivers), as the user runs them."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from node_helpers import Collector, wait_until
from rclpy.node import Node
from rclpy.parameter import Parameter

from msgs_adapters.topics import TOPICS
from wind_node.analysis.sim import get_scenario, simulate
from wind_node.analysis.sim.recording import write_simulation
from wind_node.io.bag import BagReader, read_bag
from wind_node.live.graph import Graph
from wind_node.live.player import PlayerNode

CONFIG = Path(__file__).resolve().parents[2] / 'config'
ENV = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')


@pytest.fixture(scope='module')
def recording(tmp_path_factory):
    d = tmp_path_factory.mktemp('play')
    res = simulate(get_scenario('level', seed=2, duration_scale=0.02))
    write_simulation(res, str(d / 'flight'))
    return d / 'flight' / 'recording'


def test_play_keeps_recorded_timing_and_publishes_clock(recording, domain_id):
    ref = read_bag(recording, ['/probe/static_pressure', '/ins/imu'])
    n = len(ref['/probe/static_pressure']['stamp_ns'])
    span = (
        ref['/probe/static_pressure']['stamp_ns'][-1] - ref['/probe/static_pressure']['stamp_ns'][0]
    ) / 1e9
    topics = {
        '/probe/static_pressure': TOPICS['/probe/static_pressure'].msgtype,
        '/ins/imu': 'sensor_msgs/msg/Imu',
        '/clock': 'rosgraph_msgs/msg/Clock',
    }
    rate = 4.0
    with Graph(domain_id) as g:
        col = g.add(Collector(g.context, topics, best_effort={'/clock'}))
        follower = g.add(
            Node('follower', context=g.context, parameter_overrides=[Parameter('use_sim_time', value=True)])
        )
        t0 = time.monotonic()
        player = g.add(
            PlayerNode(
                'player',
                {
                    'bag': str(recording),
                    'rate': rate,
                    'topics': ['/probe/static_pressure', '/ins/imu'],
                    'wait_for_subscribers_s': 5.0,
                },
                context=g.context,
            )
        )
        g.start()
        assert wait_until(lambda: player.done.is_set(), 20)
        elapsed = time.monotonic() - t0
        assert wait_until(lambda: col.count('/probe/static_pressure') == n, 5)
        # (topics arrive on their own DDS readers: the last IMU sample may come after the probe's)
        wait_until(lambda: col.count('/ins/imu') >= len(ref['/ins/imu']['stamp_ns']), 5)
        sim_now = follower.get_clock().now().nanoseconds
    assert span / rate * 0.9 < elapsed < span / rate + 3.0, (elapsed, span / rate)
    got = col.columns('/probe/static_pressure')
    np.testing.assert_array_equal(got['stamp_ns'], ref['/probe/static_pressure']['stamp_ns'])
    assert col.count('/ins/imu') == len(ref['/ins/imu']['stamp_ns'])
    clock = col.columns('/clock')['clock_ns']
    assert len(clock) > 0.8 * span / 0.01 and np.all(np.diff(clock) > 0)
    assert abs(clock[-1] - ref['/probe/static_pressure']['stamp_ns'][-1]) < 20_000_000
    # a node on sim time follows the recording's clock, not the wall clock
    assert abs(sim_now - clock[-1]) < 50_000_000


def test_play_loop(recording, domain_id):
    n = len(read_bag(recording, ['/probe/static_pressure'])['/probe/static_pressure']['stamp_ns'])
    with Graph(domain_id) as g:
        col = g.add(
            Collector(g.context, {'/probe/static_pressure': TOPICS['/probe/static_pressure'].msgtype})
        )
        player = g.add(
            PlayerNode(
                'player',
                {'bag': str(recording), 'rate': 0.0, 'loop': True, 'topics': ['/probe/static_pressure']},
                context=g.context,
            )
        )
        g.start()
        assert wait_until(lambda: col.count('/probe/static_pressure') >= 2 * n + 10, 20)
        assert player.loops >= 2


RUN = (
    'import sys, argparse; from wind_node.commands.run import add_arguments, main; '
    'p = argparse.ArgumentParser(); add_arguments(p); sys.exit(main(p.parse_args()))'
)


def _graph_file(tmp_path):
    g = tmp_path / 'graph.yaml'
    text = (CONFIG / 'graph.yaml').read_text().replace('summary_period_s: 5.0', 'summary_period_s: 1.0')
    g.write_text(text)
    return g


def test_run_without_serial_hardware_flies_the_simulation(tmp_path, domain_id):
    out = tmp_path / 'run_bag'
    proc = subprocess.run(
        [
            sys.executable,
            '-c',
            RUN,
            '--config',
            str(CONFIG / 'caravan-boom.yaml'),
            '--graph',
            str(_graph_file(tmp_path)),
            '--duration',
            '5',
            '--record',
            str(out),
            '--domain-id',
            str(domain_id),
            '--web-port',
            '0',
            '--foxglove-port',
            '0',
            '--no-iwg1',
        ],
        capture_output=True,
        text=True,
        timeout=60,
        env=ENV,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert 'simulated "demo" flight' in proc.stderr and 'through the drivers' in proc.stderr
    assert 'cabin display on http://127.0.0.1:' in proc.stderr  # the graph serves the display itself
    lines = [ln for ln in proc.stderr.splitlines() if ' Hz, ' in ln]
    assert len(lines) >= 3 and 'probe:live ins:live aimms:live' in lines[-1]
    info = BagReader(out).info()  # a complete bag: no recovery needed
    assert info['complete']
    counts = {t: v['message_count'] for t, v in info['topics'].items()}
    assert counts['/wind'] >= 350 and counts['/probe/static_pressure'] >= counts['/wind']
    for topic in ('/air_data/flow', '/ins/imu', '/ins/velocity', '/aimms/wind', '/diagnostics'):
        assert counts.get(topic, 0) > 0, topic
    # the recorder takes the graph's own topics from the bus, each message once (the display
    # subscribes to them over DDS as well): every sample the wind node computed, no more
    computed = int(proc.stdout.split('run (simulate): ')[1].split(' samples')[0])
    assert counts['/wind'] == counts['/air_data/flow'] == computed
    bag = read_bag(out, ['/wind', '/ins/imu', '/ins/velocity'])
    w = bag['/wind']
    u, v = w['twist.twist.linear.x'], w['twist.twist.linear.y']
    # a scan stamped before the first INS sample has nothing to be aligned with: NaN by design
    # (on a loaded host the drivers' first read can find 2-3 scans waiting, stamped before it)
    first_ins = max(int(np.min(bag[t]['stamp_ns'])) for t in ('/ins/imu', '/ins/velocity'))
    late = w['stamp_ns'] >= first_ins
    assert np.count_nonzero(~late) <= 5
    ok = np.isfinite(u)
    assert ok[late].mean() > 0.99
    # the demo's wind: 6-12 m/s from 250-260 deg
    frm = np.degrees(np.arctan2(-u[ok], -v[ok])) % 360
    assert 235 < np.median(frm) < 275 and 4 < np.median(np.hypot(u[ok], v[ok])) < 14


def test_run_stops_cleanly_on_sigterm(tmp_path, domain_id):
    out = tmp_path / 'term_bag'
    proc = subprocess.Popen(
        [
            sys.executable,
            '-c',
            RUN,
            '--config',
            str(CONFIG / 'caravan-boom.yaml'),
            '--graph',
            str(_graph_file(tmp_path)),
            '--record',
            str(out),
            '--domain-id',
            str(domain_id),
            '--no-display',
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
    )
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not (out / 'metadata.yaml').exists():
            time.sleep(0.1)
            if out.exists() and any(out.glob('*.mcap')) and time.monotonic() > deadline - 26:
                break
        time.sleep(2.0)
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, stderr[-2000:]
    assert 'run (simulate)' in stdout
    assert BagReader(out).info()['complete']


WINDCOMP = 'import sys; from wind_node.cli import main; sys.exit(main(sys.argv[1:]))'


@pytest.mark.parametrize('case', ['installation', 'driver_parameter', 'missing_bag'])
def test_run_rejects_bad_input_with_one_line(tmp_path, case):
    cfg = tmp_path / 'cfg.yaml'
    base = (CONFIG / 'caravan-boom.yaml').read_text()
    extra = []
    if case == 'installation':
        cfg.write_text(base.replace('lever_arm: [', 'lever_arm: [9, '))
        want = 'lever_arm'
    elif case == 'driver_parameter':
        cfg.write_text(base + '\nprobe_driver:\n  ros__parameters:\n    baud: fast\n')
        want = 'baud'
    else:
        cfg.write_text(base)
        extra = ['--replay', str(tmp_path / 'nothing')]
        want = 'no such recording'
    proc = subprocess.run(
        [
            sys.executable,
            '-c',
            WINDCOMP,
            'run',
            '--config',
            str(cfg),
            '--duration',
            '1',
            '--domain-id',
            '48',
            '--no-display',
        ]
        + extra,
        capture_output=True,
        text=True,
        timeout=30,
        env=ENV,
    )
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and want in lines[0], lines


SLOW_READER = r"""
import sys, time
from wind_node.live.graph import Graph
from node_helpers import Collector
domain, n, topic, msgtype = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3], sys.argv[4]
with Graph(domain) as g:
    col = g.add(Collector(g.context, {topic: msgtype}))
    print('ready', flush=True)
    time.sleep(3.0)  # subscribed (DDS fills this reader's history) but taking nothing
    g.start()
    t_end = time.monotonic() + 60
    while col.count(topic) < n and time.monotonic() < t_end:
        time.sleep(0.05)
    time.sleep(0.5)
    got = col.columns(topic)['stamp_ns']
    print('got', len(got), int(got.sum()) if len(got) else 0, flush=True)
"""


def test_play_as_fast_as_it_goes_loses_nothing_to_a_reader_that_falls_behind(tmp_path, domain_id):
    """Rate 0 into a reader in another process that takes nothing for 3 s: once its DDS history
    (5000 samples) is full, a KEEP_LAST writer (here of depth 100) overwrites what the reader has
    not acknowledged; the player's RELIABLE KEEP_ALL publishers make DDS hold the player back
    instead, so every message arrives, whatever qos_depth says."""
    res = simulate(get_scenario('level', seed=4, duration_scale=0.25))
    write_simulation(res, str(tmp_path / 'flight'))
    recording = tmp_path / 'flight' / 'recording'
    topic = '/probe/static_pressure'
    ref = read_bag(recording, [topic])[topic]['stamp_ns']
    n = len(ref)
    assert n > 6000  # more than the reader's history holds
    env = dict(
        ENV, PYTHONPATH=os.pathsep.join([str(Path(__file__).resolve().parent), ENV.get('PYTHONPATH', '')])
    )
    child = subprocess.Popen(
        [sys.executable, '-c', SLOW_READER, str(domain_id), str(n), topic, TOPICS[topic].msgtype],
        env=env,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert child.stdout.readline().strip() == 'ready'
        with Graph(domain_id) as g:
            player = g.add(
                PlayerNode(
                    'player',
                    {
                        'bag': str(recording),
                        'rate': 0.0,
                        'topics': [topic],
                        'clock': False,
                        'qos_depth': 100,
                        'wait_for_subscribers_s': 10.0,
                    },
                    context=g.context,
                )
            )
            g.start()
            assert wait_until(lambda: player.done.is_set(), 60), 'player did not finish'
            out, _ = child.communicate(timeout=90)
    finally:
        if child.poll() is None:
            child.kill()
    words = out.split()
    assert words[0] == 'got', out
    assert int(words[1]) == n, f'{words[1]} of {n} arrived'
    assert int(words[2]) == int(ref.sum())
