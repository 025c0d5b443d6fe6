"""`windcomp run` publishes /wind within seconds of its start, on a fresh install (numba's cache
empty: a child process compiles the kernel while the numpy path serves) and on a warm one (the
cache loaded before the graph starts), and says on /diagnostics which estimator path is serving."""

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from msgs_adapters import cdr
from wind_node.io.bag import read_bag
from wind_node.live.replay import iter_bag_messages

ROOT = Path(__file__).resolve().parents[2]
# From "graph up" to the first /wind (the kernel's compile used to sit before "graph up": ~30-60
# s on a fresh install). The interpreter start, imports and the simulated flight before "graph up"
# are printed, not held to a bound: on a host shared by several sessions they take 3-20 s.
FIRST_WIND_AFTER_UP_S = 3.0


def _run(tmp_path, domain_id, cache_dir, seconds):
    out = tmp_path / f'rec-{domain_id}'
    env = dict(
        os.environ,
        ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
        PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get('PYTHONPATH', ''),
    )
    if cache_dir is not None:
        env['NUMBA_CACHE_DIR'] = str(cache_dir)
    t0 = time.time_ns()
    proc = subprocess.Popen(
        [
            sys.executable,
            '-m',
            'wind_node',
            'run',
            '--simulate',
            '--duration',
            str(seconds),
            '--record',
            str(out),
            '--no-display',
            '--domain-id',
            str(domain_id),
        ],
        stderr=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        text=True,
        env=env,
    )
    up_ns, err = None, []
    for line in proc.stderr:  # the time each line arrives
        err.append(line)
        if up_ns is None and 'graph up' in line:
            up_ns = time.time_ns()
    assert proc.wait(timeout=seconds + 120) == 0, ''.join(err)[-2000:]
    assert up_ns is not None, ''.join(err)
    wind = read_bag(out)['/wind']
    ok = np.isfinite(wind['twist.twist.linear.x'])
    assert ok.sum() > 50  # it computes real winds, not NaN placeholders
    first_ns = int(np.min(wind['log_time_ns']))
    first_s, after_up_s = (first_ns - t0) / 1e9, (first_ns - up_ns) / 1e9
    paths = []
    for _t, _type, _ns, raw in iter_bag_messages(str(out), ['/diagnostics']):
        for st in cdr.decode('diagnostic_msgs/msg/DiagnosticArray', [raw])['message'][0].status:
            paths.extend(kv.value for kv in st.values if kv.key == 'estimator_path')
    return first_s, after_up_s, paths


def test_fresh_install_first_wind_while_the_kernel_compiles(tmp_path, domain_id):
    cache = tmp_path / 'numba-cache'  # nothing compiled: numba's cache is empty
    cache.mkdir()
    first_s, after_up_s, paths = _run(tmp_path, domain_id, cache, 6.0)
    print(
        f'fresh install: first /wind {first_s:.2f} s after start, {after_up_s:.2f} s after '
        f'"graph up"; /diagnostics: {paths}'
    )
    assert after_up_s < FIRST_WIND_AFTER_UP_S
    # the graph served while the kernel was still compiling (before, it waited for the compile)
    # (a /diagnostics before the first output, on a slow host, says 'numpy': the compile starts
    # after the first output)
    started = [p for p in paths if p != 'numpy']
    assert started and started[0] == 'numpy (kernel compiling in a child process)', paths
    assert set(started) <= {
        'numpy (kernel compiling in a child process)',
        'numpy (kernel compiled: used from the next start)',
    }


def test_warm_install_first_wind_from_the_kernel(tmp_path, domain_id):
    from wind_node.physics import kernel

    if kernel.warm_up() is None:  # the checkout's cache (tests/conftest.py compiled it)
        pytest.skip('numba unavailable')
    first_s, after_up_s, paths = _run(tmp_path, domain_id, None, 6.0)
    print(
        f'warm install: first /wind {first_s:.2f} s after start, {after_up_s:.2f} s after '
        f'"graph up"; /diagnostics: {paths}'
    )
    assert after_up_s < FIRST_WIND_AFTER_UP_S
    assert paths and set(paths) == {'numba kernel'}  # loaded before the graph started
