"""The web display under load (issue 18): slow-loris and idle connections time out, the number
of clients is bounded with a clear 503, a burst of 200 connections is not refused by the listen
backlog, and a client reset is counted, not printed. Loopback only, bounded in time and count."""

import http.client
import socket
import struct
import threading
import time

import pytest

from wind_node.live.display.params import DisplayParams
from wind_node.live.display.state import DisplayState
from wind_node.live.display.web import WebDisplay


def _display(**kw):
    p = DisplayParams.from_mapping(dict(dict(web_port=0), **kw))
    return WebDisplay(DisplayState(p), p).start()


def _status(port, path='/api/config', timeout=10.0):
    c = http.client.HTTPConnection('127.0.0.1', port, timeout=timeout)
    try:
        c.request('GET', path)
        r = c.getresponse()
        r.read()
        return r.status
    finally:
        c.close()


def _closed_by_server(sock, within):
    """True when the server closes ``sock`` within ``within`` s (recv gives b'' or a reset)."""
    sock.settimeout(within)
    try:
        while True:
            data = sock.recv(4096)
            if not data:
                return True
    except (ConnectionResetError, BrokenPipeError):
        return True
    except TimeoutError:
        return False


def test_slow_loris_and_idle_connections_time_out():
    wd = _display(web_request_timeout_s=1.0)
    try:
        loris = socket.create_connection(('127.0.0.1', wd.port), timeout=5)
        idle = socket.create_connection(('127.0.0.1', wd.port), timeout=5)
        stop = threading.Event()

        def dribble():
            # One header byte every 0.3 s: each read succeeds, the head never ends.
            loris.sendall(b'GET / HTTP/1.1\r\n')
            for ch in b'X-Slow: ' + b'a' * 40:
                if stop.wait(0.3):
                    return
                try:
                    loris.send(bytes([ch]))
                except OSError:
                    return

        th = threading.Thread(target=dribble, daemon=True)
        t0 = time.monotonic()
        th.start()
        assert _closed_by_server(idle, within=4.0)
        assert _closed_by_server(loris, within=4.0)
        took = time.monotonic() - t0
        stop.set()
        th.join(2)
        assert 0.9 < took < 4.0
        assert wd.counters['timed_out'] >= 2
        # A keep-alive client that goes quiet after a request is closed too, and the server
        # still answers others.
        c = http.client.HTTPConnection('127.0.0.1', wd.port, timeout=5)
        c.request('GET', '/api/config')
        assert c.getresponse().read()
        assert _closed_by_server(c.sock, within=4.0)
        c.close()
        assert _status(wd.port) == 200
        deadline = time.monotonic() + 3
        while wd.httpd.active and time.monotonic() < deadline:  # their threads ended
            time.sleep(0.05)
        assert wd.httpd.active == 0
    finally:
        wd.stop()


def test_clients_beyond_the_limit_get_503_and_the_rest_are_served():
    wd = _display(web_max_clients=4, web_request_timeout_s=5.0)
    held = []
    try:
        for _ in range(4):  # four connections that hold their slot (head not sent)
            held.append(socket.create_connection(('127.0.0.1', wd.port), timeout=5))
        deadline = time.monotonic() + 3
        while wd.httpd.active < 4 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert wd.httpd.active == 4
        c = http.client.HTTPConnection('127.0.0.1', wd.port, timeout=5)
        c.request('GET', '/api/latest')
        r = c.getresponse()
        assert r.status == 503 and r.getheader('Retry-After') == '2'
        assert b'too many clients' in r.read()
        c.close()
        assert wd.counters['refused'] == 1
        held.pop().close()  # a slot frees: served again
        deadline = time.monotonic() + 3
        while _status(wd.port) != 200:
            assert time.monotonic() < deadline
            time.sleep(0.05)
    finally:
        for s in held:
            s.close()
        wd.stop()


def test_a_burst_of_200_connections_is_not_refused_by_the_backlog():
    wd = _display(web_max_clients=32)
    try:
        n = 200
        socks, refused = [], 0
        start = threading.Barrier(n)
        lock = threading.Lock()

        def connect():
            nonlocal refused
            start.wait(10)
            try:
                s = socket.create_connection(('127.0.0.1', wd.port), timeout=10)
            except OSError:
                with lock:
                    refused += 1
                return
            with lock:
                socks.append(s)

        ths = [threading.Thread(target=connect, daemon=True) for _ in range(n)]
        for t in ths:
            t.start()
        for t in ths:
            t.join(20)
        assert refused == 0 and len(socks) == n  # backlog 5 refused 27 of 200
        # Every one gets an answer: served (200) or told to come back (503), none reset.
        statuses = []
        for s in socks:
            s.sendall(b'GET /api/config HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n')
        for s in socks:
            s.settimeout(15)
            data = b''
            try:
                while True:
                    chunk = s.recv(65536)
                    if not chunk:
                        break
                    data += chunk
            except ConnectionResetError:
                data = b'RESET'
            statuses.append(data.split(b' ', 2)[1] if data.startswith(b'HTTP/1.') else data[:20])
            s.close()
        assert set(statuses) <= {b'200', b'503'}, set(statuses)
        assert statuses.count(b'200') >= 32
        assert statuses.count(b'503') == wd.counters['refused']
    finally:
        wd.stop()


def test_a_client_reset_is_counted_not_printed(capfd):
    wd = _display()
    try:
        for _ in range(5):
            s = socket.create_connection(('127.0.0.1', wd.port), timeout=5)
            s.sendall(b'GET /api/stream HTTP/1.1\r\nHost: x\r\n')  # half a head
            time.sleep(0.05)
            # SO_LINGER 0: close sends an RST, the server's read raises ConnectionResetError.
            s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack('ii', 1, 0))
            s.close()
        deadline = time.monotonic() + 5
        while wd.counters['resets'] < 5 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert wd.counters['resets'] == 5
        assert _status(wd.port) == 200
    finally:
        wd.stop()
    err = capfd.readouterr().err
    assert 'Traceback' not in err and 'ConnectionResetError' not in err, err


@pytest.mark.parametrize(
    'bad',
    [
        {'web_max_clients': 0},
        {'web_request_timeout_s': 0},
        {'web_request_timeout_s': float('nan')},
        {'web_request_timeout_s': float('inf')},
    ],
)
def test_bad_limits_are_refused(bad):
    with pytest.raises(ValueError):
        DisplayParams.from_mapping(bad)
