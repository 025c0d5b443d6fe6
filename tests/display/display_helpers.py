"""Helpers for the display tests: an NCAR-based recording, a replayer, a recorder,
a ROS graph fixture and a headless-Chromium (DevTools protocol) driver.

The recording is made from the real NSF/NCAR GV excerpt in ../shared/data: its wind
(WSC/WDC → u, v), airspeed and flow angles, pressures, temperatures and position are the
values the wind node would publish, so what the display shows can be checked against
NCAR's own numbers.
"""

from __future__ import annotations

import base64
import json
import math
import os
import shutil
import socket
import subprocess
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

REPO = Path(__file__).resolve().parents[2]
NCAR_FILE = REPO.parent / 'shared' / 'data' / 'ncar-gv-rafdata.nc'
ARTIFACTS = Path(__file__).resolve().parent / 'artifacts'
EPOCH_2013_10_01 = 1380585600  # 2013-10-01T00:00:00Z

TYPES = {
    '/wind': 'geometry_msgs/msg/TwistWithCovarianceStamped',
    '/air_data/flow': 'geometry_msgs/msg/Vector3Stamped',
    '/air_data/static_pressure': 'sensor_msgs/msg/FluidPressure',
    '/air_data/dynamic_pressure': 'sensor_msgs/msg/FluidPressure',
    '/air_data/static_temperature': 'sensor_msgs/msg/Temperature',
    '/air/total_temperature': 'sensor_msgs/msg/Temperature',
    '/ins/fix': 'sensor_msgs/msg/NavSatFix',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
}
# Wind covariance of the synthetic recording (m²/s²): σu = 0.3, σv = 0.4, σw = 0.15.
COV_UU, COV_VV, COV_WW = 0.09, 0.16, 0.0225
# The diagnostics the recording carries, with the colour the page must show.
DIAG_STREAMS = [('probe', 0, 'ok'), ('ins', 1, 'warn'), ('humidity', 2, 'error')]


def ncar_table(n: int | None = None) -> dict[str, np.ndarray]:
    """The NCAR excerpt as float64 columns; `t` = epoch seconds. Skips if the file is absent."""
    import pytest
    from scipy.io import netcdf_file

    if not NCAR_FILE.exists():
        pytest.skip(f'NCAR recording not found at {NCAR_FILE}')
    with netcdf_file(str(NCAR_FILE), 'r', mmap=False) as f:
        cols = {
            k: np.asarray(f.variables[k].data, dtype=np.float64).copy()
            for k in (
                'Time',
                'WDC',
                'WSC',
                'TASX',
                'ATTACK',
                'SSLIP',
                'PSXC',
                'QCXC',
                'ATX',
                'RTH1',
                'GGALT',
                'LATC',
                'LONC',
            )
        }
    cols['t'] = EPOCH_2013_10_01 + cols.pop('Time')
    # Components from NCAR's speed and FROM-direction (meteorological convention).
    d = np.radians(cols['WDC'])
    cols['u'] = -cols['WSC'] * np.sin(d)
    cols['v'] = -cols['WSC'] * np.cos(d)
    cols['w'] = 0.8 * np.sin(2 * np.pi * (cols['t'] - cols['t'][0]) / 23.0)  # no WIC in file
    if n is not None:
        cols = {k: v[:n] for k, v in cols.items()}
    return cols


_TS = None


def _typestore():
    global _TS
    if _TS is None:
        from rosbags.typesys import Stores, get_typestore

        _TS = get_typestore(Stores.ROS2_JAZZY)
    return _TS


def make_messages(table: dict[str, np.ndarray]) -> list[tuple[int, str, bytes]]:
    """(stamp_ns, topic, CDR bytes) for every record, in time order, serialized by rosbags."""
    ts = _typestore()
    T = ts.types
    out = []
    for i in range(len(table['t'])):
        t = float(table['t'][i])
        sec = int(math.floor(t))
        nsec = int(round((t - sec) * 1e9))
        stamp_ns = sec * 1_000_000_000 + nsec

        def hdr(frame):
            return T['std_msgs/msg/Header'](
                stamp=T['builtin_interfaces/msg/Time'](sec=sec, nanosec=nsec), frame_id=frame
            )

        V3 = T['geometry_msgs/msg/Vector3']
        cov = np.zeros(36)
        cov[0], cov[7], cov[14] = COV_UU, COV_VV, COV_WW
        cov[21] = cov[28] = cov[35] = -1.0
        wind = T['geometry_msgs/msg/TwistWithCovarianceStamped'](
            header=hdr('enu'),
            twist=T['geometry_msgs/msg/TwistWithCovariance'](
                twist=T['geometry_msgs/msg/Twist'](
                    linear=V3(x=table['u'][i], y=table['v'][i], z=table['w'][i]),
                    angular=V3(x=0.0, y=0.0, z=0.0),
                ),
                covariance=cov,
            ),
        )
        flow = T['geometry_msgs/msg/Vector3Stamped'](
            header=hdr('base_link'),
            vector=V3(
                x=table['TASX'][i], y=math.radians(table['ATTACK'][i]), z=math.radians(table['SSLIP'][i])
            ),
        )
        FP = T['sensor_msgs/msg/FluidPressure']
        TT = T['sensor_msgs/msg/Temperature']
        msgs = {
            '/wind': wind,
            '/air_data/flow': flow,
            '/air_data/static_pressure': FP(
                header=hdr('probe'), fluid_pressure=table['PSXC'][i] * 100.0, variance=0.0
            ),
            '/air_data/dynamic_pressure': FP(
                header=hdr('probe'), fluid_pressure=table['QCXC'][i] * 100.0, variance=0.0
            ),
            '/air_data/static_temperature': TT(
                header=hdr('probe'), temperature=table['ATX'][i], variance=0.0
            ),
            '/air/total_temperature': TT(header=hdr('probe'), temperature=table['RTH1'][i], variance=0.0),
            '/ins/fix': T['sensor_msgs/msg/NavSatFix'](
                header=hdr('gps'),
                status=T['sensor_msgs/msg/NavSatStatus'](status=0, service=1),
                latitude=table['LATC'][i],
                longitude=table['LONC'][i],
                altitude=table['GGALT'][i],
                position_covariance=np.zeros(9),
                position_covariance_type=0,
            ),
            '/diagnostics': T['diagnostic_msgs/msg/DiagnosticArray'](
                header=hdr(''),
                status=[
                    T['diagnostic_msgs/msg/DiagnosticStatus'](
                        level=lvl,
                        name=name,
                        message='' if lvl == 0 else 'test level',
                        hardware_id='',
                        values=[
                            T['diagnostic_msgs/msg/KeyValue'](key='rate_hz', value='100.0'),
                            T['diagnostic_msgs/msg/KeyValue'](key='age_s', value='0.01'),
                            T['diagnostic_msgs/msg/KeyValue'](key='rejected', value=str(7 * lvl)),
                        ],
                    )
                    for name, lvl, _ in DIAG_STREAMS
                ],
            ),
        }
        for topic, msg in msgs.items():
            out.append((stamp_ns, topic, bytes(ts.serialize_cdr(msg, TYPES[topic]))))
    return out


def write_recording(path: Path, table: dict[str, np.ndarray]) -> Path:
    """A rosbags MCAP recording (rosbag2 v9) of the display topics."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    ts = _typestore()
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {t: w.add_connection(t, TYPES[t], typestore=ts) for t in TYPES}
        for stamp_ns, topic, raw in make_messages(table):
            w.write(conns[topic], stamp_ns, raw)
    return path


def read_recording(path: Path) -> list[tuple[int, str, bytes]]:
    from rosbags.rosbag2 import Reader

    with Reader(path) as r:
        return [(t, c.topic, bytes(raw)) for c, t, raw in r.messages()]


# ----------------------------------------------------------------------------- ROS graph
class Graph:
    """An rclpy context on its own domain with a spin thread per added node."""

    def __init__(self, domain_id: int):
        import rclpy

        self.rclpy = rclpy
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain_id)
        self._spins: list[tuple[object, object, threading.Thread, threading.Event]] = []

    def node(self, name: str):
        from rclpy.node import Node

        return Node(name, context=self.ctx)

    def spin(self, node) -> None:
        from rclpy.executors import SingleThreadedExecutor

        ex = SingleThreadedExecutor(context=self.ctx)
        ex.add_node(node)
        stop = threading.Event()
        th = threading.Thread(target=self._spin, args=(ex, stop), daemon=True)
        th.start()
        self._spins.append((node, ex, th, stop))

    def stop(self, node) -> None:
        """Stop spinning one node (its executor and thread); it is destroyed in close()."""
        for n, _ex, th, stop in self._spins:
            if n is node:
                stop.set()
                th.join(timeout=5.0)

    def _spin(self, ex, stop) -> None:
        while self.ctx.ok() and not stop.is_set():
            try:
                ex.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 — shutdown race
                if not self.ctx.ok():
                    return
                raise

    def close(self) -> None:
        for node, ex, th, stop in self._spins:
            stop.set()
        for node, ex, th, stop in self._spins:
            th.join(timeout=5.0)
            ex.shutdown(timeout_sec=1.0)
            node.destroy_node()
        if self.ctx.ok():
            self.rclpy.shutdown(context=self.ctx)


def _reliable(depth: int):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


def msg_class(msgtype: str):
    import importlib

    pkg, kind, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{pkg}.{kind}'), name)


class Replayer:
    """Publishes recorded CDR payloads raw, stamps unchanged (like `ros2 bag play`)."""

    def __init__(self, graph: Graph, messages: list[tuple[int, str, bytes]]):
        self.node = graph.node('test_replayer')
        self.messages = messages
        self.pubs = {
            t: self.node.create_publisher(msg_class(TYPES[t]), t, _reliable(200))
            for t in {m[1] for m in messages}
        }
        self.published: list[tuple[int, str, bytes]] = []
        self.done = threading.Event()
        self._thread: threading.Thread | None = None

    def wait_for_subscribers(self, topics=None, count: int = 1, timeout: float = 10.0) -> None:
        deadline = time.monotonic() + timeout
        for t in topics or self.pubs:
            while self.pubs[t].get_subscription_count() < count:
                if time.monotonic() > deadline:
                    raise TimeoutError(f'no subscriber on {t}')
                time.sleep(0.02)

    def start(self, rate: float = 10.0, on_record=None) -> None:
        """Replay `rate` times faster than recorded; `on_record(i)` after each stamp group.
        Time spent inside `on_record` is not replay time: a test may hold the replay there."""

        def run():
            t_rec0 = self.messages[0][0]
            t_wall0 = time.monotonic()
            prev = None
            group = -1
            for stamp, topic, raw in self.messages:
                if stamp != prev:
                    group += 1
                    if on_record is not None and prev is not None:
                        held = time.monotonic()
                        on_record(group - 1)
                        t_wall0 += time.monotonic() - held
                    delay = t_wall0 + (stamp - t_rec0) * 1e-9 / rate - time.monotonic()
                    if delay > 0:
                        time.sleep(delay)
                    prev = stamp
                self.pubs[topic].publish(raw)
                self.published.append((stamp, topic, raw))
            if on_record is not None:
                on_record(group)
            self.done.set()

        self._thread = threading.Thread(target=run, daemon=True)
        self._thread.start()

    def join(self, timeout: float = 60.0) -> None:
        assert self.done.wait(timeout), 'replay did not finish'
        self._thread.join(timeout=5.0)


class Recorder:
    """A reliable raw subscriber per topic counting every payload (stands in for the recorder)."""

    def __init__(self, graph: Graph, topics):
        self.node = graph.node('test_recorder')
        self.received: dict[str, list[bytes]] = {t: [] for t in topics}
        self._subs = [
            self.node.create_subscription(msg_class(TYPES[t]), t, self._cb(t), _reliable(1000), raw=True)
            for t in topics
        ]

    def _cb(self, topic):
        lst = self.received[topic]
        return lambda raw: lst.append(bytes(raw))


# ----------------------------------------------------------------------------- HTTP
def get_json(url: str, timeout: float = 5.0):
    with urllib.request.urlopen(url, timeout=timeout) as r:
        return json.loads(r.read())


def wait_until(pred, timeout: float, step: float = 0.05, what: str = 'condition'):
    deadline = time.monotonic() + timeout
    while True:
        v = pred()
        if v:
            return v
        if time.monotonic() > deadline:
            raise AssertionError(f'timed out waiting for {what}')
        time.sleep(step)


def free_udp_socket() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(('127.0.0.1', 0))
    return s


# ----------------------------------------------------------------------------- Chromium
CHROMIUM_INSTALL = 'apt-get install -y --no-install-recommends chromium fonts-liberation'


def chromium_path() -> str | None:
    for name in ('chromium', 'chromium-browser'):
        p = shutil.which(name)
        if p:
            return p
    return None


class Chromium:
    """Debian's headless Chromium driven over the DevTools protocol (websocket-client)."""

    def __init__(self, width: int = 1600, height: int = 900):
        exe = chromium_path()
        if exe is None:
            raise RuntimeError('chromium not installed')
        self.profile = tempfile.mkdtemp(prefix='windcomp-chromium-')
        self.proc = subprocess.Popen(
            [
                exe,
                '--headless',
                '--no-sandbox',
                '--disable-gpu',
                '--disable-quic',
                '--no-first-run',
                '--disable-background-networking',
                '--disable-component-update',
                '--disable-sync',
                '--disable-extensions',
                '--no-default-browser-check',
                '--disable-default-apps',
                '--metrics-recording-only',
                '--mute-audio',
                '--hide-scrollbars',
                f'--window-size={width},{height}',
                f'--user-data-dir={self.profile}',
                '--remote-debugging-address=127.0.0.1',
                '--remote-debugging-port=0',
                'about:blank',
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        port_file = Path(self.profile) / 'DevToolsActivePort'
        try:
            wait_until(
                lambda: port_file.exists() and port_file.read_text().strip(),
                30,
                what='chromium DevTools port',
            )
        except AssertionError:
            self.close()
            raise
        self.port = int(port_file.read_text().split()[0])

    def _http(self, path: str, method: str = 'GET'):
        req = urllib.request.Request(f'http://127.0.0.1:{self.port}{path}', method=method)
        with urllib.request.urlopen(req, timeout=10) as r:
            body = r.read()
        try:
            return json.loads(body)
        except ValueError:
            return body

    def open(self, url: str) -> Page:
        from urllib.parse import quote

        target = self._http('/json/new?' + quote(url, safe=':/?=&'), method='PUT')
        return Page(self, target)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)
        shutil.rmtree(self.profile, ignore_errors=True)


class Page:
    def __init__(self, browser: Chromium, target: dict):
        import websocket

        self.browser = browser
        self.id = target['id']
        self.ws = websocket.create_connection(
            target['webSocketDebuggerUrl'], timeout=20, suppress_origin=True
        )
        self._next = 0

    def call(self, method: str, **params):
        self._next += 1
        mid = self._next
        self.ws.send(json.dumps({'id': mid, 'method': method, 'params': params}))
        while True:
            msg = json.loads(self.ws.recv())
            if msg.get('id') == mid:
                if 'error' in msg:
                    raise RuntimeError(f'{method}: {msg["error"]}')
                return msg.get('result', {})

    def eval(self, expr: str):
        r = self.call('Runtime.evaluate', expression=expr, returnByValue=True, awaitPromise=True)
        if 'exceptionDetails' in r:
            raise RuntimeError(f'JS error in {expr[:60]!r}: {r["exceptionDetails"]}')
        return r['result'].get('value')

    def screenshot(self, path: Path) -> Path:
        data = self.call('Page.captureScreenshot', format='png')['data']
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(base64.b64decode(data))
        return path

    def close(self) -> None:
        try:
            self.ws.close()
        finally:
            try:
                self.browser._http(f'/json/close/{self.id}')
            except Exception:  # noqa: BLE001 — browser may be gone already
                pass


def shown_stamp(page, element_id: str = 'wind_speed') -> float | None:
    """The header stamp (s) of the sample an element of the page shows."""
    t = page.eval(f"document.getElementById('{element_id}').dataset.t || ''")
    return float(t) if t else None


# JS that reads every shown value of the page: {id: {text, t}} plus stream rows.
READ_PAGE_JS = r"""
(() => {
  const vals = {};
  for (const el of document.querySelectorAll('[data-group][data-field]')) {
    vals[el.id] = {text: el.textContent, t: el.dataset.t || null,
                   stale: el.classList.contains('stale')};
  }
  const streams = {};
  for (const tr of document.querySelectorAll('#streams [data-stream]')) {
    const cell = (f) => { const c = tr.querySelector('[data-field="' + f + '"]'); return c ? c.textContent : null; };
    const dot = tr.querySelector('.dot');
    streams[tr.dataset.stream] = {level: tr.dataset.level, rate: cell('rate_hz'),
      age: cell('age_s'), rejected: cell('rejected'),
      color: dot ? getComputedStyle(dot).backgroundColor : null};
  }
  return {vals, streams, conn: document.getElementById('conn').textContent,
          sample_time: document.getElementById('sample_time').textContent,
          updates: window.windcomp ? window.windcomp.updates : 0,
          inits: window.windcomp ? window.windcomp.inits : 0,
          points: window.windcomp ? window.windcomp.state.points.length : 0};
})()
"""


# ----------------------------------------------------------------------------- SSE
class SSEClient:
    """A minimal Server-Sent-Events reader on loopback (stdlib http.client)."""

    def __init__(self, base_url: str, path: str = '/api/stream', timeout: float = 5.0):
        import http.client
        from urllib.parse import urlsplit

        u = urlsplit(base_url)
        self.conn = http.client.HTTPConnection(u.hostname, u.port, timeout=timeout)
        self.conn.request('GET', path, headers={'Accept': 'text/event-stream'})
        self.resp = self.conn.getresponse()
        assert self.resp.status == 200, self.resp.status
        assert self.resp.getheader('Content-Type').startswith('text/event-stream')

    def next_event(self) -> tuple[str, object]:
        """(event name, decoded JSON data) of the next event; comments are skipped."""
        event, data = 'message', []
        while True:
            line = self.resp.readline()
            if not line:
                raise EOFError('stream closed')
            line = line.decode('utf-8').rstrip('\n')
            if line == '':
                if data:
                    return event, json.loads('\n'.join(data))
                event = 'message'
                continue
            if line.startswith(':'):
                continue
            key, _, val = line.partition(':')
            val = val[1:] if val.startswith(' ') else val
            if key == 'event':
                event = val
            elif key == 'data':
                data.append(val)

    def close(self) -> None:
        self.conn.close()
