"""IWG1 as NCAR's tools read it: 1-s means of every sample, in the definition's units, read back
the way NCAR's readers do (NCAR/MTP ``readiwg.py``: split on ',', ``re.match('(........)T(..)
(..)(..)', values[1])``, the fields by their position in the EOL IWG1 definition) and checked
against values computed here by hand from known inputs.

Inputs: three seconds of 100-Hz samples (humidity at 10 Hz), built with rosbags (not the
project's codec) and values chosen so that each mean is known exactly: second S=15:23:06 holds
oscillations about round values, its neighbours other values (a sample leaking across a second's
boundary would move the means), the heading swings through north (358°/2°), the longitude across
the antimeridian.
"""

import math
import re

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from wind_node.live.display.iwg1 import format_iwg1
from wind_node.live.display.params import DisplayParams
from wind_node.live.display.state import DisplayState

S = 1797780186  # 2026-12-20T15:23:06Z
# 1-based field positions of the EOL IWG1 definition (IWG1_Def.html), typed out here.
POS = {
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


def ncar_read(line):
    """An IWG1 line the way NCAR/MTP's readiwg.py takes it apart."""
    values = line.rstrip('\r\n').split(',')
    assert values[0] == 'IWG1'
    m = re.match('(........)T(..)(..)(..)', values[1])
    assert m, f'NCAR reader does not match the time tag {values[1]!r}'
    date, tsec = m.group(1), int(m.group(2)) * 3600 + int(m.group(3)) * 60 + int(m.group(4))
    assert len(values[:33]) == 33
    return date, tsec, {k: (float(values[i - 1]) if values[i - 1] else None) for k, i in POS.items()}


def _ts():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def quat_enu_flu(roll, pitch, heading):
    """base_link (FLU) in enu from aerospace Euler angles (rad), built with scipy."""
    r_ned_frd = Rotation.from_euler('ZYX', [heading, pitch, roll]).as_matrix()
    enu_ned = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1]])
    frd_flu = np.diag([1, -1, -1])
    return Rotation.from_matrix(enu_ned @ r_ned_frd @ frd_flu).as_quat()  # x, y, z, w


def messages():
    """{topic: [CDR payload, ...]} of seconds S-1, S, S+1 (100 Hz; humidity 10 Hz)."""
    ts = _ts()
    T = ts.types
    out = {}

    def add(topic, msgtype, msg):
        out.setdefault(topic, []).append(bytes(ts.serialize_cdr(msg, msgtype)))

    V3 = T['geometry_msgs/msg/Vector3']
    for sec in (S - 1, S, S + 1):
        centre = sec == S
        for k in range(100):
            hdr = T['std_msgs/msg/Header'](
                stamp=T['builtin_interfaces/msg/Time'](sec=sec, nanosec=k * 10_000_000), frame_id='x'
            )
            alt = 1.0 if k % 2 == 0 else -1.0  # +/- pairs: exact means
            ph = 2 * math.pi * k / 100.0  # full periods: exact means
            u = 10.0 + 2.0 * math.sin(ph) if centre else 50.0
            v = -5.0 if centre else 50.0
            w = 0.3 + 0.1 * alt if centre else 5.0
            add(
                '/wind',
                'geometry_msgs/msg/TwistWithCovarianceStamped',
                T['geometry_msgs/msg/TwistWithCovarianceStamped'](
                    header=hdr,
                    twist=T['geometry_msgs/msg/TwistWithCovariance'](
                        twist=T['geometry_msgs/msg/Twist'](
                            linear=V3(x=u, y=v, z=w), angular=V3(x=0.0, y=0.0, z=0.0)
                        ),
                        covariance=np.zeros(36),
                    ),
                ),
            )
            add(
                '/air_data/flow',
                'geometry_msgs/msg/Vector3Stamped',
                T['geometry_msgs/msg/Vector3Stamped'](
                    header=hdr,
                    vector=V3(
                        x=(200.0 + 3.0 * math.cos(ph)) if centre else 100.0,
                        y=0.05 if centre else 0.2,
                        z=-0.01 if centre else 0.2,
                    ),
                ),
            )
            FP, TT = T['sensor_msgs/msg/FluidPressure'], T['sensor_msgs/msg/Temperature']
            add(
                '/air_data/static_pressure',
                'sensor_msgs/msg/FluidPressure',
                FP(header=hdr, fluid_pressure=(50000.0 + 10.0 * alt) if centre else 90000.0, variance=0.0),
            )
            add(
                '/air_data/dynamic_pressure',
                'sensor_msgs/msg/FluidPressure',
                FP(header=hdr, fluid_pressure=(20000.0 - 5.0 * alt) if centre else 1000.0, variance=0.0),
            )
            add(
                '/air_data/static_temperature',
                'sensor_msgs/msg/Temperature',
                TT(header=hdr, temperature=-20.0 if centre else 10.0, variance=0.0),
            )
            add(
                '/air/total_temperature',
                'sensor_msgs/msg/Temperature',
                TT(header=hdr, temperature=-5.0 + 0.5 * alt if centre else 30.0, variance=0.0),
            )
            if k % 10 == 0:
                add(
                    '/air/relative_humidity',
                    'sensor_msgs/msg/RelativeHumidity',
                    T['sensor_msgs/msg/RelativeHumidity'](
                        header=hdr, relative_humidity=0.6 if centre else 0.1, variance=0.0
                    ),
                )
            hdg = math.radians(358.0 if alt > 0 else 2.0) if centre else math.radians(180.0)
            qx, qy, qz, qw = quat_enu_flu(
                math.radians(10.0 if centre else -30.0), math.radians(3.0 if centre else -10.0), hdg
            )
            add(
                '/ins/imu',
                'sensor_msgs/msg/Imu',
                T['sensor_msgs/msg/Imu'](
                    header=hdr,
                    orientation=T['geometry_msgs/msg/Quaternion'](x=qx, y=qy, z=qz, w=qw),
                    orientation_covariance=np.zeros(9),
                    angular_velocity=V3(x=0.0, y=0.0, z=0.0),
                    angular_velocity_covariance=np.zeros(9),
                    linear_acceleration=V3(x=0.0, y=0.0, z=9.8),
                    linear_acceleration_covariance=np.zeros(9),
                ),
            )
            trk = math.radians(10.0) if centre else math.radians(250.0)
            gs = 150.0 if centre else 20.0
            add(
                '/ins/velocity',
                'geometry_msgs/msg/TwistWithCovarianceStamped',
                T['geometry_msgs/msg/TwistWithCovarianceStamped'](
                    header=hdr,
                    twist=T['geometry_msgs/msg/TwistWithCovariance'](
                        twist=T['geometry_msgs/msg/Twist'](
                            linear=V3(
                                x=gs * math.sin(trk),
                                y=gs * math.cos(trk),
                                z=2.5 + 0.5 * alt if centre else -9.0,
                            ),
                            angular=V3(x=0.0, y=0.0, z=0.0),
                        ),
                        covariance=np.zeros(36),
                    ),
                ),
            )
            add(
                '/ins/fix',
                'sensor_msgs/msg/NavSatFix',
                T['sensor_msgs/msg/NavSatFix'](
                    header=hdr,
                    status=T['sensor_msgs/msg/NavSatStatus'](status=0, service=1),
                    latitude=45.5 + 0.001 * alt if centre else 10.0,
                    longitude=(179.999 if alt > 0 else -179.999) if centre else 0.0,
                    altitude=9000.0 + alt if centre else 100.0,
                    position_covariance=np.zeros(9),
                    position_covariance_type=0,
                ),
            )
    return out


def expected():
    """Second S by hand, in the definition's units."""
    p, q, T_c, rh = 50000.0, 20000.0, -20.0, 0.6
    # ISA pressure altitude (ICAO Doc 7488), feet.
    h_ft = 288.15 / 0.0065 * (1 - (p / 101325.0) ** 0.190263) / 0.3048
    # Moist-air kappa as the README states it (x = e/p; c_p, c_v of dry air and vapour), Bolton e_s.
    e = rh * 611.2 * math.exp(17.67 * T_c / (T_c + 243.5))
    x = e / p
    cp, cv = 1004.67, 1004.67 - 287.05
    kappa = cp / cv * (1 + x / 7) / (1 + x / 5)
    mach = math.sqrt(2 / (kappa - 1) * ((1 + q / p) ** ((kappa - 1) / kappa) - 1))
    # Indicated airspeed: the airspeed indicator's law with ICAO sea-level a0, p0; knots.
    ias_kn = 340.294 * math.sqrt(5 * ((1 + q / 101325.0) ** (2 / 7) - 1)) * 3600 / 1852
    # Dew point by a second formula (Magnus, Alduchov & Eskridge 1996): agrees within ~0.1 K.
    g = math.log(rh) + 17.625 * T_c / (243.04 + T_c)
    dew = 243.04 * g / (17.625 - g)
    return {
        'Lat': 45.5,
        'WGS_84_Alt': 9000.0,
        'Press_Alt': h_ft,
        'Grnd_Spd': 150.0,
        'True_Airspeed': 200.0,
        'Indicated_Airspeed': ias_kn,
        'Mach_Number': mach,
        'Vert_Velocity': 2.5,
        'Track': 10.0,
        'Drift': 10.0,
        'Pitch': 3.0,
        'Roll': 10.0,
        'Side_slip': math.degrees(-0.01),
        'Angle_of_Attack': math.degrees(0.05),
        'Ambient_Temp': -20.0,
        'Dew_Point': dew,
        'Total_Temp': -5.0,
        'Static_Press': 500.0,
        'Dynamic_Press': 200.0,
        'Wind_Speed': math.hypot(10.0, -5.0),
        # wind toward east and south: FROM the north-west, 360 - atan(10/5)
        'Wind_Dir': 360.0 - math.degrees(math.atan2(10.0, 5.0)),
        'Vert_Wind_Spd': 0.3,
    }


TOL = {
    'Lat': 1e-6,
    'WGS_84_Alt': 0.05,
    'Press_Alt': 1.0,
    'Indicated_Airspeed': 0.02,
    'Mach_Number': 1e-4,
    'Dew_Point': 0.15,
    'Wind_Dir': 6e-3,
}  # Wind_Dir sent as %.2f


class Clock:
    t = 100.0

    def __call__(self):
        return self.t


def _state_fed(batches):
    clock = Clock()
    st = DisplayState(DisplayParams(), clock=clock)
    msgs = messages()
    for topic, raws in msgs.items():
        for chunk in np.array_split(np.arange(len(raws)), batches):
            st.ingest_means(topic, [raws[i] for i in chunk])
    assert st.iwg1_sample() is None  # complete only 0.3 s (wall) after the clock passed
    clock.t += 0.31
    return st


@pytest.mark.parametrize('batches', [1, 37])
def test_packet_of_one_second_read_as_ncar_reads_it(batches):
    st = _state_fed(batches)
    # The newest complete second is S (the clock, /wind, has reached S+1.99 < S+2).
    sample = st.iwg1_sample()
    line = format_iwg1(sample)
    date, tsec, rec = ncar_read(line)
    assert line.startswith('IWG1,20261220T152306,')
    assert (date, tsec) == ('20261220', 15 * 3600 + 23 * 60 + 6)
    for name, value in expected().items():
        assert rec[name] == pytest.approx(value, abs=TOL.get(name, 2e-3)), name
    # Circular means: heading 358/2 -> north (0, not 180); longitude +/-179.999 -> -180.
    assert min(rec['True_Hdg'], 360.0 - rec['True_Hdg']) < 1e-3
    assert rec['Lon'] == pytest.approx(-180.0, abs=1e-6)
    # The Sun from the mean position (checked against Meeus in test_sun_position_*).
    from wind_node.live.display.compute import solar_zenith_azimuth

    zen, az = solar_zenith_azimuth(S + 0.5, 45.5, -180.0)
    assert rec['Solar_Zenith'] == pytest.approx(zen, abs=1e-3)
    assert rec['Sun_Az_Grd'] == pytest.approx(az, abs=1e-3)
    for name in ('GPS_MSL_Alt', 'Radar_Alt', 'Cabin_Pressure', 'Sun_Elev_AC', 'Sun_Az_AC'):
        assert rec[name] is None, name
    assert st.iwg1_sample() is None  # each second once


def test_signs_of_drift_and_of_the_definition():
    # Heading 90 (east), track 80 (wind from the south pushes the track left): drift -10.
    from wind_node.live.display.iwg1_mean import derive

    out = derive(
        S,
        {
            'heading_deg': 90.0,
            'v_e': 100 * math.sin(math.radians(80)),
            'v_n': 100 * math.cos(math.radians(80)),
        },
    )
    assert out['drift_deg'] == pytest.approx(-10.0)
    # Parked: no track and no drift (NCAR's TKAT/DRFTA are NaN on the ground).
    out = derive(S, {'heading_deg': 218.5, 'v_e': 0.0, 'v_n': -0.008})
    assert out['grnd_spd'] == pytest.approx(0.008) and 'track_deg' not in out
    assert 'drift_deg' not in out


def test_nimbus_ground_record_mach_and_pressure_altitude():
    # The nimbus file of IDEAS-4 rf02 on the ground: NCAR's MACHX from its PSXC/QCXC (1-Hz
    # means), its PALTF from PSXC (NACA pressure altitude), against ours from the same inputs.
    from pathlib import Path

    netCDF4 = pytest.importorskip('netCDF4')
    path = (
        Path(__file__).resolve().parents[2].parent
        / 'shared'
        / 'data'
        / 'ncar-nimbus'
        / 'IDEAS-4rf02-expected.nc'
    )
    if not path.exists():
        pytest.skip(f'{path} not found')
    from wind_node.live.display.iwg1_mean import derive

    with netCDF4.Dataset(str(path)) as d:
        get = lambda k: np.ma.filled(d.variables[k][:].astype(float), np.nan)  # noqa: E731
        ps, qc, machx, paltf = get('PSXC'), get('QCXC'), get('MACHX'), get('PALTF')
    n = 0
    for i in range(ps.size):
        if not np.isfinite(ps[i] + qc[i] + machx[i] + paltf[i]):
            continue
        out = derive(S, {'p_s': ps[i] * 100.0, 'q_c': qc[i] * 100.0})
        assert out['mach'] == pytest.approx(machx[i], abs=1e-5)
        assert out['press_alt_ft'] == pytest.approx(paltf[i], abs=0.1)
        n += 1
    assert n == 45


def test_without_the_wind_node_the_ins_fields_still_go_out():
    # No /wind (the wind node is down): the seconds are clocked by the other topics; the wind
    # fields are empty, the INS's are the hand values.
    clock = Clock()
    st = DisplayState(DisplayParams(), clock=clock)
    for topic, raws in messages().items():
        if topic.startswith('/ins/'):
            st.ingest_means(topic, raws)
    clock.t += 0.31
    _date, tsec, rec = ncar_read(format_iwg1(st.iwg1_sample()))
    assert tsec == S % 86400
    want = expected()
    for name in ('Grnd_Spd', 'Track', 'Drift', 'Pitch', 'Roll', 'Vert_Velocity', 'Lat'):
        assert rec[name] == pytest.approx(want[name], abs=TOL.get(name, 2e-3)), name
    for name in ('Wind_Speed', 'Wind_Dir', 'True_Airspeed', 'Mach_Number', 'Static_Press'):
        assert rec[name] is None, name


def test_sun_position_against_meeus():
    import datetime as dt

    from wind_node.live.display.compute import sun_position

    utc = dt.UTC
    # Meeus, Astronomical Algorithms, Example 25.a: 1992 Oct 13.0, apparent dec -7.78507 deg,
    # RA 198.38083 deg (low-precision method).
    dec, ra, _ = sun_position(dt.datetime(1992, 10, 13, tzinfo=utc).timestamp())
    assert dec == pytest.approx(-7.78507, abs=2e-4) and ra == pytest.approx(198.38083, abs=2e-4)
    # Example 12.a: GMST at 1987 Apr 10, 0h UT = 13h10m46.3668s.
    _, _, gmst = sun_position(dt.datetime(1987, 4, 10, tzinfo=utc).timestamp())
    assert gmst == pytest.approx((13 + 10 / 60 + 46.3668 / 3600) * 15, abs=1e-5)


def test_solar_zenith_and_azimuth_signs():
    from wind_node.live.display.compute import solar_zenith_azimuth, sun_position

    t = 1797780186.0
    dec, ra, gmst = sun_position(t)
    sub_lon = ((ra - gmst + 180.0) % 360.0) - 180.0  # where the Sun is overhead
    zen, _ = solar_zenith_azimuth(t, dec, sub_lon)
    assert zen == pytest.approx(0.0, abs=1e-6)
    # 60 deg of longitude west of the subsolar point it is morning: the Sun in the east, at
    # cos z = cos(dec) cos(60 deg) from the equator; 60 deg east, afternoon: west.
    zen, az = solar_zenith_azimuth(t, 0.0, sub_lon - 60.0)
    assert 0.0 < az < 180.0
    assert zen == pytest.approx(math.degrees(math.acos(math.cos(math.radians(dec)) * 0.5)), abs=1e-6)
    zen, az = solar_zenith_azimuth(t, 0.0, sub_lon + 60.0)
    assert 180.0 < az < 360.0
    # December: from 60 N at local noon the Sun is due south, 60 + 23.4 deg from the zenith.
    zen, az = solar_zenith_azimuth(t, 60.0, sub_lon)
    assert az == pytest.approx(180.0, abs=1e-6) and zen == pytest.approx(60.0 - dec, abs=1e-6)


def test_a_stream_that_stops_is_not_sent_as_current():
    """A 100-Hz /wind and INS that stop: their fields are empty from the first second without a
    sample (an audit: the last second's wind sent for 3 more seconds, after 5 s of no packets at
    all); a 0.5-Hz humidity holds its last value for 1.5 of its intervals (3 s), then empty."""
    from wind_node.live.display.iwg1_mean import SecondMeans

    now = [0.0]
    m = SecondMeans(hold_s=5.0, clock=lambda: now[0])
    t0 = 1_780_000_000 * 1_000_000_000

    def feed(topic, t_s, q):
        stamps = (t0 + np.asarray(t_s) * 1e9).astype(np.int64)
        m.add(topic, stamps, {k: np.full(stamps.size, v) for k, v in q.items()})

    fast = np.arange(0.0, 3.0, 0.01)  # wind and INS for 3 s, then only the fix (1 Hz) goes on
    feed('/wind', fast, {'u': 3.0, 'v': 4.0, 'w': 0.0})
    feed('/ins/velocity', fast, {'v_e': 50.0, 'v_n': 0.0, 'v_u': 0.0})
    feed('/air/relative_humidity', np.arange(0.0, 3.0, 2.0), {'rh': 0.4})  # 0 s, 2 s
    out = []
    for k in range(3, 10):
        now[0] += 1.0
        feed('/ins/fix', [float(k)], {'lat': 48.0, 'lon': 11.0, 'alt_m': 1000.0})
        feed('/air_data/static_temperature', [float(k)], {'T_s_c': 10.0})  # 1 Hz: dew point from rh
        now[0] += 0.5
        got, _ = m.take()
        out += got
    by_sec = {int(s['t']) - t0 // 1_000_000_000: s for s in out}
    assert by_sec, out
    for sec, s in by_sec.items():
        if sec >= 3:  # no wind, no INS velocity in these seconds: nothing held
            assert s.get('wind_speed') is None and s.get('grnd_spd') is None, (sec, s)
    # humidity (0.5 Hz, last at 2 s) held to 2 + 3 s, not beyond (its dew point with the 1-Hz T_s)
    rh = {sec: s.get('dew_point_c') for sec, s in by_sec.items() if sec >= 3}
    assert all(v is not None for sec, v in rh.items() if sec <= 5) and all(
        v is None for sec, v in rh.items() if sec > 5
    ), rh
