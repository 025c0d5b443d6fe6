"""Browsers coming and going (tab closed, browser killed, SSE sockets dropped mid-stream)
while a recording replays: the graph's recorder (wind_node.live.recorder) writes every
message into its bag, and a browser that connects late catches up with the whole trace."""

import socket
import struct
import threading
import time

import pytest
from display_helpers import (
    CHROMIUM_INSTALL,
    READ_PAGE_JS,
    TYPES,
    Chromium,
    Graph,
    Replayer,
    chromium_path,
    ncar_table,
    read_recording,
    shown_stamp,
    wait_until,
    write_recording,
)

from wind_node.live.display import start_display
from wind_node.live.recorder import RecorderNode

pytestmark = pytest.mark.skipif(
    chromium_path() is None, reason=f'Debian chromium is not installed on this machine ({CHROMIUM_INSTALL})'
)

N_RECORDS = 100
RATE = 20.0  # 100 records in 5 s: 160 messages/s on 8 topics
HOLD_REOPEN, HOLD_LATE = 40, 70  # records at which the replay waits for the test


def test_browser_reconnect_does_not_disturb_the_graph(tmp_path):
    tab = ncar_table(N_RECORDS)
    messages = read_recording(write_recording(tmp_path / 'ncar_bag', tab))
    graph = Graph(domain_id=55)
    handle = b1 = b2 = None
    gates = {}
    try:
        handle = start_display(graph.ctx, {'web_port': 0, 'iwg1_enable': False, 'foxglove_enable': False})
        rec = RecorderNode(
            params={'out': str(tmp_path / 'recorded'), 'topics': list(TYPES)}, context=graph.ctx
        )
        graph.spin(rec)
        rep = Replayer(graph, messages)
        graph.spin(rep.node)
        rep.wait_for_subscribers(count=2)  # the display and the recorder
        url = handle.web_url
        events = {}
        # The replay holds at these records until the test has done what needs a stream still
        # flowing (a slow host must not reach the end before the late joiner connects).
        gates = {HOLD_REOPEN: threading.Event(), HOLD_LATE: threading.Event()}

        def on_record(i):
            events.setdefault('progress', []).append(i)
            if i in gates:
                gates[i].wait(60.0)

        b1 = Chromium(1280, 800)
        p1 = b1.open(url)
        wait_until(lambda: p1.eval('window.windcomp ? window.windcomp.inits : 0'), 30, what='first page')
        rep.start(rate=RATE, on_record=on_record)
        time.sleep(0.8)
        p1.close()  # tab closed mid-stream
        # Raw SSE clients that vanish without a goodbye.
        port = handle.web_port
        for _ in range(3):
            s = socket.create_connection(('127.0.0.1', port), timeout=5)
            s.sendall(b'GET /api/stream HTTP/1.1\r\nHost: x\r\n\r\n')
            assert b'event: init' in s.recv(65536) + s.recv(65536)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack('ii', 1, 0))
            s.close()  # RST, no goodbye
        p1b = b1.open(url)
        gates[HOLD_REOPEN].set()
        wait_until(
            lambda: p1b.eval('window.windcomp ? window.windcomp.updates : 0'),
            15,
            what='reopened page updating',
        )
        b1.proc.kill()  # whole browser dies
        b1.proc.wait(timeout=10)
        time.sleep(0.5)
        b2 = Chromium(1280, 800)  # a late joiner
        p2 = b2.open(url)
        wait_until(lambda: p2.eval('window.windcomp ? window.windcomp.inits : 0'), 30, what='late page')
        joined_at = len(events.get('progress', []))
        gates[HOLD_LATE].set()
        rep.join()
        wait_until(
            lambda: all(rec.counts.get(t, 0) == sum(1 for m in rep.published if m[1] == t) for t in TYPES),
            10,
            what='recorder to receive everything',
        )
        graph.stop(rec)
        rec.close()
        wait_until(lambda: shown_stamp(p2) == tab['t'][-1], 5, what='late page shows the last sample')
        final = p2.eval(READ_PAGE_JS)
        counts = handle.state.counts()
    finally:
        for g in gates.values():
            g.set()
        for b in (b1, b2):
            if b is not None:
                b.close()
        if handle is not None:
            handle.stop()
        graph.close()

    # Nothing recorded is lost, and nothing arrives twice: read the recorder's bag back.
    recorded = read_recording(tmp_path / 'recorded')
    for t in TYPES:
        published = sorted(m[0] for m in rep.published if m[1] == t)
        assert len(published) == N_RECORDS
        assert sorted(m[0] for m in recorded if m[1] == t) == published, t
    # The display itself kept up too (best-effort, so allow a sample or two).
    for t in TYPES:
        assert counts[t]['received'] >= N_RECORDS - 2, (t, counts[t])
        assert counts[t]['rejected'] == 0
    # The late joiner (connected after ~`joined_at` records) has the whole trace the display
    # received (best-effort subscription: a sample or two may be missing, as above).
    assert 0 < joined_at <= HOLD_LATE + 1  # mid-stream: the replay held for it
    assert N_RECORDS - 2 <= final['points'] <= N_RECORDS
    assert abs(float(final['vals']['wind_dir']['text']) - tab['WDC'][-1]) <= 0.5 + 1e-3
