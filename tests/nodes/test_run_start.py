"""`windcomp run` publishes /wind within seconds of its start, on a fresh install (numba's cache
empty: a child process compiles the kernel while the numpy path serves) and on a warm one (the
cache loaded before the graph starts), and says on /diagnostics which estimator path is serving;
the first seconds after a warm start lose nothing (every probe scan and INS sample the simulated
devices wrote is recorded as the simulator made it, and every scan's wind is the simulator's
true wind)."""

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from msgs_adapters import cdr
from msgs_adapters.convert import columns_to_streams
from wind_node.io.bag import read_bag
from wind_node.io.config import load_config
from wind_node.live.graph_assembly import DEFAULT_CONFIG, graph_parameters, simulated_flight
from wind_node.live.replay import iter_bag_messages

ROOT = Path(__file__).resolve().parents[2]
# From "graph up" to the first /wind (the kernel's compile used to sit before "graph up": ~30-60
# s on a fresh install). The interpreter start, imports and the simulated flight before "graph up"
# are printed, not held to a bound: on a host shared by several sessions they take 3-20 s.
FIRST_WIND_AFTER_UP_S = 3.0
# the module's warm run (one `windcomp run` for two tests; tests run one after another, so no
# other graph is up meanwhile)
WARM_DOMAIN_ID = 49
FIRST_SECONDS = 3.0  # the start's window held against the simulator: a GIL held by a load
# beside the running graph made 42 of these 300 scans NaN (docs/performance.md)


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
    up_ns, said, err = None, None, []
    for line in proc.stderr:  # the time each line arrives
        err.append(line)
        if up_ns is None and 'graph up' in line:
            up_ns = time.time_ns()
        m = re.search(r'first /wind ([0-9.]+) s after the process start', line)
        if m and said is None:
            said = (float(m.group(1)), (time.time_ns() - t0) / 1e9)
    proc.stderr.close()
    assert proc.wait(timeout=seconds + 120) == 0, ''.join(err)[-2000:]
    assert up_ns is not None, ''.join(err)
    # its own figure of the first output, against this side's clock: after the spawn, before
    # the line arrived (10-ms ticks of the process start), about when the graph came up
    assert said is not None, ''.join(err)
    assert 0 < said[0] < said[1] + 0.02, said
    assert said[0] > (up_ns - t0) / 1e9 - 1.0, (said, (up_ns - t0) / 1e9)
    wind = read_bag(out)['/wind']
    ok = np.isfinite(wind['twist.twist.linear.x'])
    assert ok.sum() > 50  # it computes real winds, not NaN placeholders
    first_ns = int(np.min(wind['log_time_ns']))
    first_s, after_up_s = (first_ns - t0) / 1e9, (first_ns - up_ns) / 1e9
    paths = []
    for _t, _type, _ns, raw in iter_bag_messages(str(out), ['/diagnostics']):
        for st in cdr.decode('diagnostic_msgs/msg/DiagnosticArray', [raw])['message'][0].status:
            paths.extend(kv.value for kv in st.values if kv.key == 'estimator_path')
    return first_s, after_up_s, paths, out


def test_fresh_install_first_wind_while_the_kernel_compiles(tmp_path, domain_id):
    cache = tmp_path / 'numba-cache'  # nothing compiled: numba's cache is empty
    cache.mkdir()
    first_s, after_up_s, paths, _out = _run(tmp_path, domain_id, cache, 6.0)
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
    # the compile (~30 s of a core, it outlives the run to fill the cache) runs niced: the
    # graph's threads come first
    children = _compile_children(cache)
    assert children, 'no compile child found'
    for pid, nice in children:
        assert nice >= min(19, os.nice(0) + 10), (pid, nice)
        os.kill(pid, signal.SIGTERM)  # this test's own: not left to slow the next tests


def _compile_children(cache: Path) -> list:
    """(pid, nice) of the kernel-compiling processes that use numba cache ``cache``."""
    out = []
    for d in Path('/proc').iterdir():
        if not d.name.isdigit():
            continue
        try:
            if b'kernel.warm_up' not in (d / 'cmdline').read_bytes():
                continue
            if f'NUMBA_CACHE_DIR={cache}'.encode() not in (d / 'environ').read_bytes().split(b'\0'):
                continue
            nice = int((d / 'stat').read_text().rsplit(')', 1)[1].split()[16])  # field 19
        except (OSError, ValueError, IndexError):
            continue
        out.append((int(d.name), nice))
    return out


@pytest.fixture(scope='module')
def warm_run(tmp_path_factory):
    """A `windcomp run --simulate` with the checkout's numba cache: (first_s, after_up_s,
    estimator paths, the recording)."""
    from wind_node.physics import kernel

    if kernel.warm_up() is None:  # the checkout's cache (tests/conftest.py compiled it)
        pytest.skip('numba unavailable')
    return _run(tmp_path_factory.mktemp('warm'), WARM_DOMAIN_ID, None, 6.0)


def test_warm_install_first_wind_from_the_kernel(warm_run):
    first_s, after_up_s, paths, _out = warm_run
    print(
        f'warm install: first /wind {first_s:.2f} s after start, {after_up_s:.2f} s after '
        f'"graph up"; /diagnostics: {paths}'
    )
    assert after_up_s < FIRST_WIND_AFTER_UP_S
    assert paths and set(paths) == {'numba kernel'}  # loaded before the graph started


# (stream, column, tolerance): the recorded value of sample i against the simulator's sample i.
# The tolerances are the devices' encoding resolution and far below a neighbour's difference
# (measured: rate 5e-7 vs 1e-4 rad/s a step, heading 9e-6 vs 2e-4 rad, v_n 5e-4 vs 5e-3 m/s,
# q_c 5e-4 vs 14 Pa), so a lost, doubled or reordered sample cannot pass.
SAME_SAMPLE = (
    ('probe', 'q_ci', 0.05),
    ('probe', 'p_si', 0.05),
    ('attitude', 'p', 1e-5),
    ('attitude', 'heading', 5e-5),
    ('velocity', 'v_n', 2e-3),
)


def test_first_seconds_after_a_warm_start_lose_nothing(warm_run):
    """The first FIRST_SECONDS of the simulated flight, through the drivers and the wind node of
    a warm start, against the simulator (the flight the run flew, from the flight cache): every
    probe scan and INS sample is recorded in order as the simulator made it, and every scan has
    its wind, valid (but the scans stamped before the first INS sample) and the simulator's true
    wind."""
    _first_s, _after_up_s, _paths, out = warm_run
    graph = graph_parameters(DEFAULT_CONFIG)['graph']
    flight = simulated_flight(graph, load_config(DEFAULT_CONFIG)).flight()
    bag = read_bag(out)
    got = columns_to_streams(bag)
    t_probe = flight.streams['probe']['t']
    n = int(np.sum(t_probe - t_probe[0] < FIRST_SECONDS))
    assert n >= 99 * FIRST_SECONDS  # 100 Hz
    for stream, col, tol in SAME_SAMPLE:
        sim = np.asarray(flight.streams[stream]['t'])
        m = int(np.sum(sim - sim[0] < FIRST_SECONDS))
        rec = np.asarray(got[stream][col][:m])
        assert len(rec) == m, (stream, len(rec), m)
        err = np.abs(rec - np.asarray(flight.streams[stream][col][:m]))
        assert err.max() < tol, (stream, col, int(np.argmax(err)), err.max())
    wind = bag['/wind']
    # one wind a scan, in order: the probe's stamps
    np.testing.assert_array_equal(wind['stamp_ns'][:n], got['probe']['t_ns'][:n])
    u = np.asarray(wind['twist.twist.linear.x'][:n])
    v = np.asarray(wind['twist.twist.linear.y'][:n])
    # NaN by the contract: the scans stamped before the first INS sample (no attitude to
    # interpolate at them). That is the first scan, or, when the drivers' first read finds
    # several samples waiting (a loaded host), the first 2-3: the sample clock's first estimate
    # stamps them alike (measured at load 10 on 2 cores: 3 scans at one stamp, before the INS
    # burst's). Every scan after them has its valid wind.
    first_ins = max(got['attitude']['t'][0], got['velocity']['t'][0])
    k = int(np.sum(got['probe']['t'][:n] - inst_delay_s() < first_ins))
    assert k <= 5, k
    assert np.isfinite(u[k:]).all() and np.isfinite(v[k:]).all(), np.flatnonzero(~np.isfinite(u))
    # the truth of the same samples (measured rms 0.2 m/s: the simulated sensors' noise)
    for comp, key in ((u, 'u'), (v, 'v')):
        rms = float(np.sqrt(np.mean((comp[k:] - flight.truth[key][k:n]) ** 2)))
        assert rms < 0.5, (key, rms)


def inst_delay_s() -> float:
    """The installation's pressure delay (s): a scan stamped t is computed at t - delay."""
    return float(load_config(DEFAULT_CONFIG).pressure_delay_s)


def test_default_flight_is_flown_without_scipy():
    """The child process that flies the built-in flight on a fresh install (the start's path)
    imports no scipy: its imports were ~1.7 s of CPU (scipy.interpolate, .spatial, .fft) before
    the simulator's own numpy helpers (tests/sim/test_sim_hermite.py holds them to scipy's)."""
    graph = dict(graph_parameters(DEFAULT_CONFIG)['graph'])
    args = [graph['scenario'], int(graph['seed']), float(graph['duration_scale'])]
    code = (
        'import sys; from wind_node.io.config import load_config; '
        'from wind_node.live.flight_cache import fly; '
        f'f = fly(*{args!r}, load_config({str(DEFAULT_CONFIG)!r}).to_dict()); '
        'print(len(f.streams["probe"]["t"]), sorted(m for m in sys.modules if m.startswith("scipy")))'
    )
    out = subprocess.run(
        [sys.executable, '-c', code],
        capture_output=True,
        text=True,
        check=True,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
    )
    n, mods = out.stdout.split(maxsplit=1)
    assert int(n) > 10000  # the ~3-min flight at 100 Hz
    assert mods.strip() == '[]'


def test_a_fresh_install_does_not_import_numba_before_its_compile(tmp_path):
    """With numba's cache empty (a fresh install) the wind node's computation serves numpy and
    leaves numba unimported (its ~0.5 s of CPU would serve nothing in that run); with the cache
    there it loads the kernel. Each in a fresh interpreter (this one has the kernel loaded)."""
    code = (
        'import sys; from wind_node.live.computation import Computation; '
        'from wind_node.physics import kernel_cache; '
        'from wind_node.physics.installation import Installation; '
        'c = Computation(Installation(), None, 0.1, 0.0); '
        'print(c.compile_later, "numba" in sys.modules, kernel_cache.serving())'
    )

    def run(**env):
        out = subprocess.run(
            [sys.executable, '-c', code],
            capture_output=True,
            text=True,
            check=True,
            env=dict(os.environ, PYTHONPATH=str(ROOT), **env),
        )
        return out.stdout.split(maxsplit=2)

    assert run(NUMBA_CACHE_DIR=str(tmp_path)) == ['True', 'False', 'numpy\n']
    env = {} if 'NUMBA_CACHE_DIR' not in os.environ else {'NUMBA_CACHE_DIR': os.environ['NUMBA_CACHE_DIR']}
    assert run(**env) == ['False', 'True', 'numba kernel\n']
