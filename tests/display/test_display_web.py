"""The web server without a browser: offline page, JSON API, SSE push, late joiners,
several clients, and a stuck client that must not slow anything else."""

import re
import socket
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from display_helpers import SSEClient, get_json, make_messages, ncar_table, wait_until

from wind_node.live.display import web as web_mod
from wind_node.live.display.params import DisplayParams
from wind_node.live.display.state import DisplayState
from wind_node.live.display.web import Broadcaster, WebDisplay

WEB_DIR = Path(web_mod.__file__).resolve().parents[2] / 'web'


def _display(**kw):
    p = DisplayParams.from_mapping(dict(dict(web_port=0), **kw))
    st = DisplayState(p)
    return st, WebDisplay(st, p).start()


def _feed_ncar(st, n, start=0, t_step=None):
    tab = ncar_table()
    tab = {k: v[start : start + n] for k, v in tab.items()}
    if t_step is not None:
        tab['t'] = tab['t'][0] + np.arange(n) * t_step
    for _, topic, raw in make_messages(tab):
        st.ingest_raw(topic, raw)
    return tab


def test_page_is_fully_offline():
    html = (WEB_DIR / 'index.html').read_text()
    refs = re.findall(r'''(?:src|href)\s*=\s*["']([^"']+)''', html)
    assert refs and all(r.startswith('/static/') for r in refs), refs
    for f in WEB_DIR.iterdir():
        text = f.read_text()
        assert not re.search(r'https?://|//[a-z0-9.-]+\.[a-z]{2,}/|@import', text), f.name
    for r in refs:
        assert (WEB_DIR / r[len('/static/') :]).is_file()


def test_serves_page_static_and_api():
    st, wd = _display()
    try:
        tab = _feed_ncar(st, 3)
        import urllib.request

        with urllib.request.urlopen(wd.url) as r:
            assert r.headers['Content-Type'].startswith('text/html')
            assert b'id="wind_speed"' in r.read()
        for name, ctype in (('app.js', 'javascript'), ('style.css', 'text/css')):
            with urllib.request.urlopen(wd.url + 'static/' + name) as r:
                assert ctype in r.headers['Content-Type']
        latest = get_json(wd.url + 'api/latest')
        assert latest['groups']['wind']['dir_deg'] == pytest.approx(tab['WDC'][-1], abs=1e-4)
        assert latest['groups']['flow']['tas'] == pytest.approx(tab['TASX'][-1])
        hist = get_json(wd.url + 'api/history')
        assert [p[1] for p in hist['points']] == pytest.approx(list(tab['t']))
        with pytest.raises(urllib.error.HTTPError) as e:
            urllib.request.urlopen(wd.url + 'static/../state.py')
        assert e.value.code == 404
    finally:
        wd.stop()


def test_sse_init_then_live_updates_and_late_joiner():
    st, wd = _display(push_rate_hz=20.0, history_rate_hz=1.0)
    try:
        tab = _feed_ncar(st, 20)
        c = SSEClient(wd.url)
        ev, init = c.next_event()
        assert ev == 'init'
        # A late joiner gets everything so far at once.
        assert [p[1] for p in init['history']['points']] == pytest.approx(list(tab['t']))
        assert init['snapshot']['groups']['wind']['t'] == pytest.approx(tab['t'][-1])
        last_seq = init['history']['points'][-1][0]
        tab2 = _feed_ncar(st, 5, start=20)
        seen = []
        while len(seen) < 5:
            ev, up = c.next_event()
            assert ev == 'update'
            seen += [p for p in up['points'] if p[0] > last_seq]
            last_seq = max([last_seq] + [p[0] for p in up['points']])
        assert [p[1] for p in seen] == pytest.approx(list(tab2['t']))
        assert up['groups']['wind']['speed'] == pytest.approx(tab2['WSC'][-1], rel=1e-6)
        c.close()
    finally:
        wd.stop()


def test_several_clients_get_the_same_values():
    st, wd = _display(push_rate_hz=20.0)
    try:
        clients = [SSEClient(wd.url) for _ in range(4)]
        for c in clients:
            assert c.next_event()[0] == 'init'
        wait_until(lambda: wd.hub.count == 4, 5, what='4 clients')
        tab = _feed_ncar(st, 4)
        for c in clients:
            while True:
                ev, up = c.next_event()
                w = up['groups'].get('wind') if ev == 'update' else None
                if w and w['t'] == pytest.approx(tab['t'][-1], abs=1e-6):
                    break
            assert w['dir_deg'] == pytest.approx(tab['WDC'][-1], abs=1e-4)
            c.close()
    finally:
        wd.stop()


def test_broadcaster_drops_oldest_for_a_full_queue():
    hub = Broadcaster(maxlen=4)
    c = hub.add('peer')
    for i in range(10):
        hub.publish(b'%d' % i)
    assert c.dropped == 6
    assert c.take(0.0) == [b'6', b'7', b'8', b'9']


def test_stuck_client_is_dropped_and_never_slows_the_others(monkeypatch):
    monkeypatch.setattr(web_mod, '_SEND_TIMEOUT_S', 0.5)
    # A big history (3000 points) so the stuck client's socket fills on the first event.
    st, wd = _display(push_rate_hz=20.0, history_rate_hz=5.0, history_s=600.0)
    try:
        tab = ncar_table()
        big = {k: np.tile(v, 10) for k, v in tab.items()}
        big['t'] = 1.8e9 + np.arange(len(big['t'])) * 0.2
        for _, topic, raw in make_messages(big):
            st.ingest_raw(topic, raw)
        assert len(st.history()['points']) == 3000
        stuck = socket.socket()
        stuck.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 2048)
        stuck.connect((wd.host, wd.port))
        stuck.sendall(b'GET /api/stream HTTP/1.1\r\nHost: x\r\n\r\n')  # and never read
        good = SSEClient(wd.url)
        assert good.next_event()[0] == 'init'
        # Meanwhile the graph keeps feeding: every new trace point reaches the good client.
        feeder_done = threading.Event()
        fresh = {k: v[:30] for k, v in tab.items()}
        fresh['t'] = big['t'][-1] + 0.2 + np.arange(30) * 0.2  # the same timeline, on

        def feeder():
            for i in range(30):
                one = {k: v[i : i + 1] for k, v in fresh.items()}
                for _, topic, raw in make_messages(one):
                    st.ingest_raw(topic, raw)
                time.sleep(0.05)
            feeder_done.set()

        th = threading.Thread(target=feeder)
        th.start()
        got = []
        deadline = time.monotonic() + 20
        while len(got) < 30 and time.monotonic() < deadline:
            ev, up = good.next_event()
            if ev == 'update':
                got += [p[1] for p in up['points'] if p[1] >= fresh['t'][0]]
        th.join()
        assert got == pytest.approx(list(fresh['t']))
        wait_until(lambda: wd.hub.count == 1, 10, what='stuck client dropped')
        good.close()
        stuck.close()
    finally:
        wd.stop()


def test_json_never_carries_nan():
    import json

    from wind_node.live.display.web import _json

    out = json.loads(_json({'a': float('nan'), 'b': [1.0, float('inf')], 'c': 'x'}))
    assert out == {'a': None, 'b': [1.0, None], 'c': 'x'}
