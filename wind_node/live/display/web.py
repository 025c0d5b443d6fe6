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

Under load (`DisplayServer`): at most ``web_max_clients`` connections at once, one thread each; a
connection beyond gets ``503 Service Unavailable`` at once; a request head (method line and
headers) must be complete ``web_request_timeout_s`` after the connection is ready for it, so an
idle keep-alive connection or a slow-loris sending a byte now and then is closed; the listen
backlog (``LISTEN_BACKLOG``) takes a burst of hundreds of connections; a client that resets or
times out is counted (`WebDisplay.counters`), never a traceback on stderr.
"""

from __future__ import annotations

import json
import logging
import math
import mimetypes
import socket
import sys
import threading
import time
from collections import deque
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from typing import Any
from urllib.parse import urlsplit

from wind_node.live.display.params import DisplayParams
from wind_node.live.display.state import DisplayState

_log = logging.getLogger(__name__)

_SEND_TIMEOUT_S = 5.0  # a browser that cannot take data for this long is dropped
LISTEN_BACKLOG = 1024  # the kernel caps it at net.core.somaxconn (4096 here)
_REAP_PERIOD_S = 0.25  # how often late request heads and refused sockets are looked at
_KEEPALIVE_S = 10.0
_SNDBUF = 65536  # bounds kernel memory per browser; a stuck one times out sooner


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

    def __init__(self, maxlen: int, peer: str) -> None:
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

    def __init__(self, maxlen: int) -> None:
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


_REFUSAL = (
    b'HTTP/1.1 503 Service Unavailable\r\nContent-Type: text/plain; charset=utf-8\r\n'
    b'Content-Length: 33\r\nRetry-After: 2\r\nConnection: close\r\n\r\n'
    b'too many clients, retry shortly\r\n'
)


class DisplayServer(ThreadingHTTPServer):
    """ThreadingHTTPServer with a client limit, request-head deadlines and a quiet error path.

    ``counters``: ``refused`` (503, over the limit), ``timed_out`` (request head late or idle),
    ``resets`` (client reset or broken pipe), ``errors`` (anything else a handler raised; logged
    once a minute at most, with its traceback at debug level)."""

    daemon_threads = True
    block_on_close = False
    request_queue_size = LISTEN_BACKLOG

    def __init__(
        self,
        address: tuple[str, int],
        handler: type[BaseHTTPRequestHandler],
        max_clients: int,
        request_timeout_s: float,
    ) -> None:
        self.max_clients = int(max_clients)
        self.request_timeout_s = float(request_timeout_s)
        self.counters = {'refused': 0, 'timed_out': 0, 'resets': 0, 'errors': 0}
        self._lock = threading.Lock()
        self._active = 0
        self._waiting: dict[socket.socket, float] = {}  # socket -> deadline of its request head
        self._closing: list[tuple[float, socket.socket]] = []  # refused: closed after a drain
        self._last_error_log = -math.inf
        super().__init__(address, handler)

    @property
    def active(self) -> int:
        return self._active

    def process_request(self, request: socket.socket, client_address: tuple) -> None:
        with self._lock:
            full = self._active >= self.max_clients
            if not full:
                self._active += 1
        if full:
            self.counters['refused'] += 1
            try:
                request.settimeout(0.0)
                request.send(_REFUSAL)  # a fresh socket's buffer takes it whole
                request.shutdown(socket.SHUT_WR)
            except OSError:
                pass
            # Closed a moment later, so that the request still in flight is not answered by an RST
            # that could destroy the 503 before the client reads it.
            with self._lock:
                self._closing.append((time.monotonic() + 1.0, request))
            return
        try:
            super().process_request(request, client_address)
        except Exception:  # noqa: BLE001 - no thread: give the slot back
            with self._lock:
                self._active -= 1
            self.shutdown_request(request)
            raise

    def process_request_thread(self, request: socket.socket, client_address: tuple) -> None:
        try:
            super().process_request_thread(request, client_address)
        finally:
            with self._lock:
                self._active -= 1
                self._waiting.pop(request, None)

    def await_head(self, sock: socket.socket) -> None:
        """The handler waits for a request head on ``sock`` from now on."""
        with self._lock:
            self._waiting[sock] = time.monotonic() + self.request_timeout_s

    def head_done(self, sock: socket.socket) -> None:
        with self._lock:
            self._waiting.pop(sock, None)

    def reap(self) -> None:
        """Close the connections whose request head is late; drop refused sockets."""
        now = time.monotonic()
        with self._lock:
            late = [s for s, dl in self._waiting.items() if now > dl]
            for s in late:
                del self._waiting[s]
            done = [s for dl, s in self._closing if now > dl]
            self._closing = [(dl, s) for dl, s in self._closing if now <= dl]
        for s in late:
            self.counters['timed_out'] += 1
            try:
                s.shutdown(socket.SHUT_RDWR)  # the handler's read returns: its thread ends
            except OSError:
                pass
        for s in done:
            try:
                s.recv(65536)  # drain what arrived (non-blocking)
            except OSError:
                pass
            try:
                s.close()
            except OSError:
                pass

    def handle_error(self, request: socket.socket, client_address: tuple) -> None:
        exc = sys.exc_info()[1]
        if isinstance(exc, (ConnectionError, TimeoutError)):
            self.counters['resets' if isinstance(exc, ConnectionError) else 'timed_out'] += 1
            _log.debug('web display: %s from %s', type(exc).__name__, client_address)
            return
        self.counters['errors'] += 1
        _log.debug('web display: handler error for %s', client_address, exc_info=True)
        now = time.monotonic()
        if now - self._last_error_log > 60.0:
            self._last_error_log = now
            _log.warning(
                'web display: a request from %s failed: %s: %s (%d so far)',
                client_address[0] if client_address else '?',
                type(exc).__name__,
                exc,
                self.counters['errors'],
            )

    def server_close(self) -> None:
        super().server_close()
        with self._lock:
            closing, self._closing = self._closing, []
        for _dl, s in closing:
            try:
                s.close()
            except OSError:
                pass


def sse_event(event: str, obj: Any) -> bytes:
    return b'event: ' + event.encode() + b'\ndata: ' + _json(obj) + b'\n\n'


class WebDisplay:
    """HTTP server + SSE pusher for one `DisplayState`. `start()`, then `stop()`."""

    def __init__(self, state: DisplayState, params: DisplayParams | None = None) -> None:
        self.state = state
        self.p = params or state.p
        self.static = load_static()
        self.hub = Broadcaster(self.p.client_queue)
        self._stop = threading.Event()
        self._pushed_seq = 0
        self._pushed_version = -1
        self.pushes = 0
        handler = _make_handler(self)
        self.httpd = DisplayServer(
            (self.p.web_host, self.p.web_port), handler, self.p.web_max_clients, self.p.web_request_timeout_s
        )
        self._serve_thread = threading.Thread(
            target=self.httpd.serve_forever, kwargs={'poll_interval': 0.2}, name='display-http', daemon=True
        )
        self._push_thread = threading.Thread(target=self._push_loop, name='display-push', daemon=True)

    @property
    def host(self) -> str:
        return self.httpd.server_address[0]

    @property
    def port(self) -> int:
        return self.httpd.server_address[1]

    @property
    def url(self) -> str:
        return f'http://{self.host}:{self.port}/'

    @property
    def counters(self) -> dict[str, int]:
        """Refused, timed-out and reset connections, handler errors (since start)."""
        return dict(self.httpd.counters)

    def start(self) -> WebDisplay:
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
        return {
            'push_rate_hz': p.push_rate_hz,
            'history_rate_hz': p.history_rate_hz,
            'history_s': p.history_s,
            'trace_window_s': p.trace_window_s,
            'stale_s': p.stale_s,
            'age_warn_s': p.age_warn_s,
            'age_error_s': p.age_error_s,
        }

    def init_event(self) -> bytes:
        hist = self.state.history()
        snap = self.state.snapshot(since_seq=None)
        return sse_event('init', {'config': self.config(), 'history': hist, 'snapshot': snap})

    def _push_loop(self) -> None:
        period = 1.0 / self.p.push_rate_hz
        nxt = time.monotonic()
        next_reap = nxt
        while not self._stop.is_set():
            if time.monotonic() >= next_reap:
                next_reap = time.monotonic() + _REAP_PERIOD_S
                try:
                    self.httpd.reap()
                except Exception:  # noqa: BLE001
                    _log.exception('display reaper failed')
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
        elif snap['seq'] < self._pushed_seq:  # trace was reset (time jump)
            self._pushed_seq = 0
            snap = self.state.snapshot(since_seq=0)
            if snap['points']:
                self._pushed_seq = snap['points'][-1][0]
        self.hub.publish(sse_event('update', snap))
        self.pushes += 1


def _make_handler(display: WebDisplay) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        server_version = 'windcomp-display'
        protocol_version = 'HTTP/1.1'
        timeout = display.p.web_request_timeout_s  # each read of a request head

        def handle_one_request(self) -> None:
            # The head must be complete by the deadline (reaped otherwise: slow-loris, idle).
            self.server.await_head(self.connection)
            super().handle_one_request()

        def parse_request(self) -> bool:
            ok = super().parse_request()  # reads the headers too
            self.server.head_done(self.connection)
            return ok

        def log_error(self, fmt: str, *args: object) -> None:
            if fmt.startswith('Request timed out'):
                self.server.counters['timed_out'] += 1
            _log.debug('%s %s', self.address_string(), fmt % args)

        def log_message(self, fmt: str, *args: object) -> None:  # quiet: the cabin log is not an access log
            _log.debug('%s %s', self.address_string(), fmt % args)

        def _send(self, code: int, body: bytes, ctype: str, cache: bool = False) -> None:
            self.send_response(code)
            self.send_header('Content-Type', ctype)
            self.send_header('Content-Length', str(len(body)))
            self.send_header('Cache-Control', 'max-age=60' if cache else 'no-store')
            self.end_headers()
            if self.command != 'HEAD':
                self.wfile.write(body)

        def do_HEAD(self) -> None:
            if urlsplit(self.path).path == '/api/stream':
                self._send(405, b'', 'text/plain; charset=utf-8')
            else:
                self.do_GET()

        def do_GET(self) -> None:
            path = urlsplit(self.path).path
            try:
                if path in ('/', '/index.html'):
                    body, ctype = display.static['index.html']
                    self._send(200, body, ctype)
                elif path.startswith('/static/'):
                    item = display.static.get(path[len('/static/') :])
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
            except (ConnectionError, TimeoutError) as exc:
                self.server.counters['resets' if isinstance(exc, ConnectionError) else 'timed_out'] += 1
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
