#!/usr/bin/env python3
"""Benchmark of the cabin display: what it costs the graph and how late the screen is.

Prints:
- decode+ingest cost per message in the ROS callback (µs), per topic type;
- IWG1 formatting cost (µs), and the IWG1 1-s means: one 0.1-s batch of the ten IWG1 topics at
  100 Hz decoded and binned (what the display adds a batch), against the page's own decoding of
  the newest message of each topic (the baseline, same invocation);
- latency from sample stamp to an SSE client (ms) with N browsers-worth of SSE clients
  connected, one of them stuck (never reads);
- latency from sample stamp to pixels in headless Chromium (ms), measured in the page at
  the animation frame after the DOM update (needs Debian's `chromium`);
- CPU time of this process per second of wall time while serving.

A publisher in this process stamps /wind and /air_data/flow with the wall clock at
`--rate` Hz, so latency = receive wall time − header stamp (same clock).  Loopback only.

    python3 tools/bench_display.py [--seconds 10] [--rate 100] [--clients 8] [--no-browser]
                                   [--graph-seconds 20]

- the CPU the display adds to the real graph (player → wind node → display) replaying a
  simulated flight at real time.
"""

from __future__ import annotations

import argparse
import math
import os
import socket
import statistics
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / 'tests' / 'display'))
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')


def pct(xs, q):
    xs = sorted(xs)
    if not xs:
        return math.nan
    k = min(len(xs) - 1, max(0, int(round(q / 100.0 * (len(xs) - 1)))))
    return xs[k]


def line(name, xs, unit):
    if not xs:
        print(f'{name:44s} no samples')
        return
    print(
        f'{name:44s} n={len(xs):6d}  median {statistics.median(xs):8.2f} {unit}  '
        f'p95 {pct(xs, 95):8.2f}  p99 {pct(xs, 99):8.2f}  max {max(xs):8.2f}'
    )


def bench_ingest(n: int) -> None:
    from display_helpers import make_messages, ncar_table

    from wind_node.live.display.iwg1 import format_iwg1
    from wind_node.live.display.params import DisplayParams
    from wind_node.live.display.state import DisplayState

    tab = ncar_table()
    msgs = make_messages(tab)
    st = DisplayState(DisplayParams())
    by_topic: dict[str, list[bytes]] = {}
    for _, topic, raw in msgs:
        by_topic.setdefault(topic, []).append(raw)
    print('--- ROS callback cost (rosbags decode + state update), per message')
    for topic, raws in by_topic.items():
        k = len(raws)
        t0 = time.perf_counter()
        for i in range(n):
            st.ingest_raw(topic, raws[i % k], means=False)
        dt = (time.perf_counter() - t0) / n * 1e6
        print(f'{topic:44s} {dt:8.1f} µs')
    from test_display_iwg1_means import messages

    from wind_node.live.display.iwg1_mean import derive

    sample = derive(
        1797780186,
        {
            'lat': 45.5,
            'lon': 10.0,
            'alt_m': 9000.0,
            'p_s': 50000.0,
            'q_c': 20000.0,
            'rh': 0.6,
            'T_s_c': -20.0,
            'u': 10.0,
            'v': -5.0,
            'heading_deg': 0.0,
            'v_e': 26.0,
            'v_n': 147.7,
        },
    )
    t0 = time.perf_counter()
    for _ in range(n):
        format_iwg1(sample)
    print(f'{"IWG1 format_iwg1":44s} {(time.perf_counter() - t0) / n * 1e6:8.1f} µs')
    msgs = messages()  # 3 s of the ten IWG1 topics at 100 Hz
    batches = [{t: raws[i : i + 10] for t, raws in msgs.items()} for i in range(0, 300, 10)]
    reps = max(1, n // 300)
    t0 = time.perf_counter()
    for _ in range(reps):
        for b in batches:
            for t, raws in b.items():
                if raws:
                    st.ingest_raw(t, raws[-1], means=False)
    base = (time.perf_counter() - t0) / (reps * len(batches)) * 1e6
    t0 = time.perf_counter()
    for _ in range(reps):
        for k, b in enumerate(batches):
            st.ingest_means_of(b)
            if k % 5 == 4:  # the sender's flush, every 0.5 s
                st._flush_means()
    means = (time.perf_counter() - t0) / (reps * len(batches)) * 1e6
    print(f'{"page: newest of each IWG1 topic, per batch":44s} {base:8.1f} µs  (baseline)')
    print(
        f'{"IWG1 1-s means: all 10 msgs x 10 topics/batch":44s} {means:8.1f} µs  '
        f'= {means / base:.2f}x baseline; {means * 10 / 1e4:.2f} % of a core at 10 batches/s'
    )
    t0 = time.perf_counter()
    for _ in range(n // 10):
        st.snapshot(since_seq=st.point_seq - 2)
    print(
        f'{"snapshot (one SSE update, before JSON)":44s} '
        f'{(time.perf_counter() - t0) / (n // 10) * 1e6:8.1f} µs'
    )


def bench_live(seconds: float, rate: float, clients: int, browser: bool, domain: int) -> None:
    from display_helpers import Chromium, Graph, SSEClient, chromium_path, wait_until
    from geometry_msgs.msg import TwistWithCovarianceStamped, Vector3Stamped

    from wind_node.live.display import start_display

    graph = Graph(domain_id=domain)
    handle = b = None
    stop = threading.Event()
    sse_lat: list[float] = []
    threads = []
    stuck = None
    try:
        iwg1_rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        iwg1_rx.bind(('127.0.0.1', 0))
        handle = start_display(
            graph.ctx, {'web_port': 0, 'iwg1_port': iwg1_rx.getsockname()[1], 'foxglove_port': 0}
        )
        node = graph.node('bench_pub')
        pw = node.create_publisher(TwistWithCovarianceStamped, '/wind', 50)
        pf = node.create_publisher(Vector3Stamped, '/air_data/flow', 50)
        wait_until(lambda: pw.get_subscription_count() > 0, 10, what='display subscribed')
        url = handle.web_url

        def sse_reader():
            c = SSEClient(url, timeout=10)
            last_t = None
            while not stop.is_set():
                try:
                    ev, data = c.next_event()
                except (EOFError, OSError):
                    return
                g = data.get('groups') if ev == 'update' else None
                w = g.get('wind') if g else None
                if w and w['t'] != last_t:
                    last_t = w['t']
                    sse_lat.append((time.time() - w['t']) * 1000.0)
            c.close()

        for _ in range(clients):
            th = threading.Thread(target=sse_reader, daemon=True)
            th.start()
            threads.append(th)
        stuck = socket.create_connection(('127.0.0.1', handle.web_port))
        stuck.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 2048)
        stuck.sendall(b'GET /api/stream HTTP/1.1\r\nHost: x\r\n\r\n')  # never read
        page = None
        if browser:
            if chromium_path() is None:
                print(
                    'chromium not installed: browser latency skipped '
                    '(apt-get install -y --no-install-recommends chromium fonts-liberation)'
                )
            else:
                b = Chromium(1600, 900)
                page = b.open(url)
                wait_until(lambda: page.eval('window.windcomp ? window.windcomp.inits : 0'), 30, what='page')

        period = 1.0 / rate
        n_pub = 0
        cpu0, wall0 = time.process_time(), time.monotonic()
        nxt = time.monotonic()
        while time.monotonic() - wall0 < seconds:
            now = time.time()
            m = TwistWithCovarianceStamped()
            m.header.frame_id = 'enu'
            m.header.stamp.sec = int(now)
            m.header.stamp.nanosec = int((now - int(now)) * 1e9)
            m.twist.twist.linear.x = -5.0 + math.sin(n_pub / 50.0)
            m.twist.twist.linear.y = -8.0
            m.twist.twist.linear.z = 0.1
            pw.publish(m)
            f = Vector3Stamped()
            f.header = m.header
            f.vector.x, f.vector.y, f.vector.z = 200.0, 0.04, -0.002
            pf.publish(f)
            n_pub += 1
            nxt += period
            time.sleep(max(0.0, nxt - time.monotonic()))
        cpu = time.process_time() - cpu0
        wall = time.monotonic() - wall0
        browser_lat = page.eval('window.windcomp.latencies') if page else []
        counts = handle.state.counts()
        print(
            f'--- live: {n_pub} samples at {rate:g} Hz for {wall:.1f} s, '
            f'{clients} SSE clients + 1 stuck' + (' + Chromium' if page else '')
        )
        print(
            f'display received /wind {counts["/wind"]["received"]}/{n_pub}, '
            f'/air_data/flow {counts["/air_data/flow"]["received"]}/{n_pub}; '
            f'SSE pushes {handle.node.web.pushes}, dropped for slow clients '
            f'{handle.node.web.hub.dropped()}'
        )
        print(f'IWG1 packets sent {handle.iwg1_sender.sent}, errors {handle.iwg1_sender.errors}')
        line('latency stamp -> SSE client (Python)', sse_lat, 'ms')
        if page:
            # Drop the first second (page warm-up).
            line('latency stamp -> Chromium frame', browser_lat[10:], 'ms')
        print(
            f'{"process CPU (publisher + display + clients)":44s} ' f'{cpu / wall * 100:6.1f} % of one core'
        )
    finally:
        stop.set()
        if stuck is not None:
            stuck.close()
        if b is not None:
            b.close()
        if handle is not None:
            handle.stop()
        for th in threads:
            th.join(timeout=3)
        graph.close()


def _thread_cpu_s(native_id: int) -> float:
    """utime + stime of one thread of this process (Linux /proc), seconds."""
    with open(f'/proc/self/task/{native_id}/stat') as f:
        parts = f.read().rsplit(')', 1)[1].split()
    return (int(parts[11]) + int(parts[12])) / os.sysconf('SC_CLK_TCK')


def bench_graph(seconds: float, domain: int, browser: bool) -> None:
    """CPU of the whole process (player + wind node + recorder-free graph) with and without
    the display, replaying a simulated flight at real time; plus the display spin thread."""
    import tempfile

    from display_helpers import Chromium, Graph, chromium_path, wait_until

    from wind_node.analysis.sim import get_scenario, simulate
    from wind_node.analysis.sim.recording import write_recording
    from wind_node.live.display import start_display
    from wind_node.live.player import PlayerNode
    from wind_node.live.wind import WindNode

    sim = simulate(get_scenario('level', seed=1, duration_scale=seconds / 300.0))
    bag = os.path.join(tempfile.mkdtemp(prefix='bench-display-'), 'recording')
    write_recording(sim.streams, bag)
    print(
        f'--- real graph: simulated level leg of {seconds:g} s played at real time ' '(probe/INS 100-200 Hz)'
    )
    for with_display in (False, True):
        graph = Graph(domain_id=domain)
        handle = b = None
        try:
            if with_display:
                sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                sink.bind(('127.0.0.1', 0))  # IWG1 goes somewhere real
                handle = start_display(
                    graph.ctx, {'web_port': 0, 'iwg1_port': sink.getsockname()[1], 'foxglove_port': 0}
                )
                if browser and chromium_path():
                    b = Chromium(1600, 900)
                    page = b.open(handle.web_url)
                    wait_until(
                        lambda: page.eval('window.windcomp ? window.windcomp.inits : 0'), 30, what='page'
                    )
            wind = WindNode(sim.installation, context=graph.ctx)
            graph.spin(wind)
            cpu0, wall0 = time.process_time(), time.monotonic()
            spin0 = None
            if handle is not None:
                spin0 = _thread_cpu_s(handle._thread.native_id)
            player = PlayerNode(params={'bag': bag, 'rate': 1.0}, context=graph.ctx)
            graph.spin(player)
            player.done.wait(seconds * 3 + 30)
            cpu, wall = time.process_time() - cpu0, time.monotonic() - wall0
            label = 'with display' + (' + Chromium' if b else '') if with_display else 'without display'
            print(f'{label:44s} process CPU {cpu / wall * 100:6.1f} % of one core ' f'over {wall:.1f} s')
            if spin0 is not None:
                spin = _thread_cpu_s(handle._thread.native_id) - spin0
                c = handle.state.counts()
                print(
                    f'{"  display ROS spin thread":44s} {spin / wall * 100:6.1f} % of one core; '
                    f'/wind received {c["/wind"]["received"]}'
                )
        finally:
            if b is not None:
                b.close()
            if handle is not None:
                handle.stop()
            graph.close()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seconds', type=float, default=10.0)
    ap.add_argument('--rate', type=float, default=100.0, help='/wind rate, Hz')
    ap.add_argument('--clients', type=int, default=8, help='SSE clients besides the browser')
    ap.add_argument('--no-browser', action='store_true')
    ap.add_argument('--domain-id', type=int, default=60)
    ap.add_argument('--ingest-n', type=int, default=20000)
    ap.add_argument(
        '--graph-seconds', type=float, default=20.0, help='length of the real-graph replay (0 = skip)'
    )
    a = ap.parse_args()
    bench_ingest(a.ingest_n)
    bench_live(a.seconds, a.rate, a.clients, not a.no_browser, a.domain_id)
    if a.graph_seconds > 0:
        bench_graph(a.graph_seconds, a.domain_id + 1, not a.no_browser)
    return 0


if __name__ == '__main__':
    sys.exit(main())
