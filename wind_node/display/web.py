"""The cabin web display: a stdlib HTTP server with Server-Sent Events.

Endpoints:
- ``/`` and ``/static/<file>``: the page, its script and style (shipped in wind_node/web).
- ``/api/latest``: the latest snapshot as JSON (see `DisplayState.snapshot`).
- ``/api/history``: the trace ring buffer (late joiners; the SSE ``init`` event carries it too).
- ``/api/stream``: SSE; an ``init`` event (history + snapshot + config), then ``update``
  events at `push_rate_hz` holding the snapshot and the trace points added since the last one.

One pusher thread encodes each update once and appends it to every browser's bounded
queue (oldest dropped); each browser has its own writer thread with a send timeout.  So a
slow or stuck browser loses old updates (its page re-syncs from the next ``init``) and
never slows the pusher, the other browsers or the ROS callbacks.
"""

from __future__ import annotations

import json
import logging
import math
import mimetypes
import socket
import threading
import time
from collections import deque
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from typing import Any
from urllib.parse import urlsplit

from .params import DisplayParams
from .state import DisplayState

_log = logging.getLogger(__name__)

_SEND_TIMEOUT_S = 5.0      # a browser that cannot take data for this long is dropped
_KEEPALIVE_S = 10.0
_SNDBUF = 65536            # bounds kernel memory per browser; a stuck one times out sooner


def _json(obj: Any) -> bytes:
    # JSON has no NaN: the state gives None already; anything that slipped through is nulled.
    try:
        text = json.dumps(obj, separators=(',', ':'), allow_nan=False)
    except ValueError:
        text = json.dumps(_nan_to_none(obj), separators=(',', ':'), allow_nan=False)
    return text.encode('utf-8')


def _nan_to_none(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _nan_to_none(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_nan_to_none(v) for v in obj]
    return obj


def load_static() -> dict[str, tuple[bytes, str]]:
    """All files of the shipped page: name → (bytes, content type)."""
    out = {}
    root = resources.files('wind_node').joinpath('web')
    for entry in root.iterdir():
        if entry.is_file() and not entry.name.startswith('.'):
            ctype = mimetypes.guess_type(entry.name)[0] or 'application/octet-stream'
            if ctype.startswith('text/') or ctype in ('application/javascript',):
                ctype += '; charset=utf-8'
            out[entry.name] = (entry.read_bytes(), ctype)
    if 'index.html' not in out:
        raise RuntimeError('wind_node/web/index.html is missing from the package')
    return out


class _Client:
    """One SSE browser: a bounded queue of encoded events."""

    def __init__(self, maxlen: int, peer: str):
        self.q: deque[bytes] = deque(maxlen=maxlen)
        self.cond = threading.Condition()
        self.peer = peer
        self.dropped = 0
        self.closed = False

    def put(self, data: bytes) -> None:
        with self.cond:
            if len(self.q) == self.q.maxlen:
                self.dropped += 1
            self.q.append(data)
            self.cond.notify()

    def take(self, timeout: float) -> list[bytes]:
        with self.cond:
            if not self.q and not self.closed:
                self.cond.wait(timeout)
            items = list(self.q)
            self.q.clear()
            return items

    def close(self) -> None:
        with self.cond:
            self.closed = True
            self.cond.notify_all()


class Broadcaster:
    """Fan-out of encoded SSE events to all connected browsers (never blocks)."""

    def __init__(self, maxlen: int):
        self._maxlen = maxlen
        self._clients: set[_Client] = set()
        self._lock = threading.Lock()
        self.total_connections = 0
        self._dropped_closed = 0

    def add(self, peer: str) -> _Client:
        c = _Client(self._maxlen, peer)
        with self._lock:
            self._clients.add(c)
            self.total_connections += 1
        return c

    def remove(self, c: _Client) -> None:
        with self._lock:
            if c in self._clients:
                self._clients.discard(c)
                self._dropped_closed += c.dropped
        c.close()

    def publish(self, data: bytes) -> None:
        with self._lock:
            clients = list(self._clients)
        for c in clients:
            c.put(data)

    def close_all(self) -> None:
        with self._lock:
            clients = list(self._clients)
            self._clients.clear()
        for c in clients:
            c.close()

    @property
    def count(self) -> int:
        with self._lock:
            return len(self._clients)

    def dropped(self) -> int:
        """Updates dropped for slow clients so far (connected and gone)."""
        with self._lock:
            return self._dropped_closed + sum(c.dropped for c in self._clients)


def sse_event(event: str, obj: Any) -> bytes:
    return b'event: ' + event.encode() + b'\ndata: ' + _json(obj) + b'\n\n'


class WebDisplay:
    """HTTP server + SSE pusher for one `DisplayState`. `start()`, then `stop()`."""

    def __init__(self, state: DisplayState, params: DisplayParams | None = None):
        self.state = state
        self.p = params or state.p
        self.static = load_static()
        self.hub = Broadcaster(self.p.client_queue)
        self._stop = threading.Event()
        self._pushed_seq = 0
        self._pushed_version = -1
        self.pushes = 0
        handler = _make_handler(self)
        self.httpd = ThreadingHTTPServer((self.p.web_host, self.p.web_port), handler)
        self.httpd.daemon_threads = True
        self._serve_thread = threading.Thread(target=self.httpd.serve_forever,
                                              kwargs={'poll_interval': 0.2},
                                              name='display-http', daemon=True)
        self._push_thread = threading.Thread(target=self._push_loop, name='display-push',
                                             daemon=True)

    @property
    def host(self) -> str:
        return self.httpd.server_address[0]

    @property
    def port(self) -> int:
        return self.httpd.server_address[1]

    @property
    def url(self) -> str:
        return f'http://{self.host}:{self.port}/'

    def start(self) -> 'WebDisplay':
        self._serve_thread.start()
        self._push_thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self.hub.close_all()
        self.httpd.shutdown()
        self.httpd.server_close()
        for th in (self._push_thread, self._serve_thread):
            if th.is_alive():
                th.join(timeout=5.0)

    def config(self) -> dict[str, Any]:
        p = self.p
        return {'push_rate_hz': p.push_rate_hz, 'history_rate_hz': p.history_rate_hz,
                'history_s': p.history_s, 'trace_window_s': p.trace_window_s,
                'stale_s': p.stale_s, 'age_warn_s': p.age_warn_s,
                'age_error_s': p.age_error_s}

    def init_event(self) -> bytes:
        hist = self.state.history()
        snap = self.state.snapshot(since_seq=None)
        return sse_event('init', {'config': self.config(), 'history': hist, 'snapshot': snap})

    def _push_loop(self) -> None:
        period = 1.0 / self.p.push_rate_hz
        nxt = time.monotonic()
        while not self._stop.is_set():
            nxt += period
            delay = nxt - time.monotonic()
            if delay < 0:
                nxt = time.monotonic()
                delay = 0
            if self._stop.wait(delay):
                break
            try:
                self.push_once()
            except Exception:  # noqa: BLE001 — the display must keep going
                _log.exception('display push failed')

    def push_once(self) -> None:
        """Broadcast one update (also when nothing changed: ages and health move on)."""
        if self.hub.count == 0:
            # Nobody listens: skip the encoding but keep the trace cursor current.
            self._pushed_seq = self.state.point_seq
            return
        snap = self.state.snapshot(since_seq=self._pushed_seq)
        if snap['points']:
            self._pushed_seq = snap['points'][-1][0]
        elif snap['seq'] < self._pushed_seq:        # trace was reset (time jump)
            self._pushed_seq = 0
            snap = self.state.snapshot(since_seq=0)
            if snap['points']:
                self._pushed_seq = snap['points'][-1][0]
        self.hub.publish(sse_event('update', snap))
        self.pushes += 1


def _make_handler(display: WebDisplay):
    class Handler(BaseHTTPRequestHandler):
        server_version = 'windcomp-display'
        protocol_version = 'HTTP/1.1'

        def log_message(self, fmt, *args):  # quiet: the cabin log is not an access log
            _log.debug('%s %s', self.address_string(), fmt % args)

        def _send(self, code: int, body: bytes, ctype: str, cache: bool = False) -> None:
            self.send_response(code)
            self.send_header('Content-Type', ctype)
            self.send_header('Content-Length', str(len(body)))
            self.send_header('Cache-Control', 'max-age=60' if cache else 'no-store')
            self.end_headers()
            if self.command != 'HEAD':
                self.wfile.write(body)

        def do_HEAD(self):
            if urlsplit(self.path).path == '/api/stream':
                self._send(405, b'', 'text/plain; charset=utf-8')
            else:
                self.do_GET()

        def do_GET(self):
            path = urlsplit(self.path).path
            try:
                if path in ('/', '/index.html'):
                    body, ctype = display.static['index.html']
                    self._send(200, body, ctype)
                elif path.startswith('/static/'):
                    item = display.static.get(path[len('/static/'):])
                    if item is None:
                        self._send(404, b'not found\n', 'text/plain; charset=utf-8')
                    else:
                        self._send(200, item[0], item[1], cache=True)
                elif path == '/api/latest':
                    self._send(200, _json(display.state.snapshot()), 'application/json')
                elif path == '/api/history':
                    self._send(200, _json(display.state.history()), 'application/json')
                elif path == '/api/config':
                    self._send(200, _json(display.config()), 'application/json')
                elif path == '/api/stream':
                    self._stream()
                else:
                    self._send(404, b'not found\n', 'text/plain; charset=utf-8')
            except (BrokenPipeError, ConnectionResetError, socket.timeout, TimeoutError):
                self.close_connection = True

        def _stream(self) -> None:
            client = display.hub.add(self.address_string())
            try:
                self.connection.settimeout(_SEND_TIMEOUT_S)
                self.connection.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, _SNDBUF)
                self.send_response(HTTPStatus.OK)
                self.send_header('Content-Type', 'text/event-stream; charset=utf-8')
                self.send_header('Cache-Control', 'no-store')
                self.send_header('Connection', 'close')
                self.send_header('X-Accel-Buffering', 'no')
                self.end_headers()
                # After registering: every later update overlaps this init (page dedups by seq).
                self.wfile.write(b'retry: 1000\n\n' + display.init_event())
                self.wfile.flush()
                last = time.monotonic()
                while not display._stop.is_set() and not client.closed:
                    items = client.take(timeout=1.0)
                    if items:
                        self.wfile.write(b''.join(items))
                        self.wfile.flush()
                        last = time.monotonic()
                    elif time.monotonic() - last > _KEEPALIVE_S:
                        self.wfile.write(b': keepalive\n\n')
                        self.wfile.flush()
                        last = time.monotonic()
            finally:
                display.hub.remove(client)
                self.close_connection = True

    return Handler
