"""Through the real graph: a simulated flight recording is played by the graph's player into
the wind node; the page in headless Chromium shows what the wind node publishes on /wind and
/air_data/flow (read back by a recorder), within display rounding."""

import math
import os
import time

import numpy as np
import pytest
from display_helpers import (
    ARTIFACTS,
    CHROMIUM_INSTALL,
    READ_PAGE_JS,
    Chromium,
    Graph,
    Recorder,
    chromium_path,
    wait_until,
)

from wind_node.live.display import start_display
from wind_node.live.display.state import typestore

pytestmark = pytest.mark.skipif(
    chromium_path() is None, reason=f'Debian chromium is not installed on this machine ({CHROMIUM_INSTALL})'
)


def _decode(raws, msgtype):
    ts = typestore()
    out = {}
    for raw in raws:
        m = ts.deserialize_cdr(raw, msgtype)
        out[m.header.stamp.sec + m.header.stamp.nanosec * 1e-9] = m
    return out


def test_page_shows_the_wind_node_outputs(tmp_path):
    from wind_node.analysis.sim import get_scenario, simulate
    from wind_node.analysis.sim.recording import write_recording
    from wind_node.live.player import PlayerNode
    from wind_node.live.wind import WindNode

    sim = simulate(get_scenario('level', seed=3, duration_scale=0.01))  # 10 s level leg
    bag = os.path.join(tmp_path, 'recording')
    write_recording(sim.streams, bag)
    graph = Graph(domain_id=59)
    handle = browser = None
    try:
        handle = start_display(graph.ctx, {'web_port': 0, 'iwg1_enable': False, 'foxglove_enable': False})
        rec = Recorder(graph, ['/wind', '/air_data/flow'])
        graph.spin(rec.node)
        wind = WindNode(sim.installation, context=graph.ctx)
        graph.spin(wind)
        browser = Chromium(1600, 900)
        page = browser.open(handle.web_url)
        wait_until(
            lambda: page.eval('window.windcomp ? window.windcomp.inits : 0'), 30, what='page connected'
        )
        player = PlayerNode(params={'bag': bag, 'rate': 2.0}, context=graph.ctx)
        graph.spin(player)
        readings = []
        wait_until(lambda: rec.received['/wind'], 20, what='first /wind')
        for _ in range(3):
            time.sleep(1.0)
            readings.append(page.eval(READ_PAGE_JS))
        page.screenshot(ARTIFACTS / 'display_graph.png')
        assert player.done.wait(30)
        time.sleep(0.5)
    finally:
        if browser is not None:
            browser.close()
        if handle is not None:
            handle.stop()
        graph.close()

    winds = _decode(rec.received['/wind'], 'geometry_msgs/msg/TwistWithCovarianceStamped')
    flows = _decode(rec.received['/air_data/flow'], 'geometry_msgs/msg/Vector3Stamped')
    assert len(winds) > 300
    compared = 0
    for r in readings:
        assert r['conn'] == 'LIVE'
        v = r['vals']
        t = float(v['u']['t'])
        m = winds[min(winds, key=lambda s: abs(s - t))]
        assert abs(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 - t) < 1e-6
        lin = m.twist.twist.linear
        for eid, val, digits in (
            ('u', lin.x, 2),
            ('v', lin.y, 2),
            ('w', lin.z, 2),
            ('wind_speed', math.hypot(lin.x, lin.y), 1),
        ):
            assert abs(float(v[eid]['text']) - val) <= 0.5 * 10**-digits + 1e-9, eid
        d = math.degrees(math.atan2(-lin.x, -lin.y)) % 360
        assert abs((float(v['wind_dir']['text']) - d + 180) % 360 - 180) <= 0.5 + 1e-9
        cov = np.asarray(m.twist.covariance)
        if cov[0] >= 0 and v['sigma_u']['text'] != '--':
            assert abs(float(v['sigma_u']['text']) - math.sqrt(cov[0])) <= 0.005 + 1e-9
        tf = float(v['tas']['t'])
        f = flows[min(flows, key=lambda s: abs(s - tf))].vector
        assert abs(float(v['tas']['text']) - f.x) <= 0.05 + 1e-9
        assert abs(float(v['alpha']['text']) - math.degrees(f.y)) <= 0.005 + 1e-9
        assert abs(float(v['beta']['text']) - math.degrees(f.z)) <= 0.005 + 1e-9
        compared += 1
        # The wind node's own health reaches the page.
        assert r['streams']['/wind']['level'] == 'ok'
        assert r['streams']['/probe/static_pressure']['level'] == 'ok'
        assert 'wind_node: outputs' in r['streams']
    assert compared == 3
    assert len({r['vals']['u']['t'] for r in readings}) == 3
