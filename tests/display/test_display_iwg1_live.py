"""IWG1 packets from the live display, received on a loopback UDP socket while the NCAR
recording replays, parse to the published values (NCAR's own numbers)."""

import math
import re
import time

import numpy as np
import pytest
from display_helpers import Graph, Replayer, free_udp_socket, ncar_table, read_recording, write_recording

from wind_node.live.display import parse_iwg1, start_display


def test_iwg1_feed_carries_the_published_values(tmp_path):
    tab = ncar_table(40)
    messages = read_recording(write_recording(tmp_path / 'ncar_bag', tab))
    rx = free_udp_socket()
    graph = Graph(domain_id=54)
    handle = None
    try:
        handle = start_display(
            graph.ctx,
            {
                'web_enable': False,
                'foxglove_enable': False,
                'iwg1_host': '127.0.0.1',
                'iwg1_port': rx.getsockname()[1],
                'iwg1_rate_hz': 1.0,
            },
        )
        rep = Replayer(graph, messages)
        graph.spin(rep.node)
        rep.wait_for_subscribers()
        rep.start(rate=10.0)  # 4 s of wall time
        packets = []
        rx.settimeout(1.6)
        t_end = time.monotonic() + 6.0
        while time.monotonic() < t_end:
            try:
                data, addr = rx.recvfrom(65536)
            except TimeoutError:
                break
            packets.append((time.monotonic(), data))
            assert addr[0] == '127.0.0.1'
        rep.join()
    finally:
        if handle is not None:
            handle.stop()
        graph.close()
        rx.close()

    assert len(packets) >= 3
    gaps = np.diff([p[0] for p in packets])
    assert np.all(gaps > 0.8) and np.all(gaps < 1.2)  # 1 Hz
    stamps = []
    for _, data in packets:
        rec = parse_iwg1(data)
        i = int(np.argmin(np.abs(tab['t'] - rec['t'])))
        assert abs(tab['t'][i] - rec['t']) < 5e-4, 'time tag is not a sample stamp'
        assert re.match(r'^IWG1,\d{8}T\d{6},', data.decode('ascii'))  # basic ISO 8601
        stamps.append(rec['t'])
        expect = {
            'Lat': (tab['LATC'][i], 5e-7),
            'Lon': (tab['LONC'][i], 5e-7),
            'WGS_84_Alt': (tab['GGALT'][i], 0.05),
            'True_Airspeed': (tab['TASX'][i], 5e-4),
            'Side_slip': (tab['SSLIP'][i], 5e-5),
            'Angle_of_Attack': (tab['ATTACK'][i], 5e-5),
            'Ambient_Temp': (tab['ATX'][i], 5e-4),
            'Total_Temp': (tab['RTH1'][i], 5e-4),
            'Static_Press': (tab['PSXC'][i], 5e-4),
            'Dynamic_Press': (tab['QCXC'][i], 5e-4),
            'Wind_Speed': (tab['WSC'][i], 5e-4),
            'Wind_Dir': (tab['WDC'][i], 5e-3 + 1e-4),
            'Vert_Wind_Spd': (tab['w'][i], 5e-4),
        }
        for name, (value, tol) in expect.items():
            assert rec[name] == pytest.approx(value, abs=tol), name
        # ISA pressure altitude in feet, written out here.
        p = tab['PSXC'][i] * 100.0
        h_ft = 288.15 / 0.0065 * (1 - (p / 101325.0) ** 0.190263) / 0.3048
        assert rec['Press_Alt'] == pytest.approx(h_ft, abs=1.0)
        # Mach number of the published q_c and p_s (dry air: the recording has no humidity),
        # the subsonic pitot law written out here.
        q, p = tab['QCXC'][i], tab['PSXC'][i]
        kappa = 1004.67 / (1004.67 - 287.05)
        mach = math.sqrt(2 / (kappa - 1) * ((1 + q / p) ** ((kappa - 1) / kappa) - 1))
        assert rec['Mach_Number'] == pytest.approx(mach, abs=5e-5)
        # No INS attitude, velocity or humidity in this recording: those fields stay empty.
        for name in (
            'GPS_MSL_Alt',
            'True_Hdg',
            'Grnd_Spd',
            'Track',
            'Drift',
            'Pitch',
            'Roll',
            'Vert_Velocity',
            'Dew_Point',
            'Sun_Elev_AC',
            'Sun_Az_AC',
        ):
            assert rec[name] is None
    assert len(set(stamps)) == len(stamps)  # never a repeated sample
    assert not any(math.isnan(s) for s in stamps)
