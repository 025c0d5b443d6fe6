#!/usr/bin/env python3
"""Benchmarks of the live node graph (figures for the README).

    python3 tools/bench_graph.py live   [--seconds 20] [--domain-id 45] [--dds] [--display] [--record]
                                        [--feeder-normal] [--no-wind-reader]
                                        [--compare TREE --repeat 2]
    python3 tools/bench_graph.py replay [--minutes 30] [--domain-id 46] [--no-record] [--dds]
    python3 tools/bench_graph.py start  [--repeat 2] [--domain-id 47] [--start-args "--no-display"]
                                        [--compare /work/main]
    python3 tools/bench_graph.py all

``live``: ``windcomp run`` (a separate process: the probe and INS drivers, the wind node) reads two
pseudo-terminals that this script feeds in real time with a simulated flight ($PSCAN at 100 Hz,
$VNINS + $VNYMR at 100 Hz). Prints the latency from the probe sample stamp to the reception of
/wind by a subscriber in this process (median, 99th percentile, max), the wind node's own
stamp-to-publication latency (from /diagnostics) and the CPU of the graph process as a share of
one core (from /proc, over the measurement window only). The feeder (a forked child) runs at
real-time priority where this user may (SCHED_FIFO 1; ``--feeder-normal``: not), as a device's
UART sends on its own clock whatever the computer's CPUs do; its lateness is printed.
``--no-wind-reader``: this script takes no /wind over DDS (as `windcomp run --record` flies, its
recorder and display in its own process: nobody reads /wind over DDS), only /diagnostics; the
latency is then the wind node's own figures, and the CPU is without the DDS write a reader in
another process costs the wind node's thread.

With ``--compare TREE`` the graph of that checkout runs too, alternating round by round
(``--repeat`` rounds), and the ratios of the medians (p99, CPU) are printed.

``replay``: a simulated flight of ``--minutes`` (cached under /tmp/windcomp-bench) is replayed
with ``windcomp run --replay BAG --rate 0 --record OUT`` (player -> wind node -> recorder, as
fast as the graph takes it; in-process, or over DDS with ``--dds``). Prints the wall time, the speed-up over real time and the messages
lost (input messages and output samples missing from the recorded bag).

``start``: the time from process start (just before the spawn) to the first /wind that a
subscriber in this process receives over loopback DDS, for ``windcomp run`` as a user starts it
(no port: the built-in simulated flight; ``--start-args`` adds options), ``--repeat`` times for
each of: a fresh install (an empty numba cache and an empty windcomp cache: ``NUMBA_CACHE_DIR``
and ``WINDCOMP_CACHE_DIR`` pointed at new empty folders) and a warm one (the checkout's caches,
after one run that fills them), alternating with the baseline: ``python3 -c "import rclpy"``
(interpreter start + rclpy import: what any rclpy node pays before its first message), all in
one invocation. Each run is this script's checkout (PYTHONPATH); ``--compare TREE`` runs another
checkout's ``windcomp`` (PYTHONPATH=TREE) in the same rounds (fresh and warm of each tree one after the other) and prints the ratio of the
medians; the host's load average is printed before each round. Besides the reception, the
time the first outputs left the process (``windcomp run``'s "first /wind" line, from its own
process start): the difference is DDS discovery (Fast DDS: at once, or at the subscriber's next
participant announcement, every 3 s). The children a fresh run leaves behind (the kernel's compile) are ended with it
(its own process group).
"""

from __future__ import annotations

import argparse
import os
import re
import shlex
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
CONFIG = ROOT / 'config' / 'caravan-boom.yaml'
CACHE = Path(tempfile.gettempdir()) / 'windcomp-bench'
# the graph process names its OS threads after their Python names (for the by-thread CPU;
# Python 3.11 does not), then runs `windcomp run`
RUN = (
    'import sys, argparse, ctypes, threading\n'
    'from wind_node.commands.run import add_arguments, main\n'
    '_libc = ctypes.CDLL(None)\n_start = threading.Thread._bootstrap_inner\n'
    'def _named(self):\n'
    '    _libc.prctl(15, self.name[:15].encode(), 0, 0, 0)\n'
    '    _start(self)\n'
    'threading.Thread._bootstrap_inner = _named\n'
    'p = argparse.ArgumentParser(); add_arguments(p); sys.exit(main(p.parse_args()))'
)
ENV = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
# `windcomp run`'s own line: when its first outputs went out (from its process start)
FIRST_LINE = re.compile(r'first /wind ([0-9.]+) s after the process start')


def proc_cpu(pid: int) -> float:
    """utime + stime of a process (all its threads), seconds."""
    with open(f'/proc/{pid}/stat') as fh:
        parts = fh.read().rsplit(')', 1)[1].split()
    return (int(parts[11]) + int(parts[12])) / os.sysconf('SC_CLK_TCK')


def task_cpu(pid: int) -> dict:
    """{thread id: (comm, cpu seconds)} of a process's threads."""
    out = {}
    tick = os.sysconf('SC_CLK_TCK')
    for tid in os.listdir(f'/proc/{pid}/task'):
        try:
            with open(f'/proc/{pid}/task/{tid}/stat') as fh:
                head, rest = fh.read().rsplit(')', 1)
            parts = rest.split()
            out[tid] = (head.split('(', 1)[1], (int(parts[11]) + int(parts[12])) / tick)
        except OSError:
            continue
    return out


def pct(x, q):
    return float(np.percentile(x, q)) if len(x) else float('nan')


# ------------------------------------------------------------------------------------------ live


class FeederProcess:
    """``SimulatedDevices`` written from a forked child: the frames go out on time whatever this
    process (its /wind subscriber, its GIL) is doing, as a real probe and INS send them."""

    def __init__(self, devs, realtime: bool = True) -> None:
        import multiprocessing as mp

        ctx = mp.get_context('fork')  # before any thread of this process (rclpy's) exists
        self.devs, self.realtime = devs, realtime
        self._sched = ctx.Array('c', 64)
        self._go, self._stop = ctx.Event(), ctx.Event()
        self._rx, tx = ctx.Pipe(duplex=False)
        self._proc = ctx.Process(target=self._child, args=(tx,), daemon=True)
        self._proc.start()
        tx.close()
        self.lateness: list = []

    def _child(self, tx) -> None:
        devs = self.devs
        # a device's UART sends on its own clock, whatever the computer's CPUs do: the feeder at
        # real-time priority where allowed (root), so that the graph's load does not make the
        # frames late (its lateness, printed, is in the stamp-based figures)
        how = 'normal priority'
        if self.realtime:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
                how = 'real-time priority (SCHED_FIFO 1)'
            except (AttributeError, PermissionError, OSError) as exc:
                how = f'normal priority (real-time not allowed: {exc.__class__.__name__})'
        self._sched.value = how.encode()[:63]
        self._go.wait()
        if not self._stop.is_set():
            devs.start()
            self._stop.wait()
            devs.stop()
        tx.send(list(devs.lateness))

    def start(self) -> None:
        self._go.set()

    def stop(self) -> list:
        """Ends the feeding; (monotonic s due, s late) of every frame written."""
        self._stop.set()
        self._go.set()
        if self._rx.poll(10.0):
            self.lateness = self._rx.recv()
        self._proc.join(5.0)
        if self._proc.is_alive():
            self._proc.kill()
        self.devs.stop()  # this process's ends of the ptys
        return self.lateness

    @property
    def scheduling(self) -> str:
        return self._sched.value.decode()


def bench_live(
    seconds: float,
    domain_id: int,
    warmup: float = 4.0,
    display: bool = False,
    dds: bool = False,
    record: bool = False,
    tree: Path = ROOT,
    feeder_realtime: bool = True,
    wind_reader: bool = True,
) -> dict:
    """One live run of the graph of checkout ``tree`` (``windcomp run`` with PYTHONPATH=tree)."""
    from rclpy.node import Node

    from msgs_adapters.ros import drain, msg_class, raw_stamp_ns, subscriber_qos
    from wind_node.analysis.sim import get_scenario, simulate
    from wind_node.live.devices import FlightEncoder, SimulatedDevices
    from wind_node.live.graph import Graph

    res = simulate(get_scenario('demo', seed=1))
    enc = FlightEncoder(res.streams, res.truth, devices=('probe', 'ins'))
    tmp = tempfile.TemporaryDirectory(prefix='windcomp-bench-')
    devs = SimulatedDevices(enc, tmp.name, rate=1.0)
    feeder = FeederProcess(devs, feeder_realtime)
    graph = Path(tmp.name) / 'graph.yaml'
    graph.write_text(
        'graph:\n  ros__parameters:\n    drivers: [probe, ins]\n    simulate_when_no_port: false\n'
        '    summary_period_s: 1000.0\n'
        f'    in_process_inputs: {"false" if dds else "true"}\n'
        f'probe_driver:\n  ros__parameters:\n    port: {devs.paths["probe"]}\n    replay: never\n'
        f'ins_driver:\n  ros__parameters:\n    port: {devs.paths["ins"]}\n    replay: never\n'
    )
    total = warmup + seconds + 2.0
    display_args = ['--web-port', '0', '--foxglove-port', '0', '--no-iwg1'] if display else ['--no-display']
    if record:  # the graph's recorder too: every topic into a bag
        display_args += ['--record', str(Path(tmp.name) / 'live_bag')]
    proc = subprocess.Popen(
        [
            sys.executable,
            '-c',
            RUN,
            '--config',
            str(tree / CONFIG.relative_to(ROOT)),
            '--graph',
            str(graph),
            '--duration',
            str(total + 70.0),
            '--domain-id',
            str(domain_id),
            '--quiet',
            *display_args,
        ],
        env={**ENV, **_tree_env(tree)},
        cwd=tree,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    lat: list = []
    pub_lat: list = []
    diag: dict = {}
    serving: list = []  # the wind node's estimator_path, each /diagnostics
    lock = threading.Lock()
    measuring = threading.Event()
    try:
        with Graph(domain_id) as g:
            node = g.add(Node('bench', context=g.context, start_parameter_services=False))
            subs = {}

            # /wind's callback takes the DDS message info too: source_timestamp = when the wind
            # node published it (same host clock). Spun, not polled: a polling loop here would
            # wake thousands of times a second and preempt the graph it measures.
            wtype = msg_class('geometry_msgs/msg/TwistWithCovarianceStamped')

            def on_wind(raw, info):
                now = time.time_ns()
                if measuring.is_set():
                    st = raw_stamp_ns(raw)
                    with lock:
                        lat.append(now - st)
                        pub_lat.append(info['source_timestamp'] - st)

            if wind_reader:
                node.create_subscription(wtype, '/wind', on_wind, subscriber_qos(True), raw=True)

            def on_diag(raw):
                from msgs_adapters import cdr

                for m in drain(subs['d'], raw):
                    try:
                        arr = cdr.decode('diagnostic_msgs/msg/DiagnosticArray', [m])['message'][0]
                    except Exception:  # noqa: BLE001
                        continue
                    for st in arr.status:
                        if st.name.endswith('outputs'):
                            vals = {kv.key: kv.value for kv in st.values}
                            serving.append(vals.get('estimator_path', ''))
                        if st.name.endswith('outputs') and measuring.is_set():
                            for k in vals:
                                if k.startswith(('latency_', 'cpu_')):
                                    diag.setdefault(k, []).append(float(vals[k]))

            subs['d'] = node.create_subscription(
                msg_class('diagnostic_msgs/msg/DiagnosticArray'),
                '/diagnostics',
                on_diag,
                subscriber_qos(False, depth=50),
                raw=True,
            )
            g.start()
            deadline = time.monotonic() + 30
            while node.count_publishers('/wind') < 1 and time.monotonic() < deadline:
                time.sleep(0.05)
            time.sleep(1.0)  # drivers open their ports
            feeder.start()
            time.sleep(warmup)
            # the steady state: numba's kernel serving (it loads beside the graph at start)
            deadline = time.monotonic() + 60.0
            while time.monotonic() < deadline and not (serving and 'loading' not in serving[-1]):
                time.sleep(0.2)
            time.sleep(1.0)
            c0, t0, k0 = proc_cpu(proc.pid), time.monotonic(), task_cpu(proc.pid)
            measuring.set()
            time.sleep(seconds)
            measuring.clear()
            c1, t1, k1 = proc_cpu(proc.pid), time.monotonic(), task_cpu(proc.pid)
    finally:
        written = feeder.stop()
        proc.terminate()  # SIGTERM: `windcomp run` closes its graph and bag cleanly
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()
        tmp.cleanup()
    ms = np.array(lat, float) / 1e6
    pub_ms = np.array(pub_lat, float) / 1e6
    late = np.array([x for due, x in written if t0 <= due < t1], float) * 1e3
    return {
        'samples': len(ms),
        'rate_hz': len(ms) / (t1 - t0),
        'estimator_path': serving[-1] if serving else '?',
        'pub_latency_median_ms': pct(pub_ms, 50),
        'pub_latency_p99_ms': pct(pub_ms, 99),
        'pub_latency_max_ms': float(pub_ms.max()) if len(pub_ms) else float('nan'),
        'latency_median_ms': pct(ms, 50),
        'latency_p99_ms': pct(ms, 99),
        'latency_max_ms': float(ms.max()) if len(ms) else float('nan'),
        'feeder_late_p99_ms': pct(late, 99),
        'feeder_scheduling': feeder.scheduling,
        'feeder_late_max_ms': float(late.max()) if len(late) else float('nan'),
        'node_latency_median_ms': float(np.median(diag.get('latency_median_ms', [np.nan]))),
        'node_latency_p99_ms': float(np.median(diag.get('latency_p99_ms', [np.nan]))),
        'cpu_share_of_one_core': (c1 - c0) / (t1 - t0),
        'node_cpu_us_per_scan': {
            k[4:-12]: float(np.median(v)) for k, v in diag.items() if k.startswith('cpu_')
        },
        'threads': sorted(
            ((k1[t][0], (k1[t][1] - k0.get(t, ('', 0.0))[1]) / (t1 - t0)) for t in k1), key=lambda x: -x[1]
        ),
    }


# ---------------------------------------------------------------------------------------- replay


def long_flight(minutes: float) -> Path:
    """A simulated flight of ``minutes`` as a recording (cached)."""
    from wind_node.analysis.sim import get_scenario, simulate
    from wind_node.analysis.sim import programme as P
    from wind_node.analysis.sim.recording import write_simulation

    out = CACHE / f'flight{minutes:g}min'
    rec = out / 'recording'
    if (rec / 'metadata.yaml').exists():
        return rec
    total = minutes * 60.0
    base = get_scenario('demo', seed=7)
    unit = (
        P.level(120.0),
        P.turn(180.0, 25.0),
        P.level(60.0),
        P.pitch_osc(6),
        P.level(60.0),
        P.yaw_osc(6),
        P.turn(-180.0, 20.0),
    )
    segs = []
    while True:
        segs.extend(unit)
        cfg = base.replace(
            programme=P.Programme(segments=tuple(segs), tas=70.0, heading_deg=90.0, alt=1500.0)
        )
        if P.build(cfg.programme).duration >= total:
            break
    res = simulate(cfg)
    if out.exists():
        import shutil

        shutil.rmtree(out)
    write_simulation(res, str(out))
    return rec


def bench_replay(minutes: float, domain_id: int, record: bool = True, dds: bool = False) -> dict:
    from wind_node.io.bag import BagReader

    rec = long_flight(minutes)
    with BagReader(rec) as r:
        info = r.info()
    counts_in = {t: v['message_count'] for t, v in info['topics'].items()}
    n_probe = counts_in['/probe/static_pressure']
    tmp = tempfile.TemporaryDirectory(prefix='windcomp-bench-')
    out = Path(tmp.name) / 'replayed'
    cmd = [
        sys.executable,
        '-c',
        RUN,
        '--config',
        str(CONFIG),
        '--replay',
        str(rec),
        '--rate',
        '0',
        '--domain-id',
        str(domain_id),
        '--quiet',
        '--no-display',
    ]
    if record:
        cmd += ['--record', str(out)]
    if dds:  # player -> wind node -> recorder over DDS, as before the in-process replay
        graph = Path(tmp.name) / 'graph.yaml'
        graph.write_text('graph:\n  ros__parameters:\n    in_process_inputs: false\n')
        cmd += ['--graph', str(graph)]
    t0 = time.monotonic()
    proc = subprocess.run(cmd, env=ENV, capture_output=True, text=True)
    wall = time.monotonic() - t0
    if proc.returncode != 0:
        raise SystemExit(f'replay failed: {proc.stderr[-1000:]}')
    line = proc.stdout.strip().splitlines()[-1]
    # "run (replay): N samples in X s, ..."
    computed = int(line.split(':')[1].split('samples')[0])
    graph_s = float(line.split(' in ')[1].split(' s')[0])
    result = {
        'flight_s': info['duration_s'],
        'input_messages': sum(counts_in.values()),
        'probe_scans': n_probe,
        'computed': computed,
        'graph_wall_s': graph_s,
        'process_wall_s': wall,
        'speed_up': info['duration_s'] / graph_s,
        'output_samples_lost': n_probe - computed,
    }
    if record:
        with BagReader(out) as r:
            got = r.message_counts()
        result['recorded_wind'] = got.get('/wind', 0)
        result['output_samples_lost'] = n_probe - got.get('/wind', 0)
        result['input_messages_lost'] = sum(max(0, n - got.get(t, 0)) for t, n in counts_in.items())
    tmp.cleanup()
    return result


# ----------------------------------------------------------------------------------------- start


def _kill_group(proc) -> None:
    """End ``proc`` and whatever it started (its own session: the kernel's compile child)."""
    try:
        os.killpg(proc.pid, signal.SIGTERM)
    except (ProcessLookupError, PermissionError):
        return
    try:
        proc.wait(5)
    except subprocess.TimeoutExpired:
        pass
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


def first_wind_s(
    domain_id: int, extra_env: dict, args: list, timeout: float = 90.0, cwd: Path = ROOT
) -> dict:
    """Seconds from the spawn of ``windcomp run ARGS`` to the first /wind received here, and to
    its "graph up" line; the /diagnostics estimator_path of the first seconds."""
    from rclpy.node import Node

    from msgs_adapters.ros import msg_class, subscriber_qos
    from wind_node.live.graph import Graph

    got = threading.Event()
    first = {}
    paths: list = []
    with Graph(domain_id) as g:
        node = g.add(Node('bench_start', context=g.context, start_parameter_services=False))

        def on_wind(_raw):
            if not got.is_set():
                first['wind'] = time.monotonic()
                try:  # CPU of the process by then (load-independent, unlike the wall time)
                    first['cpu'] = proc_cpu(first['pid'])
                except (KeyError, OSError):
                    pass
                got.set()

        def on_diag(raw):
            if b'estimator_path' in raw and not paths:
                from msgs_adapters import cdr

                arr = cdr.decode('diagnostic_msgs/msg/DiagnosticArray', [raw])['message'][0]
                for st in arr.status:
                    paths.extend(kv.value for kv in st.values if kv.key == 'estimator_path')

        node.create_subscription(
            msg_class('geometry_msgs/msg/TwistWithCovarianceStamped'),
            '/wind',
            on_wind,
            subscriber_qos(True),
            raw=True,
        )
        node.create_subscription(
            msg_class('diagnostic_msgs/msg/DiagnosticArray'),
            '/diagnostics',
            on_diag,
            subscriber_qos(False, depth=50),
            raw=True,
        )
        g.start()
        time.sleep(0.5)  # this participant is up before the child's
        # as installed: with the byte-code cache (pip writes it; this host's environment may
        # say PYTHONDONTWRITEBYTECODE, which would compile every module from source each start)
        from bench_process import user_env

        env = user_env(dict(ENV, **extra_env))
        t0 = time.monotonic()
        proc = subprocess.Popen(
            [sys.executable, '-m', 'wind_node', 'run', '--domain-id', str(domain_id), *args],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
            cwd=str(cwd),  # `python3 -m` puts the working directory first on sys.path
        )
        first['pid'] = proc.pid
        up = []

        def watch():
            for line in proc.stderr:
                if 'graph up' in line and not up:
                    up.append(time.monotonic())
                m = FIRST_LINE.search(line)
                if m and 'published' not in first:
                    first['published'] = float(m.group(1))

        th = threading.Thread(target=watch, daemon=True)
        th.start()
        try:
            ok = got.wait(timeout)
            deadline = time.monotonic() + 3.0
            while (not paths or 'published' not in first) and time.monotonic() < deadline:
                time.sleep(0.05)
        finally:
            _kill_group(proc)
            th.join(5)
    if not ok:
        raise SystemExit(f'start: no /wind within {timeout:.0f} s of `windcomp run {" ".join(args)}`')
    return {
        'first_wind_s': first['wind'] - t0,
        'graph_up_s': (up[0] - t0) if up else float('nan'),
        'published_s': first.get('published', float('nan')),
        'cpu_s': first.get('cpu', float('nan')),
        'estimator_path': paths[0] if paths else '?',
    }


def import_rclpy_s() -> tuple:
    """(wall, CPU) seconds of ``python3 -c "import rclpy"``."""
    from bench_process import user_env

    env = user_env(ENV)
    t0 = time.monotonic()
    c0 = os.times()
    subprocess.run([sys.executable, '-c', 'import rclpy'], env=env, check=True)
    c1 = os.times()
    return time.monotonic() - t0, (
        c1.children_user - c0.children_user + c1.children_system - c0.children_system
    )


def _tree_env(tree: Path) -> dict:
    """The environment that runs ``windcomp`` from the checkout ``tree`` (and the run's working
    directory is ``tree``: ``python3 -m`` puts it first on sys.path)."""
    return {'PYTHONPATH': os.pathsep.join(p for p in (str(tree), os.environ.get('PYTHONPATH')) if p)}


def bench_start(domain_id: int, repeat: int, args: list, trees: list) -> dict:
    """{tree: {'fresh': [...], 'warm': [...]}, 'baseline': [...], 'load': [...]}: the runs of
    each checkout alternating, one fresh and one warm of each a
    round, the rclpy baseline between rounds, the host's load average before each round."""
    args = ['--simulate', '--duration', '30', *args]
    out = {'baseline': [], 'load': [], **{t: {'fresh': [], 'warm': []} for t in trees}}
    for tree in trees:  # each checkout's caches filled once (numba's kernel, the simulated flight)
        first_wind_s(domain_id, _tree_env(tree), args, timeout=900.0, cwd=tree)
    for _ in range(repeat):
        out['load'].append(os.getloadavg()[0])
        out['baseline'].append(import_rclpy_s())
        for tree in trees:
            with tempfile.TemporaryDirectory(prefix='windcomp-fresh-') as tmp:
                env = {
                    'NUMBA_CACHE_DIR': os.path.join(tmp, 'numba'),
                    'WINDCOMP_CACHE_DIR': os.path.join(tmp, 'windcomp'),
                    **_tree_env(tree),
                }
                os.makedirs(env['NUMBA_CACHE_DIR'])
                os.makedirs(env['WINDCOMP_CACHE_DIR'])
                out[tree]['fresh'].append(first_wind_s(domain_id, env, args, cwd=tree))
        for tree in trees:
            out[tree]['warm'].append(first_wind_s(domain_id, _tree_env(tree), args, cwd=tree))
    out['load'].append(os.getloadavg()[0])
    return out


def print_live(r: dict, a: argparse.Namespace) -> None:
    """The lines of one live run."""
    print(
        f'live graph at 100 Hz ({r["samples"]} /wind samples in {a.seconds:.0f} s, '
        f'{r["rate_hz"]:.1f} Hz; drivers -> wind node {"over DDS" if a.dds else "in-process"}):'
    )
    if not r['samples']:
        print('  (no DDS reader of /wind in this script: --no-wind-reader)')
    print(
        f'  probe stamp -> /wind published (DDS source timestamp of every sample): median '
        f'{r["pub_latency_median_ms"]:.2f} ms, p99 {r["pub_latency_p99_ms"]:.2f} ms, '
        f'max {r["pub_latency_max_ms"]:.2f} ms (aim: p99 <= 2 ms, issue 16)'
    )
    print(
        f'  (frames written by the feeder (a child of this script, {r["feeder_scheduling"]}) late by p99 '
        f'{r["feeder_late_p99_ms"]:.2f} ms, max '
        f'{r["feeder_late_max_ms"]:.2f} ms: the stamps are the device clocks, so that lateness is in '
        f'the figures above)'
    )
    print(
        f'  (the wind node\'s own /diagnostics, median of its 1-s figures: median '
        f'{r["node_latency_median_ms"]:.2f} ms, p99 {r["node_latency_p99_ms"]:.2f} ms)'
    )
    print(
        f'  probe stamp -> /wind received by a subscriber in another process: median '
        f'{r["latency_median_ms"]:.2f} ms, p99 {r["latency_p99_ms"]:.2f} ms, '
        f'max {r["latency_max_ms"]:.2f} ms'
    )
    extra = (" + display" if a.display else "") + (" + recorder" if a.record else "")
    print(
        f'  CPU of the graph process (drivers + wind node{extra}): '
        f'{100 * r["cpu_share_of_one_core"]:.1f} % of one core (aim: <= 10 %, issue 16)'
    )
    busy = [f'{name} {100 * c:.1f} %' for name, c in r['threads'] if c >= 0.005]
    print(f'  by thread: {", ".join(busy)}')
    phases = ', '.join(f'{k} {v:.0f}' for k, v in r['node_cpu_us_per_scan'].items())
    print(
        f'  wind node CPU per scan (us, its own thread_time figures): {phases}; '
        f'estimator_path: {r["estimator_path"]}'
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('what', choices=('live', 'replay', 'start', 'all'))
    ap.add_argument('--seconds', type=float, default=20.0, help='live: measurement window')
    ap.add_argument('--minutes', type=float, default=30.0, help='replay: flight length')
    ap.add_argument('--no-record', action='store_true', help='replay: without the recorder')
    ap.add_argument('--domain-id', type=int, default=45)
    ap.add_argument('--display', action='store_true', help='live: with the display feeds (no browser)')
    ap.add_argument('--record', action='store_true', help='live: with the recorder (every topic)')
    ap.add_argument(
        '--feeder-normal',
        action='store_true',
        help='live: the feeder at normal priority (default: real-time where allowed, as a UART)',
    )
    ap.add_argument(
        '--no-wind-reader',
        action='store_true',
        help='live: no /wind subscriber here (latency from the wind node\'s /diagnostics only)',
    )
    ap.add_argument(
        '--dds',
        action='store_true',
        help='live: drivers -> wind node over DDS; replay: player -> wind node -> '
        'recorder over DDS (graph.in_process_inputs false)',
    )
    ap.add_argument(
        '--repeat', type=int, default=2, help='start: runs of each kind; live with --compare: rounds'
    )
    ap.add_argument(
        '--start-args',
        default='--no-display',
        help='start: options of `windcomp run` (besides --simulate --duration 30)',
    )
    ap.add_argument(
        '--compare',
        action='append',
        default=[],
        metavar='TREE',
        help='start, live: also run `windcomp` from this checkout (PYTHONPATH=TREE), alternating',
    )
    a = ap.parse_args(argv)
    if a.what in ('live', 'all'):
        trees = [ROOT, *(Path(t).resolve() for t in a.compare)]
        runs = {t: [] for t in trees}
        rounds = a.repeat if len(trees) > 1 else 1
        for k in range(rounds):  # the checkouts alternating, round by round
            for tree in trees:
                load = os.getloadavg()[0]
                r = bench_live(
                    a.seconds,
                    a.domain_id,
                    display=a.display,
                    dds=a.dds,
                    record=a.record,
                    tree=tree,
                    feeder_realtime=not a.feeder_normal,
                    wind_reader=not a.no_wind_reader,
                )
                runs[tree].append(r)
                if len(trees) > 1:
                    print(f'round {k + 1}, {tree} (host load average {load:.1f}):')
                print_live(r, a)
        if len(trees) > 1:
            mine = runs[ROOT]
            for tree in trees[1:]:
                for key, what in (
                    ('pub_latency_p99_ms', 'p99 probe stamp -> /wind published'),
                    ('cpu_share_of_one_core', 'CPU of the graph process'),
                ):
                    ratio = float(np.median([x[key] for x in mine]) / np.median([x[key] for x in runs[tree]]))
                    print(
                        f'  {what}: median of {ROOT.name} / median of {tree.name} = {ratio:.2f} '
                        f'({", ".join(f"{x[key]:.3g}" for x in mine)} against '
                        f'{", ".join(f"{x[key]:.3g}" for x in runs[tree])})'
                    )
    if a.what in ('replay', 'all'):
        r = bench_replay(a.minutes, a.domain_id + 1, record=not a.no_record, dds=a.dds)
        print(
            f'replay of a {r["flight_s"] / 60:.1f}-minute flight ({r["input_messages"]} input '
            f'messages, {r["probe_scans"]} scans) as fast as it goes'
            f'{" with the recorder" if not a.no_record else ""}'
            f'{" over DDS" if a.dds else " in-process"}:'
        )
        print(
            f'  graph time {r["graph_wall_s"]:.1f} s -> {r["speed_up"]:.1f} x real time '
            f'(process wall time {r["process_wall_s"]:.1f} s)'
        )
        lost = f'output samples lost: {r["output_samples_lost"]}'
        if 'input_messages_lost' in r:
            lost += f', input messages lost: {r["input_messages_lost"]}'
        print(f'  {lost}')
    if a.what in ('start', 'all'):
        trees = [ROOT, *(Path(t).resolve() for t in a.compare)]
        r = bench_start(a.domain_id + 2, a.repeat, shlex.split(a.start_args), trees)
        base = [w for w, _c in r['baseline']]
        base_cpu = [c for _w, c in r['baseline']]
        print(
            f'start: `windcomp run --simulate {a.start_args}` -> first /wind received over '
            f'loopback, from process start ({a.repeat} runs each, alternating; host load '
            f'average {", ".join(f"{x:.1f}" for x in r["load"])} on {os.cpu_count()} cores):'
        )
        print(
            f'  baseline `python3 -c "import rclpy"`: '
            f'{", ".join(f"{x:.2f}" for x in base)} s wall (median {np.median(base):.2f} s), '
            f'CPU {", ".join(f"{x:.2f}" for x in base_cpu)} s'
        )
        for tree in trees:
            if len(trees) > 1:
                print(f'  {tree}:')
            medians = {}
            for kind in ('fresh', 'warm'):
                runs = r[tree][kind]
                fw = [x['first_wind_s'] for x in runs]
                pub = [x['published_s'] for x in runs]
                medians[kind] = float(np.median(fw))
                print(
                    f'  {kind} install: first /wind {", ".join(f"{x:.2f}" for x in fw)} s '
                    f'(median {np.median(fw):.2f} s, range {min(fw):.2f}-{max(fw):.2f} s = '
                    f'{np.median(fw) / np.median(base):.1f} x the baseline; aim <= 3 s); process '
                    f'CPU by then {", ".join(format(x["cpu_s"], ".2f") for x in runs)} s (its '
                    f'children not counted); "graph up" '
                    f'{", ".join(format(x["graph_up_s"], ".2f") for x in runs)} s; '
                    f'estimator_path: {runs[0]["estimator_path"]}'
                )
                if all(x != x for x in pub):  # a checkout that does not print the line
                    continue
                print(
                    f'    {kind}: first /wind out of the process (its own line, from its start): '
                    f'{", ".join(f"{x:.2f}" for x in pub)} s (median {np.nanmedian(pub):.2f} s, '
                    f'range {np.nanmin(pub):.2f}-{np.nanmax(pub):.2f} s); the rest to the '
                    f'reception is DDS discovery'
                )
            if tree != ROOT:
                for kind in ('fresh', 'warm'):
                    mine = float(np.median([x['first_wind_s'] for x in r[ROOT][kind]]))
                    line = f'    {kind}: median of {ROOT.name} / median of {tree.name} = {mine / medians[kind]:.2f}'
                    # out of the process: without the DDS discovery, which rounds the reception
                    # up to the other participant's 3-s announcements
                    outs = [
                        [x['published_s'] for x in r[t][kind] if x['published_s'] == x['published_s']]
                        for t in (ROOT, tree)
                    ]
                    if all(outs):
                        line += f' (out of the process: {np.median(outs[0]) / np.median(outs[1]):.2f})'
                    print(line)
    return 0


if __name__ == '__main__':
    sys.exit(main())
