"""Headless Chromium shows what the graph publishes while a recording replays.

The recording is the NCAR GV excerpt (display topics); the values read from the page's DOM
are compared with NCAR's own numbers for the stamp the page says it shows, within the
page's display rounding.  A screenshot is kept in tests/display/artifacts/.
"""

import math
import time

import numpy as np
import pytest
from display_helpers import (
    ARTIFACTS,
    CHROMIUM_INSTALL,
    COV_UU,
    COV_VV,
    COV_WW,
    READ_PAGE_JS,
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
from wind_node.live.display.state import typestore

pytestmark = pytest.mark.skipif(
    chromium_path() is None, reason=f'Debian chromium is not installed on this machine ({CHROMIUM_INSTALL})'
)

N_RECORDS = 60
RATE = 10.0  # replay speed: 1 s of recording per 0.1 s


def _isa_alt(p_pa):
    # ISA troposphere, written out here rather than imported.
    return 288.15 / 0.0065 * (1.0 - (p_pa / 101325.0) ** (287.05287 * 0.0065 / 9.80665))


def expected_row(tab, i):
    """Element id → (value, display decimals) from the NCAR table (independent of the code)."""
    u, v = tab['u'][i], tab['v'][i]
    s2 = u * u + v * v
    return {
        'wind_speed': (tab['WSC'][i], 1),
        'wind_dir': (tab['WDC'][i], 0),
        'w': (tab['w'][i], 2),
        'u': (u, 2),
        'v': (v, 2),
        'sigma_u': (math.sqrt(COV_UU), 2),
        'sigma_v': (math.sqrt(COV_VV), 2),
        'sigma_w': (math.sqrt(COV_WW), 2),
        'sigma_speed': (math.sqrt((u * u * COV_UU + v * v * COV_VV) / s2), 2),
        'sigma_dir': (math.degrees(math.sqrt((v * v * COV_UU + u * u * COV_VV) / s2**2)), 1),
        'tas': (tab['TASX'][i], 1),
        'alpha': (tab['ATTACK'][i], 2),
        'beta': (tab['SSLIP'][i], 2),
        'alt': (tab['GGALT'][i], 0),
        'press_alt': (_isa_alt(tab['PSXC'][i] * 100.0), 0),
        'p_s': (tab['PSXC'][i], 1),
        'q_c': (tab['QCXC'][i], 1),
        'T_s': (tab['ATX'][i], 1),
    }


def check_reading(reading, tab):
    """Every shown value equals the NCAR value of its stamp within display rounding."""
    checked = 0
    for eid, shown in reading['vals'].items():
        if shown['t'] is None:
            continue
        t = float(shown['t'])
        idx = np.flatnonzero(np.abs(tab['t'] - t) < 1e-6)
        assert idx.size == 1, f'{eid}: stamp {t} is not a replayed stamp'
        value, digits = expected_row(tab, idx[0])[eid]
        got = float(shown['text'])
        tol = 0.5 * 10.0**-digits + 1e-6
        diff = got - value
        if eid == 'wind_dir':
            diff = (diff + 180.0) % 360.0 - 180.0
        assert abs(diff) <= tol, f'{eid}: page shows {shown["text"]}, published {value}'
        checked += 1
    return checked


def test_page_shows_the_replayed_recording(tmp_path):
    tab = ncar_table(N_RECORDS)
    messages = read_recording(write_recording(tmp_path / 'ncar_bag', tab))
    graph = Graph(domain_id=51)
    handle = browser = None
    try:
        # An output recording: only the outputs are expected (inputs would show red).
        handle = start_display(
            graph.ctx,
            {
                'web_port': 0,
                'iwg1_enable': False,
                'foxglove_enable': False,
                'expected_topics': ['/wind', '/air_data/flow'],
            },
        )
        rep = Replayer(graph, messages)
        graph.spin(rep.node)
        rep.wait_for_subscribers()
        browser = Chromium(1600, 900)
        page = browser.open(handle.web_url)
        wait_until(
            lambda: page.eval('window.windcomp ? window.windcomp.inits : 0'), 30, what='page connected'
        )
        rep.start(rate=RATE)
        readings, live_labels = [], []
        for _ in range(3):  # while the recording plays
            time.sleep(1.2)
            readings.append(page.eval(READ_PAGE_JS))
            live_labels.append(page.eval('window.windcomp.traceLabels || []'))
        rep.join()
        last_t = tab['t'][-1]
        wait_until(lambda: shown_stamp(page) == last_t, 5, what='last sample on the page')
        final = page.eval(READ_PAGE_JS)
        shot = page.screenshot(ARTIFACTS / 'display_replay.png')
        print(f'screenshot: {shot}')
        assert shot.stat().st_size > 10_000

        for r in readings:
            assert r['conn'] == 'LIVE', r['conn']
            assert check_reading(r, tab) >= 15
        assert check_reading(final, tab) == 18
        # Mid-replay readings show different samples (the page was updating live).
        stamps = {r['vals']['wind_speed']['t'] for r in readings}
        assert len(stamps) == 3
        # The page's /wind is literally the last published /wind message.
        ts = typestore()
        raw = [m for m in rep.published if m[1] == '/wind'][-1][2]
        msg = ts.deserialize_cdr(raw, 'geometry_msgs/msg/TwistWithCovarianceStamped')
        assert float(final['vals']['u']['text']) == pytest.approx(msg.twist.twist.linear.x, abs=0.005)
        assert float(final['vals']['v']['text']) == pytest.approx(msg.twist.twist.linear.y, abs=0.005)
        # Trace: one point per record (records are 1 s apart, trace at 5 Hz).
        assert final['points'] == N_RECORDS
        # Stream health in colour: display-side rows and the recording's diagnostics.
        st = final['streams']
        assert st['/wind']['level'] == 'ok' and st['/air_data/flow']['level'] == 'ok'
        assert float(st['/wind']['rate']) > 0
        assert (st['probe']['level'], st['ins']['level'], st['humidity']['level']) == ('ok', 'warn', 'error')
        assert st['humidity']['rejected'] == '14'

        def rgb(c):
            return tuple(int(x) for x in c[c.index('(') + 1 : c.index(')')].split(',')[:3])

        ok, warn, err = (rgb(st[n]['color']) for n in ('probe', 'ins', 'humidity'))
        assert ok[1] > 150 and ok[0] < 100  # green
        assert err[0] > 200 and err[1] < 100  # red
        assert warn[0] > 200 and 100 <= warn[1] <= 200  # amber
        # the trace's readings are current while it plays, '--' once the stopped feed is stale
        # (an audit: u 3.0 m/s in bold 30 s after /wind and the flow had stopped)
        assert all(len(x) == 4 and not x[0].startswith('--') for x in live_labels[1:]), live_labels
        wait_until(
            lambda: all(x.startswith('--') for x in page.eval('window.windcomp.traceLabels || [\'x\']')),
            15,
            what='stale trace labels',
        )
        page.close()
    finally:
        if browser is not None:
            browser.close()
        if handle is not None:
            handle.stop()
        graph.close()
