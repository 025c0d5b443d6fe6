"""IWG1 packet format (against the field numbers of the NCAR definition) and the UDP sender."""

import math
import socket
import time

import pytest
from display_helpers import free_udp_socket

from wind_node.live.display.iwg1 import IWG1Sender, format_iwg1, parse_iwg1, parse_time

# 1-based field numbers of the NCAR/EOL IWG1 definition (ros2-notes §10), typed out here.
STANDARD_POSITIONS = {
    'Lat': 3,
    'Lon': 4,
    'GPS_MSL_Alt': 5,
    'WGS_84_Alt': 6,
    'Press_Alt': 7,
    'Radar_Alt': 8,
    'Grnd_Spd': 9,
    'True_Airspeed': 10,
    'Indicated_Airspeed': 11,
    'Mach_Number': 12,
    'Vert_Velocity': 13,
    'True_Hdg': 14,
    'Track': 15,
    'Drift': 16,
    'Pitch': 17,
    'Roll': 18,
    'Side_slip': 19,
    'Angle_of_Attack': 20,
    'Ambient_Temp': 21,
    'Dew_Point': 22,
    'Total_Temp': 23,
    'Static_Press': 24,
    'Dynamic_Press': 25,
    'Cabin_Pressure': 26,
    'Wind_Speed': 27,
    'Wind_Dir': 28,
    'Vert_Wind_Spd': 29,
    'Solar_Zenith': 30,
    'Sun_Elev_AC': 31,
    'Sun_Az_Grd': 32,
    'Sun_Az_AC': 33,
}

SAMPLE = {
    't': 1380658200.25,  # 2013-10-01T20:10:00.250Z
    'lat': 44.99155,
    'lon': -101.27375,
    'wgs84_alt_m': 9426.2,
    'press_alt_ft': 29876.5,
    'tas': 221.533,
    'beta_deg': -0.1876,
    'alpha_deg': 1.9992,
    'T_s_c': -36.773,
    'T_total_c': -12.793,
    'p_s_hpa': 301.727,
    'q_c_hpa': 123.923,
    'wind_speed': 42.927,
    'wind_dir_deg': 262.92,
    'w': -0.415,
}


def test_field_positions_follow_the_standard():
    line = format_iwg1(SAMPLE)
    assert line.endswith('\r\n')
    parts = line.rstrip('\r\n').split(',')
    assert len(parts) == 33
    assert parts[0] == 'IWG1'
    # ISO-8601 basic, whole seconds: what NCAR's senders write and readers match.
    assert parts[1] == '20131001T201000'
    pos = lambda name: parts[STANDARD_POSITIONS[name] - 1]  # noqa: E731
    assert float(pos('Lat')) == pytest.approx(44.99155)
    assert float(pos('Lon')) == pytest.approx(-101.27375)
    assert float(pos('WGS_84_Alt')) == pytest.approx(9426.2)
    assert float(pos('Press_Alt')) == pytest.approx(29876.5)
    assert float(pos('True_Airspeed')) == pytest.approx(221.533)
    assert float(pos('Side_slip')) == pytest.approx(-0.1876)
    assert float(pos('Angle_of_Attack')) == pytest.approx(1.9992)
    assert float(pos('Ambient_Temp')) == pytest.approx(-36.773)
    assert float(pos('Total_Temp')) == pytest.approx(-12.793)
    assert float(pos('Static_Press')) == pytest.approx(301.727)
    assert float(pos('Dynamic_Press')) == pytest.approx(123.923)
    assert float(pos('Wind_Speed')) == pytest.approx(42.927)
    assert float(pos('Wind_Dir')) == pytest.approx(262.92)
    assert float(pos('Vert_Wind_Spd')) == pytest.approx(-0.415)
    for name in (
        'GPS_MSL_Alt',
        'Radar_Alt',
        'Grnd_Spd',
        'Indicated_Airspeed',
        'Mach_Number',
        'Vert_Velocity',
        'True_Hdg',
        'Track',
        'Drift',
        'Pitch',
        'Roll',
        'Dew_Point',
        'Cabin_Pressure',
        'Solar_Zenith',
        'Sun_Elev_AC',
        'Sun_Az_Grd',
        'Sun_Az_AC',
    ):
        assert pos(name) == '', name


def test_round_trip_and_time_tag():
    rec = parse_iwg1(format_iwg1(SAMPLE))
    assert rec['t'] == 1380658200.0  # the second the sample falls in
    assert rec['True_Airspeed'] == pytest.approx(SAMPLE['tas'], abs=5e-4)
    assert rec['Wind_Dir'] == pytest.approx(SAMPLE['wind_dir_deg'], abs=5e-3)
    assert rec['Mach_Number'] is None
    assert rec['extra'] == []


def test_missing_values_are_empty_fields():
    s = dict(SAMPLE, tas=math.nan, alpha_deg=None, lat=float('inf'))
    del s['w']
    rec = parse_iwg1(format_iwg1(s))
    assert rec['True_Airspeed'] is None and rec['Angle_of_Attack'] is None
    assert rec['Lat'] is None and rec['Vert_Wind_Spd'] is None
    assert rec['Wind_Speed'] == pytest.approx(42.927)


def test_wind_dir_stays_below_360():
    rec = parse_iwg1(format_iwg1(dict(SAMPLE, wind_dir_deg=359.9995)))
    assert rec['Wind_Dir'] == 0.0


def test_time_needed():
    with pytest.raises(ValueError, match='time tag'):
        format_iwg1({'tas': 200.0})


def test_parse_ncar_basic_time_and_custom_fields():
    # NCAR's own packets use the ISO-8601 basic form; custom fields may follow field 33.
    fields = [''] * 31
    fields[STANDARD_POSITIONS['True_Airspeed'] - 3] = '190.364'
    line = 'IWG1,20101002T194729,' + ','.join(fields) + ',42.0,abc\r\n'
    rec = parse_iwg1(line.encode())
    assert rec['t'] == pytest.approx(1286048849.0)  # 2010-10-02T19:47:29Z
    assert rec['True_Airspeed'] == pytest.approx(190.364)
    assert rec['extra'] == ['42.0', 'abc']
    assert parse_time('2017-07-27T13:21:52.000Z') == pytest.approx(1501161712.0)


@pytest.mark.parametrize(
    'line, msg',
    [
        ('IWG2,2013-10-01T20:10:00,' + ',' * 30, 'not IWG1'),
        ('IWG1,2013-10-01T20:10:00,1,2', 'expected at least 33'),
        ('IWG1,2013-13-01T20:10:00,' + ',' * 30, 'bad time'),
        ('IWG1,yesterday,' + ',' * 30, 'bad time'),
        ('IWG1,2013-10-01T20:10:00,north' + ',' * 30, 'not a number'),
    ],
)
def test_parse_rejects_garbage(line, msg):
    with pytest.raises(ValueError, match=msg):
        parse_iwg1(line)


def test_parse_rejects_binary():
    with pytest.raises(ValueError, match='ASCII'):
        parse_iwg1(b'\xff\xfe IWG1')


def test_sender_sends_new_samples_once_on_loopback():
    rx = free_udp_socket()
    rx.settimeout(3.0)
    current = {'s': dict(SAMPLE)}
    tx = IWG1Sender(lambda: current['s'], '127.0.0.1', rx.getsockname()[1], rate_hz=20.0)
    try:
        tx.start()
        rec = parse_iwg1(rx.recv(4096))
        assert rec['t'] == pytest.approx(SAMPLE['t'])
        # Same time tag: nothing more is sent.
        rx.settimeout(0.3)
        with pytest.raises(socket.timeout):
            rx.recv(4096)
        current['s'] = dict(SAMPLE, t=SAMPLE['t'] + 1.0, tas=230.0)
        rx.settimeout(3.0)
        rec = parse_iwg1(rx.recv(4096))
        assert rec['True_Airspeed'] == pytest.approx(230.0)
        assert tx.sent == 2 and tx.errors == 0
    finally:
        tx.stop()
        rx.close()


def test_sender_survives_a_bad_source():
    def source():
        raise RuntimeError('boom')

    tx = IWG1Sender(source, '127.0.0.1', 9, rate_hz=50.0)
    try:
        tx.start()
        time.sleep(0.2)
        assert tx.errors > 0 and tx.sent == 0
    finally:
        tx.stop()


def test_sender_rejects_bad_rate():
    with pytest.raises(ValueError):
        IWG1Sender(lambda: None, '127.0.0.1', 31000, rate_hz=0)
